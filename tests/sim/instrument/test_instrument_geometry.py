"""Blind zones, vectorized reachability, sample tilt and the spot-overfill fraction."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sim.instrument import BLIND_REASONS, DEG, InstrumentConfig, blind_reason, reachable
from sim.instrument.geometry import overfill_fraction, tilt_matrix

CFG = InstrumentConfig()


def pose(ti, pi, to, po):
    return np.array([ti, pi, to, po]) * DEG


@pytest.mark.parametrize(
    "p, reason",
    [
        (pose(30, 0, 45, 180), ""),
        (pose(30, 0, 31, 2), "arm_collision"),  # retro-reflection zone
        (pose(30, 0, 34.5, 0), "detector_shadows_beam"),  # 4.5° apart: arms clear, head in the beam
        (pose(86, 0, 30, 180), "grazing_light"),
        (pose(30, 0, 86, 180), "grazing_detector"),
        (pose(-1, 0, 30, 180), "out_of_range"),
        (pose(30, 400, 30, 180), "out_of_range"),
        (np.array([np.nan, 0, 0.3, 3]), "out_of_range"),
    ],
)
def test_blind_reasons(p, reason):
    assert blind_reason(p) == reason
    assert bool(reachable(p)) == (reason == "")


def test_shadow_zone_follows_the_head_geometry():
    g = CFG.geometry
    edge = math.asin((g.detector_head_radius + CFG.source.beam_radius) / g.detector_radius)
    inside = pose(40, 0, 40, 0)
    inside[2] += edge * 0.999
    outside = inside.copy()
    outside[2] = inside[0] + edge * 1.001
    assert blind_reason(inside) == "detector_shadows_beam"
    assert blind_reason(outside) == ""


def test_vectorized_shapes():
    rng = np.random.default_rng(1)
    poses = np.stack([rng.uniform(0, 1.6, (3, 5)), rng.uniform(0, 6.2, (3, 5)),
                      rng.uniform(0, 1.6, (3, 5)), rng.uniform(0, 6.2, (3, 5))], axis=-1)
    reasons = blind_reason(poses)
    assert reasons.shape == (3, 5)
    ok = reachable(poses)
    assert ok.shape == (3, 5)
    np.testing.assert_array_equal(ok, reasons == "")
    for k in np.ndindex(3, 5):
        assert blind_reason(poses[k]) == reasons[k]
    assert set(np.unique(reasons)) <= set(BLIND_REASONS)


@settings(max_examples=80, deadline=None)
@given(ti=st.floats(0, 85), pi=st.floats(0, 360), to=st.floats(0, 85), po=st.floats(0, 360))
def test_reachability_is_symmetric_in_azimuth_rotation(ti, pi, to, po):
    """Rotating both arms by the same azimuth never changes reachability."""
    p = pose(ti, pi, to, po)
    rotated = p.copy()
    rotated[1] = (p[1] + 1.0) % (2 * math.pi)
    rotated[3] = (p[3] + 1.0) % (2 * math.pi)
    gap = np.degrees(np.arccos(np.clip(np.dot(
        [math.sin(p[0]) * math.cos(p[1]), math.sin(p[0]) * math.sin(p[1]), math.cos(p[0])],
        [math.sin(p[2]) * math.cos(p[3]), math.sin(p[2]) * math.sin(p[3]), math.cos(p[2])]), -1, 1)))
    g = CFG.geometry
    shadow = math.degrees(math.asin((g.detector_head_radius + CFG.source.beam_radius) / g.detector_radius))
    if min(abs(gap - 4.0), abs(gap - shadow)) > 1e-6:  # away from the zone edges, where rounding decides
        assert blind_reason(p) == blind_reason(rotated)


def test_tilt_matrix_is_a_rotation_taking_z_to_the_tilted_normal():
    r = tilt_matrix(2 * DEG, 30 * DEG)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-15)
    n = r @ np.array([0, 0, 1.0])
    expected = [math.sin(2 * DEG) * math.cos(30 * DEG), math.sin(2 * DEG) * math.sin(30 * DEG), math.cos(2 * DEG)]
    np.testing.assert_allclose(n, expected, atol=1e-15)
    assert np.linalg.det(r) == pytest.approx(1.0)


def _overfill_mc(theta_i, phi_i, theta_o, phi_o, rb, rf, n=400_000, seed=0):
    """Monte Carlo: uniform points of the spot, tested against the field-of-view cylinder."""
    rng = np.random.default_rng(seed)
    r = np.sqrt(rng.uniform(size=n))
    t = rng.uniform(0, 2 * np.pi, n)
    a, b = r * np.cos(t) * rb / math.cos(theta_i), r * np.sin(t) * rb
    x = a * math.cos(phi_i) - b * math.sin(phi_i)
    y = a * math.sin(phi_i) + b * math.cos(phi_i)
    wo = np.array([math.sin(theta_o) * math.cos(phi_o), math.sin(theta_o) * math.sin(phi_o), math.cos(theta_o)])
    along = x * wo[0] + y * wo[1]
    dist2 = x * x + y * y - along * along
    return float(np.mean(dist2 <= rf * rf))


@pytest.mark.parametrize("ti, pi, to, po", [(80, 0, 0, 0), (84, 0, 45, 180), (83, 10, 60, 100), (70, 0, 0, 0), (84, 90, 84, 0)])
def test_overfill_fraction_against_monte_carlo(ti, pi, to, po):
    rb, rf = 2e-3, 10e-3
    ti, pi, to, po = (v * DEG for v in (ti, pi, to, po))
    wi = (math.sin(ti) * math.cos(pi), math.sin(ti) * math.sin(pi), math.cos(ti))
    wo = (math.sin(to) * math.cos(po), math.sin(to) * math.sin(po), math.cos(to))
    frac = overfill_fraction(*wi, *wo, rb, rf)
    mc = _overfill_mc(ti, pi, to, po, rb, rf)
    assert frac == pytest.approx(mc, abs=3e-3)
    assert 0.0 < frac <= 1.0


def test_overfill_starts_where_the_docstring_says():
    rb, rf = 2e-3, 10e-3
    for to_deg, onset in ((0.0, math.degrees(math.acos(0.2))), (45.0, math.degrees(math.acos(0.2 * math.cos(45 * DEG))))):
        to = to_deg * DEG
        wo = (-math.sin(to), 0.0, math.cos(to))
        for ti_deg, full in ((onset - 0.2, True), (onset + 0.2, False)):
            ti = ti_deg * DEG
            wi = (math.sin(ti), 0.0, math.cos(ti))
            assert (overfill_fraction(*wi, *wo, rb, rf) == 1.0) == full


@settings(max_examples=60, deadline=None)
@given(ti=st.floats(0, 85), pi=st.floats(0, 360), to=st.floats(0, 85), po=st.floats(0, 360), dt=st.floats(0.1, 4))
def test_overfill_fraction_is_a_fraction_that_falls_toward_grazing(ti, pi, to, po, dt):
    def frac(theta_i):
        t, p, u, q = theta_i * DEG, pi * DEG, to * DEG, po * DEG
        wi = (math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t))
        wo = (math.sin(u) * math.cos(q), math.sin(u) * math.sin(q), math.cos(u))
        return overfill_fraction(*wi, *wo, 2e-3, 10e-3)

    a, b = frac(ti), frac(min(ti + dt, 89.0))
    assert 0.0 < a <= 1.0 and 0.0 < b <= 1.0
    assert b <= a + 1e-12
