"""The round-trip module runs unchanged against ports named in the environment.

A mock served by this process (TCP, pty, daisy chain) stands in for real hardware: the
module is run in a child pytest with ``GONIO_TEST_PORTS`` or ``GONIO_TEST_PORT`` set,
exactly as it would be on a rig.
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import pytest
from sim.brdf import Lambertian

from drivers.mock import serve

HERE = pathlib.Path(__file__).resolve().parent


@pytest.mark.parametrize("variable", ["GONIO_TEST_PORTS", "GONIO_TEST_PORT"])
def test_roundtrip_module_against_environment_ports(variable):
    with serve(Lambertian(0.5), tcp=True, chain=True) as server:
        if variable == "GONIO_TEST_PORTS":  # one port per device, TCP and pty mixed
            urls = {"motion": server.urls["motion-tcp"], "detector": server.ports["detector"], "lamp": server.urls["lamp-tcp"]}
            value = ",".join(f"{k}={v}" for k, v in urls.items())
        else:  # all three devices daisy-chained on one port
            value = server.ports["chain"]
        env = {k: v for k, v in os.environ.items() if not k.startswith("GONIO_TEST_PORT")}
        env[variable] = value
        result = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(HERE / "test_drivers_roundtrip.py")],
            env=env, capture_output=True, text=True, timeout=120, cwd=HERE.parents[1],
        )
        assert not server.errors
    summary = result.stdout.strip().splitlines()[-1]
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    assert "failed" not in summary and "error" not in summary, summary
    assert "passed, 1 skipped" in summary, summary  # only the fault-injection test needs the mock
