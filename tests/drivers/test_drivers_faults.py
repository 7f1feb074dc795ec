"""Each injected fault is recovered transparently or raised as its typed error in time."""

from __future__ import annotations

import time

import pytest

from drivers.detector import Detector
from drivers.errors import (
    DeviceFaultError,
    DeviceResetError,
    DriverTimeoutError,
    LimitError,
    NotHomedError,
    SaturationError,
    StallError,
)
from drivers.lamp import Lamp
from drivers.mock import FaultConfig
from drivers.motion import AXES, MotionController

FAST = dict(timeout=0.05, retries=4)
POSE = {"light_theta": 0.6, "light_phi": 0.5, "detector_theta": 0.5, "detector_phi": 3.6}


def faults(server, device: str, **config) -> None:
    with server.lock:
        server.firmware[device].faults.configure(FaultConfig(**config))


def true_steps(server) -> dict[str, int]:
    with server.lock:
        return {a: round(p * 1e6) for a, p in server.instrument.positions().items()}


@pytest.fixture
def truth(mock_only):
    """Fault injection needs the mock: these tests skip on real hardware."""
    return mock_only


@pytest.fixture
def warm_motion(truth):
    """A fault-free and a stalled move with a generous timeout, so that the mock's motion
    kernels (the stall path has its own, ``trapezoid_time_at``) are compiled or loaded from the
    numba cache (0.3-2 s on a fresh clone) before any FAST-timeout test: otherwise the first
    such move of the process costs more than FAST's 5 x 0.05 s budget."""
    with MotionController(truth.ports["motion"], timeout=30.0, retries=1) as m:
        m.home()
        m.move_to(POSE)
        faults(truth, "motion", stall=1.0)
        with pytest.raises(StallError):
            m.move_to(dict(POSE, light_theta=0.3))
        faults(truth, "motion")
        m.clear_warnings()
        m.home()


@pytest.fixture
def motion(truth, warm_motion):
    with MotionController(truth.ports["motion"], **FAST) as m:
        m.home()
        yield m


@pytest.fixture
def detector(truth, motion):
    with Lamp(truth.ports["lamp"], **FAST) as lamp, Detector(truth.ports["detector"], **FAST) as d:
        lamp.set_output(True)
        lamp.set_shutter(True)
        yield d


@pytest.mark.parametrize("kind", ["corrupt", "drop", "duplicate", "delay"])
def test_line_faults_are_recovered_transparently(truth, motion, kind):
    rate = 0.05 if kind == "corrupt" else 0.1  # corruption hits requests and replies
    faults(truth, "motion", **{kind: rate, "delay_s": 0.08, "duplicate_s": 0.001, "seed": 3})
    for k in range(60):
        target = dict(POSE, light_theta=0.3 + 0.01 * k)
        motion.move_to(target)
        got = motion.positions()
        assert {a: round(v * 1e6) for a, v in got.items()} == true_steps(truth)
        assert got["light_theta"] == pytest.approx(target["light_theta"], abs=1e-3)
    fired = truth.firmware["motion"].faults.counts[kind]
    assert fired > 5
    if kind != "duplicate":
        assert motion.stats.retries > 0


def test_again_is_resent_transparently(truth, motion):
    faults(truth, "motion", again=0.2, seed=4)
    motion.retries = 8  # 0.2**9: refused on every attempt is practically impossible
    for k in range(30):
        motion.move_to(dict(POSE, light_phi=0.2 + 0.01 * k))
        assert motion.positions()["light_phi"] == pytest.approx(0.2 + 0.01 * k, abs=1e-3)
    assert truth.firmware["motion"].faults.counts["again"] > 5 and motion.stats.retries > 5


def test_silent_device_times_out_within_the_bound(truth):
    faults(truth, "motion", drop=1.0)
    with MotionController(truth.ports["motion"], timeout=0.05, retries=2) as motion:
        start = time.monotonic()
        with pytest.raises(DriverTimeoutError):
            motion.positions(require_homed=False)
        # bounded (3 attempts of 0.05 s), with room for a loaded machine's scheduling delays
        assert time.monotonic() - start < 3 * 0.05 + 1.5


def test_lost_trigger_replies_are_verified_not_repeated(truth, detector):
    faults(truth, "detector", drop=0.2, seed=5)
    detector.retries = 6  # 0.2**7: a call that loses every attempt is practically impossible
    start = detector.count()
    for k in range(1, 16):
        reading = detector.read()
        assert reading.count == start + k
    assert detector.stats.verified > 0
    faults(truth, "detector")
    assert detector.count() == start + 15


def test_lost_home_reply_is_verified(truth):
    faults(truth, "motion", drop=1.0)
    with MotionController(truth.ports["motion"], timeout=0.05, retries=2) as motion:
        with pytest.raises(DriverTimeoutError):
            motion.home(wait=False)  # every reply lost, status queries included
    faults(truth, "motion", drop=0.3, seed=2)
    with MotionController(truth.ports["motion"], timeout=0.05, retries=8) as motion:
        motion.home()
        assert motion.status().homed


