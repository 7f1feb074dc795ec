"""Fixtures of the driver tests: a served mock instrument, or real ports from the environment.

``GONIO_TEST_PORTS="motion=URL,detector=URL,lamp=URL"`` (or ``GONIO_TEST_PORT=URL`` for
all three devices daisy-chained on one port) points the device tests at real hardware (or
at a mock served elsewhere); truth comparisons are then left out and tests that need fault
injection are skipped.
Every test runs under a hard watchdog, so a hang fails the run instead of stalling it.
"""

from __future__ import annotations

import faulthandler
import os
import threading

import pytest

#: Seconds any single test may take before the watchdog aborts the run.
WATCHDOG_S = 90.0
DEVICES = ("motion", "detector", "lamp")


@pytest.fixture(scope="session", autouse=True)
def compiled_instrument():
    """Run the instrument's numba kernels once, so no timed test pays their compilation."""
    from sim.brdf import Lambertian
    from sim.instrument import VirtualInstrument

    inst = VirtualInstrument(Lambertian(0.5))
    inst.home()
    inst.wait()
    inst.set_lamp(True)
    inst.positions()
    inst.monitor()
    inst.measure()


@pytest.fixture(autouse=True)
def watchdog():
    faulthandler.dump_traceback_later(WATCHDOG_S, exit=True)
    yield
    faulthandler.cancel_dump_traceback_later()


def external_ports() -> dict[str, str] | None:
    """Device URLs from the environment, or None to use the mock."""
    many = os.environ.get("GONIO_TEST_PORTS", "").strip()
    one = os.environ.get("GONIO_TEST_PORT", "").strip()
    if many:
        pairs = dict(item.split("=", 1) for item in many.split(",") if item)
        missing = set(DEVICES) - set(pairs)
        if missing:
            raise pytest.UsageError(f"GONIO_TEST_PORTS lacks {sorted(missing)}")
        return {name: pairs[name] for name in DEVICES}
    if one:
        return {name: one for name in DEVICES}
    return None


def _mock_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name.startswith("gonio-")]


@pytest.fixture
def mock_server():
    """A fresh mock (time scale 0, no faults, seed 0); closed and checked afterwards."""
    from sim.brdf import Lambertian

    from drivers.mock import serve

    server = serve(Lambertian(0.5), seed=0)
    try:
        yield server
    finally:
        server.close()
        assert not server.errors, f"firmware raised: {server.errors!r}"
        assert not _mock_threads(), f"threads left running: {_mock_threads()}"


@pytest.fixture
def ports(request):
    """Device name -> URL: the environment's ports, else those of a fresh mock."""
    external = external_ports()
    if external is not None:
        yield external
        return
    server = request.getfixturevalue("mock_server")
    yield dict(server.ports)


@pytest.fixture
def truth(request):
    """The mock server behind ``ports`` (the instrument's truth), or None on real hardware."""
    if external_ports() is not None:
        return None
    return request.getfixturevalue("mock_server")


@pytest.fixture
def mock_only(request):
    """The mock server; skips the test on real hardware (fault injection, truth needed)."""
    if external_ports() is not None:
        pytest.skip("needs the mock firmware (fault injection or the instrument's truth)")
    return request.getfixturevalue("mock_server")
