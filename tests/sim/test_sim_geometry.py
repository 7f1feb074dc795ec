"""sim.geometry: spherical <-> Cartesian, reflect/refract (Snell, TIR), half/difference angles
(Rusinkiewicz 1998) including the singular configurations θh = 0 and θd = 0, rotations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.errors import DirectionError
from sim.geometry import (
    cartesian_to_spherical, dot, from_half_diff, half_vector, normalize, reflect, refract,
    rotate_about_normal, spherical_to_cartesian, to_half_diff,
)

FAST = settings(max_examples=60, deadline=None)
theta_up = st.floats(0.0, math.pi / 2 - 1e-6)
phi_any = st.floats(0.0, 2 * math.pi - 1e-9)


def test_spherical_known_values():
    w = spherical_to_cartesian([0.0, math.pi / 2, math.pi / 2], [0.0, 0.0, math.pi / 2])
    np.testing.assert_allclose(w, [[0, 0, 1], [1, 0, 0], [0, 1, 0]], atol=1e-16)
    theta, phi = cartesian_to_spherical([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    np.testing.assert_allclose(theta, [0.0, math.pi / 2, math.pi])
    np.testing.assert_allclose(phi, [0.0, 1.5 * math.pi, 0.0])


def test_spherical_round_trip_nd():
    rng = np.random.default_rng(1)
    theta = rng.uniform(1e-3, math.pi - 1e-3, size=(4, 5, 6))
    phi = rng.uniform(0, 2 * math.pi, size=(4, 5, 6))
    w = spherical_to_cartesian(theta, phi)
    assert w.shape == (4, 5, 6, 3)
    np.testing.assert_allclose(np.linalg.norm(w, axis=-1), 1.0, rtol=1e-15)
    t2, p2 = cartesian_to_spherical(w)
    np.testing.assert_allclose(t2, theta, atol=1e-14)
    np.testing.assert_allclose(np.angle(np.exp(1j * (p2 - phi))), 0.0, atol=1e-13)


def test_theta_keeps_precision_near_pole_and_horizon():
    t, _ = cartesian_to_spherical(spherical_to_cartesian(1e-12, 0.3))
    assert t == pytest.approx(1e-12, rel=1e-12)  # arccos would give 0 or 1.5e-8
    t, _ = cartesian_to_spherical([1.0, 0.0, 1e-17])
    assert t == pytest.approx(math.pi / 2 - 1e-17, rel=1e-16)


def test_phi_never_two_pi():
    _, phi = cartesian_to_spherical([1.0, -1e-300, 0.0])
    assert 0.0 <= phi < 2 * math.pi


@FAST
@given(theta_up, phi_any, theta_up, phi_any)
def test_half_diff_round_trip(t1, p1, t2, p2):
    wi = spherical_to_cartesian(t1, p1)
    wo = spherical_to_cartesian(t2, p2)
    th, ph, td, pd = to_half_diff(wi, wo)
    assert 0.0 <= th <= math.pi / 2 + 1e-12 and 0.0 <= td <= math.pi / 2 + 1e-12
    wi2, wo2 = from_half_diff(th, ph, td, pd)
    np.testing.assert_allclose(wi2, wi, atol=1e-12)
    np.testing.assert_allclose(wo2, wo, atol=1e-12)


def test_half_diff_at_theta_h_zero_and_theta_d_zero():
    wi = spherical_to_cartesian(0.7, 1.1)
    wo = reflect(wi)  # h is the normal
    th, ph, td, pd = to_half_diff(wi, wo)
    assert th == pytest.approx(0.0, abs=1e-15) and ph == 0.0
    assert td == pytest.approx(0.7, abs=1e-14)
    wi2, wo2 = from_half_diff(th, ph, td, pd)
    np.testing.assert_allclose(wi2, wi, atol=1e-14)
    np.testing.assert_allclose(wo2, wo, atol=1e-14)
    th, ph, td, pd = to_half_diff(wi, wi)  # wi = wo: d is the normal
    assert th == pytest.approx(0.7, abs=1e-14) and ph == pytest.approx(1.1, abs=1e-14)
    assert td < 1e-12
    wi2, wo2 = from_half_diff(th, ph, td, pd)
    np.testing.assert_allclose(wi2, wi, atol=1e-14)
    np.testing.assert_allclose(wo2, wi, atol=1e-14)
    wi2, wo2 = from_half_diff(0.7, 1.1, 0.0, 0.0)  # θd = 0 exactly
    np.testing.assert_allclose(wi2, wi, atol=1e-15)
    np.testing.assert_allclose(wo2, wi, atol=1e-15)


def test_half_diff_broadcast_shapes():
    wi = spherical_to_cartesian(np.full((4, 1), 0.3), np.zeros((4, 1)))
    wo = spherical_to_cartesian(np.linspace(0, 1, 5)[None, :], np.full((1, 5), 2.0))
    out = to_half_diff(wi, wo)
    assert all(a.shape == (4, 5) for a in out)


def test_half_vector_opposite_directions_is_normal():
    h = half_vector([[0.6, 0.0, 0.8]], [[-0.6, 0.0, -0.8]])
    np.testing.assert_array_equal(h, [[0.0, 0.0, 1.0]])
    h = half_vector([1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    np.testing.assert_allclose(h, [math.sqrt(0.5), math.sqrt(0.5), 0.0])


@FAST
@given(theta_up, phi_any)
def test_reflect_involution_and_mirror(t, p):
    w = spherical_to_cartesian(t, p)
    r = reflect(w)
    np.testing.assert_allclose(r, [-w[0], -w[1], w[2]], atol=1e-15)
    np.testing.assert_allclose(reflect(r), w, atol=1e-15)
    n = normalize([0.3, -0.2, 1.0])
    np.testing.assert_allclose(dot(reflect(w, n), n), dot(w, n), atol=1e-15)


@pytest.mark.parametrize("eta", [1.5, 2.42, 1.0 / 1.5, 1.0])
def test_refract_snell(eta):
    theta = np.radians(np.array([0.0, 10.0, 30.0, 41.0, 60.0, 89.0]))
    w = spherical_to_cartesian(theta, 0.4)
    wt, tir = refract(w, np.full(theta.shape, eta))
    np.testing.assert_allclose(np.linalg.norm(wt, axis=-1), 1.0, rtol=1e-14)
    sin_t = np.hypot(wt[:, 0], wt[:, 1])
    ok = ~tir
    np.testing.assert_allclose(sin_t[ok] * eta, np.sin(theta[ok]), atol=1e-14)
    assert np.all(wt[ok, 2] <= 0.0)  # transmitted below the surface
    # the transmitted ray lies in the plane of incidence, on the far side
    side = ok & (theta > 0)
    np.testing.assert_allclose(np.arctan2(wt[side, 1], wt[side, 0]) % (2 * np.pi), 0.4 + np.pi, atol=1e-12)
    if eta == 1.0:
        np.testing.assert_allclose(wt, -w, atol=1e-15)


def test_refract_total_internal_reflection():
    eta = 1.0 / 1.5
    critical = math.degrees(math.asin(eta))
    assert critical == pytest.approx(41.8103149, abs=1e-6)
    theta = np.radians([critical - 0.01, critical + 0.01, 60.0, 89.9])
    w = spherical_to_cartesian(theta, 0.0)
    wt, tir = refract(w, np.full(4, eta))
    np.testing.assert_array_equal(tir, [False, True, True, True])
    np.testing.assert_allclose(wt[1:], reflect(w[1:]), atol=1e-15)


@FAST
@given(theta_up, phi_any, st.floats(-10.0, 10.0), st.floats(-10.0, 10.0))
def test_rotation_composes_and_preserves(t, p, a, b):
    w = spherical_to_cartesian(t, p)
    r = rotate_about_normal(rotate_about_normal(w, a), b)
    np.testing.assert_allclose(r, rotate_about_normal(w, a + b), atol=1e-13)
    assert r[2] == w[2]
    _, p2 = cartesian_to_spherical(rotate_about_normal(w, a))
    if t > 1e-6:
        assert np.angle(np.exp(1j * (p2 - p - a))) == pytest.approx(0.0, abs=1e-9)


def test_rotation_quarter_turn():
    np.testing.assert_allclose(rotate_about_normal([1.0, 0.0, 0.0], math.pi / 2), [0.0, 1.0, 0.0], atol=1e-16)


@pytest.mark.parametrize("bad", [np.zeros(2), np.zeros((3, 2)), 1.0])
def test_geometry_rejects_bad_shapes(bad):
    with pytest.raises(DirectionError, match=r"\(\.\.\., 3\)"):
        reflect(bad)


def test_normalize_rejects_zero():
    with pytest.raises(DirectionError, match="zero-length"):
        normalize([[0.0, 0.0, 0.0]])
    np.testing.assert_allclose(normalize([[0.0, 3.0, 4.0]]), [[0.0, 0.6, 0.8]])


def test_azimuth_is_zero_on_the_z_axis_whatever_the_sign_of_zero():
    from sim.geometry import cartesian_to_spherical

    for w in ([-0.0, 0.0, 1.0], [0.0, -0.0, 1.0], [-0.0, -0.0, 1.0], [-0.0, -0.0, -1.0]):
        theta, phi = cartesian_to_spherical(w)
        assert phi == 0.0, (w, phi)


def test_half_diff_without_the_half_azimuth_gives_the_same_other_angles():
    """``azimuth_h=False`` (for isotropic tables) returns φh = 0 and bit-identical θh, θd, φd."""
    rng = np.random.default_rng(11)
    wi, wo = rng.normal(size=(500, 3)), rng.normal(size=(500, 3))
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    full = to_half_diff(wi, wo)
    iso = to_half_diff(wi, wo, azimuth_h=False)
    assert np.all(iso[1] == 0.0) and np.any(full[1] != 0.0)
    for k in (0, 2, 3):
        np.testing.assert_array_equal(iso[k], full[k])
