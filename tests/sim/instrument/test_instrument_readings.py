"""Read-out chain: noise statistics, auto-range, reproducibility, batch = single, drift, calibration."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from instrument_testing import ConstantBRDF, ready
from sim.brdf import Distribution, Lambertian, Microfacet
from sim.instrument import (
    AXES, DEG, DetectorConfig, InstrumentConfig, NotHomedError, SettingError, SourceConfig, UnreachablePoseError,
    VirtualInstrument, calibrate, reachable,
)
from sim.instrument.rng import poisson

POSE = np.array([30.0, 0.0, 40.0, 180.0]) * DEG
STEADY = InstrumentConfig(
    source=SourceConfig(warmup_amplitude=0.0, drift_per_hour=0.0, wander_amplitude=0.0),
    detector=DetectorConfig(responsivity_error=0.0),
    sample_tilt=0.0,
)


def _noiseless(config: InstrumentConfig) -> InstrumentConfig:
    det = replace(config.detector, shot_noise=False, read_noise=0.0, adc_bits=None)
    return replace(config, detector=det)


@pytest.mark.parametrize("albedo", [1e-3, 0.5])
def test_spread_of_10000_readings_matches_the_predicted_sigma(albedo):
    inst = ready(Lambertian(albedo), STEADY, seed=11)
    batch = inst.measure_batch(np.repeat(POSE[None], 10_000, axis=0))
    v = batch.value[:, 0]
    predicted = float(np.sqrt(np.mean(batch.uncertainty[:, 0] ** 2)))
    assert np.std(v, ddof=1) == pytest.approx(predicted, rel=0.03)
    truth = ready(Lambertian(albedo), _noiseless(STEADY), seed=11).measure_batch(POSE[None]).value[0, 0]
    assert abs(v.mean() - truth) < 3.0 * predicted / math.sqrt(v.size)
    assert np.all(batch.gain_range == batch.gain_range[0])


def test_poisson_small_means_have_poisson_moments():
    for mean in (0.7, 5.0, 40.0):
        draws = np.array([poisson(mean, 3, 9, k) for k in range(40_000)])
        assert draws.mean() == pytest.approx(mean, rel=0.03)
        assert draws.var() == pytest.approx(mean, rel=0.05)
        assert np.all(draws == np.round(draws))


def test_auto_range_covers_1e_minus_6_to_1e4_unsaturated():
    values = 10.0 ** np.arange(-6, 5)
    ranges = []
    for f in values:
        r = ready(ConstantBRDF(f), STEADY, seed=2).measure_batch(POSE[None])
        assert r.flag_bits[0] == 0, f
        assert r.value[0, 0] == pytest.approx(f, abs=6 * r.uncertainty[0, 0] + 2e-3 * f)
        assert r.uncertainty[0, 0] < 0.02 * f
        ranges.append(int(r.gain_range[0, 0]))
    assert ranges == sorted(ranges, reverse=True) and ranges[0] - ranges[-1] >= 8


def test_fixed_range_saturates_and_says_so():
    inst = ready(ConstantBRDF(100.0), STEADY)
    inst.set_gain_range(9)
    inst.move_to(dict(zip(AXES, POSE)))
    inst.wait()
    r = inst.measure()
    assert "saturated" in r.flags and r.saturated
    assert r.signal[0] <= STEADY.detector.full_scale(9)
    inst.set_gain_range("auto")
    assert not inst.measure().saturated
    with pytest.raises(SettingError, match="gain range"):
        inst.set_gain_range(10)


def test_fixed_seed_reproduces_bit_for_bit_and_seeds_differ():
    poses = np.array([[30, 0, 40, 180], [20, 10, 50, 200], [45, 0, 10, 90]], dtype=float) * DEG
    sample = Microfacet(Distribution("ggx", 0.2, 0.2))
    runs = [ready(sample, seed=s, warm=1500).measure_batch(poses) for s in (5, 5, 6)]
    for field in ("value", "uncertainty", "pose", "timestamp", "monitor"):
        np.testing.assert_array_equal(getattr(runs[0], field), getattr(runs[1], field))
    assert not np.array_equal(runs[0].value, runs[2].value)


def test_batch_equals_one_at_a_time_calls():
    rng = np.random.default_rng(0)
    p = np.column_stack([rng.uniform(0, 1.3, 30), rng.uniform(0, 6.2, 30), rng.uniform(0, 1.3, 30), rng.uniform(0, 6.2, 30)])
    p = p[reachable(p)]
    sample = Microfacet(Distribution("ggx", 0.2, 0.2))
    batch_inst = ready(sample, seed=9, warm=100)
    batch = batch_inst.measure_batch(p)
    single = ready(sample, seed=9, warm=100)
    readings = []
    for row in p:
        single.move_to(dict(zip(AXES, row)))
        single.wait()
        readings.append(single.measure())
    np.testing.assert_array_equal(batch.value[:, 0], [r.value[0] for r in readings])
    np.testing.assert_array_equal(batch.uncertainty[:, 0], [r.uncertainty[0] for r in readings])
    np.testing.assert_array_equal(batch.pose, [r.pose for r in readings])
    np.testing.assert_array_equal(batch.timestamp, [r.timestamp for r in readings])
    assert batch_inst.now == single.now and batch_inst.positions() == single.positions()
    assert batch.reading(3).value[0] == readings[3].value[0]


def test_readings_use_the_actual_noisy_pose():
    inst = ready(Lambertian(0.5), seed=1)
    r = inst.measure_batch(POSE[None])
    assert not np.array_equal(r.pose[0], POSE)
    assert np.max(np.abs(r.pose[0] - POSE)) < 10 * InstrumentConfig().light_theta.repeatability + 1e-3 * DEG


def test_ten_hour_drift_is_flat_after_monitor_correction():
    inst = ready(Lambertian(0.5), InstrumentConfig(), seed=4)
    inst.move_to(dict(zip(AXES, POSE)))
    inst.wait()
    value, raw, sigma, stamp = [], [], [], []
    while inst.now < 10 * 3600.0:
        r = inst.measure(integrate=False)
        value.append(r.value[0]); raw.append(r.raw_value[0]); sigma.append(r.uncertainty[0]); stamp.append(r.timestamp)
        inst.advance(120.0)
    value, raw, sigma, t = map(np.array, (value, raw, sigma, stamp))
    mean = value.mean()
    chi2 = np.mean(((value - mean) / sigma) ** 2)
    assert 0.8 < chi2 < 1.25  # corrected readings scatter as the noise model says
    slope = np.polyfit(t / 3600.0, value, 1)[0]
    assert abs(slope) * 10 < 3 * sigma.mean()  # no trend over 10 h beyond the noise
    assert (raw.max() - raw.min()) / raw.mean() > 0.02  # the lamp did drift and warm up
    assert np.std(raw) > 20 * sigma.mean()


def test_warm_up_flags_unstable_and_motion_flags_unstable():
    inst = ready(Lambertian(0.5), InstrumentConfig())
    assert "unstable" in inst.measure().flags  # lamp just switched on
    inst.advance(3000.0)
    assert "unstable" not in inst.measure().flags
    inst.move_to({"light_theta": 0.4})
    assert "unstable" in inst.measure().flags  # still moving


def test_dark_and_blind_readings():
    inst = ready(Lambertian(0.5), STEADY)
    inst.set_shutter(False)
    r = inst.measure()
    assert "dark" in r.flags and abs(r.value[0]) < 1e-6
    inst.set_shutter(True)
    # arms pushed by hand into the shadow zone (moves there are refused): the reading says so
    inst._stages.rest_at(np.array([30, 0, 34.5, 0]) * DEG, inst.now)
    assert "blind" in inst.measure().flags


def test_channel_selection_and_filter_wheel_time():
    inst = ready(Lambertian([0.2, 0.5, 0.8]), STEADY)
    inst.move_to(dict(zip(AXES, POSE)))
    inst.wait()
    both = inst.measure()
    assert both.channels == (0, 1, 2) and both.value.shape == (3,)
    t0 = inst.now
    inst.set_channel(1)
    assert inst.now - t0 == pytest.approx(2 * STEADY.source.filter_step_time)  # all -> 1: two slots
    one = inst.measure()
    assert one.channels == (1,) and one.value[0] == pytest.approx(0.5 / math.pi, rel=2e-3)
    assert inst.monitor().shape == (1,)
    with pytest.raises(SettingError, match="channel"):
        inst.set_channel(3)


def test_calibration_against_spectralon_recovers_absolute_values():
    config = InstrumentConfig(detector=DetectorConfig(responsivity_error=0.05))
    inst = ready(Lambertian([0.2, 0.5, 0.8]), config, seed=8, warm=2500)
    cal = calibrate(inst)
    assert cal.factor == pytest.approx(np.full(3, 1 / 1.05), rel=2e-3)
    r = inst.measure_batch(np.array([[20.0, 0.0, 35.0, 180.0]]) * DEG)
    np.testing.assert_allclose(cal.apply(r.value[0]), np.array([0.2, 0.5, 0.8]) / math.pi, rtol=2e-3)
    assert isinstance(inst.sample, Lambertian) and inst.sample.albedo.tolist() == [0.2, 0.5, 0.8]


def test_calibration_on_a_noise_free_instrument_is_exact_not_nan():
    # zero uncertainties once made the inverse-variance weights infinite (inf / inf = NaN)
    inst = ready(Lambertian([0.2, 0.5, 0.8]), InstrumentConfig.ideal(), seed=8)
    cal = calibrate(inst)
    assert np.all(np.isfinite(cal.factor)) and np.all(cal.uncertainty == 0.0)
    r = inst.measure_batch(np.array([[20.0, 0.0, 35.0, 180.0]]) * DEG)
    np.testing.assert_allclose(cal.apply(r.value[0]), np.array([0.2, 0.5, 0.8]) / math.pi, rtol=1e-9)


def test_batch_validates_every_pose_first():
    inst = ready(Lambertian(0.5), STEADY)
    poses = np.array([[30, 0, 40, 180], [30, 0, 31, 0]], dtype=float) * DEG
    t0 = inst.now
    with pytest.raises(UnreachablePoseError, match=r"pose\[1\].*arm_collision"):
        inst.measure_batch(poses)
    assert inst.now == t0
    with pytest.raises(NotHomedError):
        VirtualInstrument(Lambertian(0.5)).measure_batch(poses[:1])


def test_clock_advances_by_modelled_times():
    inst = ready(Lambertian(0.5), STEADY)
    t0 = inst.now
    inst.set_integration_time(0.5)
    inst.measure()
    assert inst.now - t0 >= 0.5 + STEADY.detector.readout_time
    t1 = inst.now
    inst.monitor()
    assert inst.now - t1 == pytest.approx(STEADY.source.monitor_integration)


def test_batch_with_an_armed_fault_runs_step_by_step():
    poses = np.array([[30, 0, 40, 180], [50, 0, 20, 180], [30, 0, 40, 180]], dtype=float) * DEG
    inst = ready(Lambertian(0.5), STEADY, seed=3)
    inst.inject_limit_hit("light_theta", 0.5)
    batch = inst.measure_batch(poses)
    assert len(batch) == 3 and "limit" in inst.warnings()
    assert batch.pose[0, 0] < 30 * DEG  # the first move stopped halfway on the switch
    assert batch.pose[1, 0] == pytest.approx(50 * DEG, abs=1e-3)
    inst = ready(Lambertian(0.5), STEADY, seed=3)
    inst.inject_stall("detector_theta", 0.3)
    with pytest.raises(NotHomedError, match="detector_theta"):
        inst.measure_batch(poses)
