"""sim.fresnel: reference values (dielectric, diamond, TIR, conductors), an independent
complex-arithmetic reference (Born & Wolf Eq. 1.5.20 with N = n + ik) up to k = 1e4,
polarization, Schlick, named metals, and the BRDF kernels' fast conductor path."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from sim.brdf import Distribution, Microfacet
from sim.errors import ParameterError
from sim.fresnel import Fresnel, conductor, dielectric, metal_index, metal_names, schlick

COS = lambda deg: math.cos(math.radians(deg))  # noqa: E731


def reference_rs_rp(cos_i: float, n: float, k: float) -> tuple[float, float]:
    """Textbook Fresnel with Python complex numbers: r_s, r_p for N = n + ik (from vacuum)."""
    N2 = complex(n, k) ** 2
    s2 = 1.0 - cos_i * cos_i
    q = cmath.sqrt(N2 - s2)
    rs = (cos_i - q) / (cos_i + q)
    rp = (N2 * cos_i - q) / (N2 * cos_i + q)
    return abs(rs) ** 2, abs(rp) ** 2


@pytest.mark.parametrize("deg, expected", [
    (0, 0.04), (30, 0.0415226), (45, 0.0502399), (60, 0.0891867), (80, 0.3877044), (89, 0.9041849)])
def test_dielectric_glass_reference(deg, expected):
    assert dielectric(COS(deg), 1.5) == pytest.approx(expected, abs=5e-8)


def test_dielectric_diamond_and_inverse_eta():
    assert dielectric(1.0, 2.42) == pytest.approx(0.1723949, abs=5e-8)
    eta = 1 / 1.5
    assert dielectric(COS(30), eta) == pytest.approx(0.0551902, abs=5e-8)
    critical = 41.8103
    assert dielectric(COS(critical - 1e-3), eta) < 0.99
    np.testing.assert_array_equal(dielectric(np.cos(np.radians([critical + 1e-3, 60, 89.9, 90])), eta), 1.0)


def test_dielectric_index_matched_is_exactly_zero():
    np.testing.assert_array_equal(dielectric(np.cos(np.radians(np.linspace(0, 90, 91))), 1.0), 0.0)
    rs, rp = dielectric(np.linspace(0, 1, 11), 1.0, polarized=True)
    np.testing.assert_array_equal(rs, 0.0)
    np.testing.assert_array_equal(rp, 0.0)


def test_dielectric_polarized_brewster_and_mean():
    brewster = math.atan(1.5)
    rs, rp = dielectric(math.cos(brewster), 1.5, polarized=True)
    assert rp == pytest.approx(0.0, abs=1e-30)
    ref_s, ref_p = reference_rs_rp(math.cos(brewster), 1.5, 0.0)
    assert rs == pytest.approx(ref_s, rel=1e-13)
    c = np.cos(np.radians([0, 20, 50, 70, 85]))
    rs, rp = dielectric(c, 1.5, polarized=True)
    np.testing.assert_allclose(0.5 * (rs + rp), dielectric(c, 1.5), rtol=1e-15)
    assert np.all(rs >= rp)


@pytest.mark.parametrize("name, n, k, expected", [
    ("Ag", 0.124375, 3.348125, (0.960118, 0.956204, 0.995194)),
    ("Au", 0.3455, 2.730625, (0.850864, 0.846512, 0.986200)),
    ("Cu", 0.950375, 2.5765, (0.635952, 0.637769, 0.962634)),
])
def test_conductor_reference(name, n, k, expected):
    values = conductor(np.cos(np.radians([0.0, 60.0, 89.0])), n, k)
    np.testing.assert_allclose(values, expected, atol=6e-7)


@settings(max_examples=150, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.01, 10.0), st.floats(0.0, 1e4))
def test_conductor_matches_complex_reference(cos_i, n, k):
    assume(not (cos_i == 0.0 and n == 1.0 and k == 0.0))  # the textbook form is 0/0 there
    rs, rp = conductor(cos_i, n, k, polarized=True)
    ref_s, ref_p = reference_rs_rp(cos_i, n, k)
    for got, ref in ((rs, ref_s), (rp, ref_p)):
        assert 0.0 <= got <= 1.0
        assert got == pytest.approx(ref, rel=1e-10, abs=1e-14)
        assert 1.0 - got == pytest.approx(1.0 - ref, rel=1e-6, abs=1e-14)  # no cancellation near 1


@pytest.mark.parametrize("k", [10.0, 100.0, 1e3, 1e4])
def test_conductor_large_k_stays_in_unit_interval(k):
    c = np.concatenate([np.linspace(0, 1, 201), [1e-300, 1 - 1e-16]])
    rs, rp = conductor(c, 0.05, k, polarized=True)
    for r in (rs, rp):
        assert np.all(np.isfinite(r)) and np.all((r >= 0) & (r <= 1))
    for ci, a, b in zip(c[::20], rs[::20], rp[::20]):
        ref_s, ref_p = reference_rs_rp(float(ci), 0.05, k)
        assert 1 - a == pytest.approx(1 - ref_s, rel=1e-6, abs=1e-15)
        assert 1 - b == pytest.approx(1 - ref_p, rel=1e-6, abs=1e-15)


def test_conductor_with_zero_k_is_dielectric():
    c = np.linspace(0, 1, 33)
    np.testing.assert_allclose(conductor(c, 1.5, 0.0), dielectric(c, 1.5), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(conductor(c, 1 / 1.5, 0.0), dielectric(c, 1 / 1.5), rtol=1e-12, atol=1e-15)


def test_schlick():
    c = np.array([1.0, 0.8, 0.5, 0.1, 0.0])
    np.testing.assert_allclose(schlick(c, 0.04), 0.04 + 0.96 * (1 - c) ** 5, rtol=1e-15)
    assert schlick(0.0, 0.3) == 1.0 and schlick(1.0, 0.3) == 0.3
    # Schlick underestimates the exact glass curve below 70°, by at most 0.02 (near 60°)
    c = np.cos(np.radians(np.linspace(0, 70, 15)))
    gap = dielectric(c, 1.5) - schlick(c, 0.04)
    assert np.all(gap >= -1e-15) and 0.015 < gap.max() < 0.02


def test_named_metals():
    assert {"Ag", "Al", "Au", "Cr", "Cu", "Hg"} <= set(metal_names())
    n, k = metal_index("Au", [700.0, 546.1, 435.8])
    assert n.shape == (3,) and np.all(n > 0) and np.all(k > 1)
    assert n[0] < n[2]  # gold reflects red better than blue
    au = Fresnel.metal("Au").evaluate(np.array([1.0]))
    assert au.shape == (1, 3) and au[0, 0] > au[0, 2]
    with pytest.raises(ParameterError, match="unknown metal 'Unobtainium'"):
        metal_index("Unobtainium")
    with pytest.raises(ParameterError, match=r"must lie in \[.*\] nm"):
        metal_index("Au", [100.0])


@pytest.mark.parametrize("bad", [dict(eta=-1.0), dict(eta=0.0), dict(eta=math.nan)])
def test_dielectric_rejects_bad_eta(bad):
    with pytest.raises(ParameterError, match="eta must be finite and > 0"):
        dielectric(0.5, bad["eta"])


def test_conductor_and_schlick_reject_bad_parameters():
    with pytest.raises(ParameterError, match="k must be finite and >= 0"):
        conductor(0.5, 1.0, -1.0)
    with pytest.raises(ParameterError, match=r"f0 must lie in \[0, 1\]"):
        schlick(0.5, 1.5)


@pytest.mark.parametrize("n, k", [(0.2, 3.0), (1.5, 0.0), (0.05, 1e4), (2.0, 1e-3)])
def test_kernel_fast_conductor_matches_exact(n, k):
    """The microfacet kernel's branch-free conductor equals the exact Fresnel at wi·h."""
    rng = np.random.default_rng(3)
    wi = rng.normal(size=(500, 3))
    wo = rng.normal(size=(500, 3))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]), np.abs(wo[:, 2])
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    dist = Distribution("ggx", 0.3, 0.3)
    with_f = Microfacet(dist, Fresnel.conductor_nk(n, k)).eval(wi, wo)[:, 0]
    without = Microfacet(dist).eval(wi, wo)[:, 0]
    h = wi + wo
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    expected = conductor(np.einsum("ij,ij->i", wi, h), n, k)
    np.testing.assert_allclose(with_f, without * expected, rtol=1e-12, atol=1e-300)