def test_motion_reset_is_reported_as_not_homed(truth, motion):
    motion.move_to(POSE)
    faults(truth, "motion", reset=1.0)
    with pytest.raises(NotHomedError):
        motion.positions()
    faults(truth, "motion")
    state = motion.status()
    assert not state.homed and "WR" in state.flags
    with pytest.raises(NotHomedError):
        motion.move_to(POSE)
    assert set(motion.clear_warnings()) >= {"WR", "WH"}
    motion.home()
    motion.move_to(POSE)
    assert motion.positions()["light_theta"] == pytest.approx(0.6, abs=1e-3)


def test_detector_reset_is_recovered_transparently(truth, detector):
    detector.set_integration_time(0.02)
    detector.set_gain_range(4)
    faults(truth, "detector", reset=0.03, seed=1)
    for _ in range(40):
        reading = detector.read()
        assert reading.gain_range == (4,)
    assert detector.resets_recovered > 0
    faults(truth, "detector")
    assert detector.integration_time() == 0.02 and detector.gain_range() == 4
    with truth.lock:
        assert truth.firmware["detector"].truth[reading.count].integration_time == 0.02


def test_motion_reset_keeps_detector_settings(truth, detector, motion):
    detector.set_integration_time(0.03)
    motion.reset()
    motion.home()
    assert detector.read().count >= 1
    with truth.lock:
        fw = truth.firmware["detector"]
        assert fw.truth[fw.count].integration_time == 0.03


def test_lamp_reset_is_raised(truth):
    with Lamp(truth.ports["lamp"], **FAST) as lamp:
        lamp.set_output(True)
        faults(truth, "lamp", reset=1.0)
        with pytest.raises(DeviceResetError):
            lamp.output()
        faults(truth, "lamp")
        lamp.clear()
        assert lamp.output() is False
        lamp.set_output(True)
        assert lamp.output() is True


@pytest.mark.parametrize("kind, error, flag", [("stall", StallError, "FS"), ("limit", LimitError, "WL")])
def test_stall_and_limit_are_raised_then_cleared(truth, motion, kind, error, flag):
    faults(truth, "motion", **{kind: 1.0})
    start = time.monotonic()
    with pytest.raises(error) as err:
        motion.move_to(POSE)
    assert flag in err.value.flags and time.monotonic() - start < 3.0
    faults(truth, "motion")
    with pytest.raises(error):  # latched: moves are refused until cleared
        motion.move_to(POSE)
    assert flag in motion.clear_warnings()
    assert flag not in motion.status().flags
    motion.home()
    motion.move_to(POSE)
    assert motion.positions()["detector_phi"] == pytest.approx(3.6, abs=1e-3)


def test_documented_stall_exchange_replays(truth, motion):
    import pathlib
    import re

    from drivers.protocol import decode_reply
    from drivers.transport import Transport

    doc = (pathlib.Path(__file__).resolve().parents[2] / "docs" / "protocol.md").read_text()
    (block,) = re.findall(r"```text stall\n(.*?)```", doc, flags=re.S)
    lines = [ln[2:].encode() for ln in block.splitlines() if ln[:2] in ("> ", "< ")]
    faults(truth, "motion", stall=1.0)
    with Transport(truth.ports["motion"]) as link:
        for k, (request, expected) in enumerate(zip(lines[::2], lines[1::2])):
            link.write(request + b"\r\n")
            got, want = decode_reply(link.read_line(2.0)), decode_reply(expected)
            faults(truth, "motion")  # only the first move stalls
            assert (got.ok, got.busy, got.flags, got.data[:1] if not got.ok else len(got.data)) == (
                want.ok, want.busy, want.flags, want.data[:1] if not want.ok else len(want.data)
            ), (request, got)


def test_stall_stops_the_axis_early(truth, motion):
    faults(truth, "motion", stall=1.0)
    with pytest.raises(StallError):
        motion.move_to(dict(POSE, light_theta=1.2))
    here = motion.positions(require_homed=False)
    stopped = [a for a in AXES if abs(here[a] - dict(POSE, light_theta=1.2)[a]) > 0.01]
    assert stopped  # one axis stopped about halfway


def test_driver_fault_refuses_motion(truth, motion):
    with truth.lock:
        truth.instrument.inject_driver_fault("light_phi")
    with pytest.raises(DeviceFaultError) as err:
        motion.move_to(POSE)
    assert "FD" in err.value.flags
    motion.reset()
    motion.home()
    motion.move_to(POSE)


def test_saturation_is_raised_with_the_reading(truth, detector):
    faults(truth, "detector", saturate=1.0)
    with pytest.raises(SaturationError) as err:
        detector.read()
    assert err.value.reading.saturated and "OVER" in err.value.flags
    assert detector.read(allow_saturated=True).saturated
    faults(truth, "detector")
    assert not detector.read().saturated
