"""Stages: exact trapezoid times, concurrency, backlash, homing, limits, faults, clock."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import given, settings, strategies as st

from instrument_testing import ready
from sim.brdf import Lambertian
from sim.errors import SimError
from sim.instrument import (
    AXES, DEG, BusyError, DriverFaultError, InstrumentConfig, LimitError, NotHomedError, TimeValueError,
    UnreachablePoseError, VirtualInstrument,
)
from sim.instrument.motion import trapezoid_distance, trapezoid_time, trapezoid_time_at

IDEAL = InstrumentConfig.ideal()


def expected_time(d: float, v: float, a: float) -> float:
    """The textbook formula, written independently of sim.instrument.motion."""
    return d / v + v / a if d >= v * v / a else 2.0 * math.sqrt(d / a)


@pytest.mark.parametrize("distance_deg", [0.5, 5.0, 10.4, 10.5, 40.0])
def test_move_time_is_the_trapezoid_formula_exactly(distance_deg):
    inst = ready(Lambertian(0.5), IDEAL)
    start = inst.positions()["light_theta"]
    s = IDEAL.light_theta
    target = start + distance_deg * DEG
    d = target - start  # the distance the controller sees, in floating point
    duration = inst.move_to({"light_theta": target})
    assert duration == pytest.approx(expected_time(d, s.max_speed, s.acceleration), rel=1e-15, abs=0)
    t0 = inst.now
    assert inst.wait() == pytest.approx(duration + s.settle_time, rel=1e-14)
    assert inst.now - t0 == pytest.approx(duration + s.settle_time, rel=1e-14)
    assert inst.positions()["light_theta"] == pytest.approx(target, abs=1e-15)


def test_concurrent_move_lasts_as_long_as_the_slowest_axis():
    cfg = replace(IDEAL, detector_phi=replace(IDEAL.detector_phi, max_speed=5 * DEG))
    inst = ready(Lambertian(0.5), cfg)
    p = inst.positions()
    targets = {"light_theta": p["light_theta"] + 20 * DEG, "detector_phi": p["detector_phi"] + 20 * DEG}
    duration = inst.move_to(targets)
    slow = expected_time(20 * DEG, 5 * DEG, cfg.detector_phi.acceleration)
    assert duration == pytest.approx(slow, rel=1e-14)
    assert duration > expected_time(20 * DEG, cfg.light_theta.max_speed, cfg.light_theta.acceleration)


def test_positions_partway_and_busy_state():
    inst = ready(Lambertian(0.5), IDEAL)
    start = inst.positions()["light_theta"]
    duration = inst.move_to({"light_theta": start + 30 * DEG})
    assert inst.is_busy()
    inst.advance(duration / 2)
    assert inst.positions()["light_theta"] == pytest.approx(start + 15 * DEG, rel=1e-12)  # symmetric profile
    with pytest.raises(BusyError, match="light_theta"):
        inst.move_to({"light_theta": start})
    inst.advance(duration / 2)
    assert inst.is_busy()  # settling
    inst.advance(IDEAL.light_theta.settle_time)
    assert not inst.is_busy()


def test_stop_halts_where_the_axis_is():
    inst = ready(Lambertian(0.5), IDEAL)
    start = inst.positions()["light_theta"]
    duration = inst.move_to({"light_theta": start + 30 * DEG})
    inst.advance(duration / 4)
    here = inst.positions()["light_theta"]
    inst.stop()
    inst.advance(10.0)
    assert inst.positions()["light_theta"] == pytest.approx(here, abs=1e-15)
    assert start < here < start + 30 * DEG
    assert not inst.is_busy()


def test_backlash_shows_only_when_the_approach_direction_changes():
    b = 0.01 * DEG
    stages = {a: replace(getattr(IDEAL, a), backlash=b) for a in AXES}
    inst = ready(Lambertian(0.5), replace(IDEAL, **stages))
    x = 20 * DEG
    path = [(x, x), (x + 5 * DEG, x + 5 * DEG), (x, x + b), (x - 5 * DEG, x - 5 * DEG + b), (x, x)]
    for target, expected in path:
        inst.move_to({"light_theta": target})
        inst.wait()
        assert inst.positions()["light_theta"] == pytest.approx(expected, abs=1e-15)


def test_repeatability_noise_is_seeded_and_has_the_configured_spread():
    sigma = 0.01 * DEG
    stages = {a: replace(getattr(IDEAL, a), repeatability=sigma) for a in AXES}
    cfg = replace(IDEAL, **stages)
    errors = []
    for seed in (1, 2):
        inst = ready(Lambertian(0.5), cfg, seed=seed)
        run = []
        for k in range(400):
            target = (20 + (k % 2) * 10) * DEG
            inst.move_to({"light_theta": target})
            inst.wait()
            run.append(inst.positions()["light_theta"] - target)
        errors.append(run)
    spread = math.sqrt(sum(e * e for e in errors[0]) / len(errors[0]))
    assert spread == pytest.approx(sigma, rel=0.15)
    assert errors[0] != errors[1]


def test_homing_takes_time_and_sets_home_positions():
    inst = VirtualInstrument(Lambertian(0.5), IDEAL, seed=4)
    assert inst.warnings() == {"not_homed"}
    assert not any(inst.homed.values())
    duration = inst.home()
    assert duration > IDEAL.light_theta.home_overhead
    assert inst.is_busy()
    inst.wait()
    assert inst.now == pytest.approx(duration)
    assert all(inst.homed.values()) and inst.warnings() == set()
    assert inst.positions()["detector_theta"] == pytest.approx(IDEAL.detector_theta.home_position)


def test_reset_forgets_homing():
    inst = ready(Lambertian(0.5), IDEAL)
    inst.reset()
    assert "not_homed" in inst.warnings()
    with pytest.raises(NotHomedError, match="light_theta"):
        inst.move_to({"light_theta": 0.2})
    with pytest.raises(NotHomedError, match="measure"):
        inst.measure()


def test_moves_before_homing_are_refused():
    inst = VirtualInstrument(Lambertian(0.5), IDEAL)
    with pytest.raises(NotHomedError, match="detector_phi"):
        inst.move_to({"detector_phi": 1.0})


def test_limits_name_axis_value_and_limit():
    inst = ready(Lambertian(0.5), IDEAL)
    with pytest.raises(LimitError, match=r"light_theta.*95° .*soft limits \[0° .*90° ") as info:
        inst.move_to({"light_theta": 95 * DEG})
    assert info.value.axis == "light_theta" and info.value.limit == (0.0, 90 * DEG)
    with pytest.raises(LimitError, match="detector_phi"):
        inst.move_to({"detector_phi": float("nan")})
    with pytest.raises(SimError, match="unknown axis"):
        inst.move_to({"theta": 0.1})


def test_unreachable_pose_is_refused_with_reason():
    inst = ready(Lambertian(0.5), IDEAL)
    with pytest.raises(UnreachablePoseError, match="arm_collision") as info:
        inst.move_to({"light_theta": 30 * DEG, "light_phi": 0.0, "detector_theta": 31 * DEG, "detector_phi": 0.0})
    assert info.value.reason == "arm_collision"
    assert not inst.is_busy()  # nothing moved


def test_negative_and_bad_times_are_errors():
    inst = ready(Lambertian(0.5), IDEAL)
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(TimeValueError, match="dt"):
            inst.advance(bad)
    with pytest.raises(TimeValueError, match="integration_time"):
        inst.set_integration_time(-0.1)


def test_stall_fault_stops_the_axis_and_unhomes_it():
    inst = ready(Lambertian(0.5), IDEAL)
    start = inst.positions()["light_theta"]
    inst.inject_stall("light_theta", 0.25)
    inst.move_to({"light_theta": start + 40 * DEG})
    inst.wait()
    assert "stalled" in inst.warnings() and not inst.homed["light_theta"]
    assert inst.positions()["light_theta"] == pytest.approx(start + 10 * DEG, rel=1e-12)


def test_limit_hit_and_driver_fault():
    inst = ready(Lambertian(0.5), IDEAL)
    start = inst.positions()["light_theta"]
    inst.inject_limit_hit("light_theta", 0.5)
    inst.move_to({"light_theta": start + 40 * DEG})
    assert "limit" not in inst.warnings()  # not reached yet
    inst.wait()
    assert "limit" in inst.warnings() and inst.homed["light_theta"]
    inst.clear_warnings()
    inst.inject_driver_fault("detector_phi")
    assert "driver_fault" in inst.warnings()
    with pytest.raises(DriverFaultError, match="detector_phi"):
        inst.move_to({"detector_phi": 1.0})
    inst.reset()
    assert "driver_fault" not in inst.warnings()


@settings(max_examples=60, deadline=None)
@given(
    d=st.floats(1e-9, 6.0), v=st.floats(0.01, 2.0), a=st.floats(0.01, 5.0), frac=st.floats(0.0, 1.0),
)
def test_trapezoid_profile_invariants(d, v, a, frac):
    total = trapezoid_time(d, v, a)
    assert total == pytest.approx(expected_time(d, v, a), rel=1e-15)
    assert trapezoid_distance(total, d, v, a) == d
    t = frac * total
    s = trapezoid_distance(t, d, v, a)
    assert 0.0 <= s <= d
    assert trapezoid_time_at(s, d, v, a) == pytest.approx(t, rel=1e-7, abs=1e-7 * total)
    assert trapezoid_distance(t, d, v, a) <= trapezoid_distance(min(t + 0.01 * total, total), d, v, a)
