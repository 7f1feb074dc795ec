"""The instrument facade over the three drivers, against the embedded mock on ptys."""

from __future__ import annotations

import ast
import math
import pathlib

import numpy as np
import pytest

from gonio.errors import InstrumentError, UnreachablePoseError
from gonio.instrument import Gonioreflectometer, calibration_factor
from gonio.mockrig import CALIBRATION_POSES, start_mock
from gonio.poses import Pose
from gonio_campaign_helpers import GGX_GOLD, watchdog  # noqa: F401
from sim.brdf import Lambertian, from_spec

DEG = math.pi / 180.0


def test_facade_imports_nothing_of_the_simulation():
    names = []
    for source in sorted((pathlib.Path(__file__).resolve().parents[2] / "gonio" / "instrument").glob("*.py")):
        tree = ast.parse(source.read_text())
        names += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
        names += [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module]
    assert not [n for n in names if n.split(".")[0] in ("sim", "tables")], names


def test_connect_home_move_measure_calibrate_close():
    sample = Lambertian(0.5)
    with start_mock(sample, seed=1) as rig:
        with Gonioreflectometer.connect(rig.urls) as gonio:
            gonio.prepare(integration_time=0.05)
            m = gonio.measure_at(Pose.from_degrees(30, 0, 40, 180))
            assert m.value.shape == (1,) and m.uncertainty[0] > 0
            assert np.allclose(m.actual, m.pose, atol=0.05 * DEG)
            gonio.move(Pose.from_degrees(30, 0, 40, 180))
            again = gonio.measure()
            assert again.pose == m.pose and again.value[0] == pytest.approx(m.value[0], rel=1e-3)
            cal = gonio.calibrate(rig.reference_fr(), CALIBRATION_POSES, repeats=2, exchange=rig.exchange)
            assert len(cal.readings) == 2 * len(CALIBRATION_POSES)
            # the calibrated reading of a Lambertian 0.5 is 0.5/π within the instrument's systematics
            assert cal.factor[0] * m.value[0] == pytest.approx(0.5 / math.pi, rel=3e-3)
            assert rig.instrument.sample is sample  # the sample is back after calibration
            with pytest.raises(UnreachablePoseError):
                gonio.measure_at(Pose.from_degrees(30, 0, 32, 0))  # detector arm shadows the beam


def test_recovers_stalls_resets_and_saturation():
    faults = {"motion": {"stall": 0.2, "reset": 0.01, "seed": 4}, "detector": {"saturate": 0.2, "seed": 5}}
    with start_mock(from_spec(GGX_GOLD), seed=2, faults=faults) as rig:
        with Gonioreflectometer.connect(rig.urls, timeout=0.3) as gonio:
            gonio.prepare(integration_time=0.02)
            poses = [Pose.from_degrees(20 + k, 0, 30, 180) for k in range(25)]
            readings = [gonio.measure_at(p) for p in poses]
    assert all(np.all(np.isfinite(r.value)) and "OVER" not in r.flags for r in readings)
    assert any(r.retried for r in readings)
    assert gonio.recoveries.get("StallError", 0) + gonio.recoveries.get("NotHomedError", 0) > 0
    assert gonio.recoveries.get("saturated", 0) > 0


def test_mock_convenience_connects_and_closes():
    from gonio.mockrig import mock_gonioreflectometer

    with mock_gonioreflectometer(seed=3) as (gonio, rig):
        gonio.prepare()
        assert gonio.measure_at(Pose.from_degrees(0, 0, 45, 180)).value[0] == pytest.approx(0.5 / math.pi, rel=0.05)
    assert rig.server.wait(0)  # closed


def test_connect_needs_every_port():
    with pytest.raises(InstrumentError, match="lamp"):
        Gonioreflectometer.connect({"motion": "loop://", "detector": "loop://"})


def test_calibration_factor_weights_and_zero_uncertainty():
    factor, unc = calibration_factor([1.0], [[2.0], [4.0]], [[1.0], [1e9]])
    assert factor[0] == pytest.approx(0.5, rel=1e-6) and unc[0] > 0
    factor, _ = calibration_factor([1.0], [[2.0], [4.0]], [[0.0], [0.0]])  # noise-free: equal weights
    assert factor[0] == pytest.approx(1 / 3)
