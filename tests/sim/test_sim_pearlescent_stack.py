"""The coated platelet's thin-film stack (sim.brdf.pearlescent.stack): optics reference values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.brdf.pearlescent.stack import platelet_rt, stack_rt, tio2_index
from sim.brdf.thin_film import film_reflectance

WAVES = np.array([700.0, 546.1, 435.8])
COSINES = np.linspace(0.0, 1.0, 41)


def test_one_layer_is_the_thin_film_airy_sum():
    for eta, d, base in ((1.38, 99.0, 1.52), (2.4, 90.0, 1.56), (1.2, 777.0, 3.0 + 0.5j)):
        r, _ = stack_rt(COSINES, [1.0, eta, base], [d], WAVES)
        np.testing.assert_allclose(r, film_reflectance(COSINES, eta, d, [base], WAVES), rtol=0, atol=1e-14)


def test_quarter_wave_coating_between_binder_and_mica():
    """R = ((n0 n2 - n1²)/(n0 n2 + n1²))² at normal incidence (Born & Wolf Sec. 1.6.4)."""
    n0, n1, n2 = 1.5, 2.4, 1.56
    r, t = stack_rt(1.0, [n0, n1, n2], [546.1 / (4 * n1)], [546.1])
    assert r[0] == pytest.approx(((n0 * n2 - n1**2) / (n0 * n2 + n1**2)) ** 2, rel=1e-12)
    assert r[0] + t[0] == pytest.approx(1.0, abs=1e-14)


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(1.0, 3.0), st.floats(0.0, 400.0), st.floats(1.3, 1.8),
       st.floats(0.0, 3000.0), st.floats(0.0, 800.0), st.floats(0.0, 0.5))
def test_energy(cos, n_coat, d_coat, n_sub, d_sub, dev, k):
    """R + T = 1 for a clear platelet, < 1 when the coating absorbs; both in [0, 1]."""
    r, t = platelet_rt(cos, WAVES, 1.5, n_coat, d_coat, n_sub, d_sub, dev)
    assert np.all((r >= 0) & (t >= 0))
    np.testing.assert_allclose(r + t, 1.0, atol=1e-9)
    r, t = platelet_rt(cos, WAVES, 1.5, n_coat + 1j * k, d_coat, n_sub, d_sub, dev)
    assert np.all(r + t <= 1.0 + 1e-12)


def test_averaged_substrate_against_sampled_thicknesses():
    rng = np.random.default_rng(1)
    d = rng.normal(560.4, 179.3, 40000)
    n = tio2_index(WAVES)
    r, _ = stack_rt(np.array([0.7])[:, None], [1.5, n, 1.56, n, 1.5], [90.0, d[:, None], 90.0], WAVES)
    np.testing.assert_allclose(r.mean(axis=1), platelet_rt([0.7], WAVES, 1.5, n, 90.0, 1.56, 560.4, 179.3)[0], atol=3e-3)


def test_thick_spread_substrate_is_incoherent_and_bare_mica_without_coating():
    """σ >> λ: the incoherent slab, 2 R1 / (1 + R1); coating 0: the film average of the bare slab."""
    r1 = ((1.56 - 1.5) / 3.06) ** 2
    assert platelet_rt(1.0, [546.1], 1.5, 2.6, 0.0, 1.56, 5000.0, 3000.0)[0][0] == pytest.approx(2 * r1 / (1 + r1), rel=1e-9)
    bare = platelet_rt(COSINES, WAVES, 1.0, 2.6, 0.0, 1.56, 550.0, 0.0)[0]
    np.testing.assert_allclose(bare, film_reflectance(COSINES, 1.56, 550.0, [1.0], WAVES), atol=1e-13)


def test_grazing_and_total_reflection_in_the_substrate():
    r, t = platelet_rt([0.0, 0.3, 0.9], WAVES, 1.7, 2.6, 90.0, 1.56, 560.4, 179.3)
    assert np.all(r[0] == 1.0) and np.all(t[0] == 0.0)
    np.testing.assert_allclose(r + t, 1.0, atol=1e-9)  # the decaying branch (q_s imaginary at cos 0.3)
    assert np.all(np.isfinite(r))


def test_tio2_dispersion_devore():
    np.testing.assert_allclose(tio2_index(WAVES), [2.5512, 2.6520, 2.8530], atol=1e-3)


def _peak_wavelength(cos_binder: float, n_film: float, d: float, layers: str) -> float:
    waves = np.linspace(380.0, 780.0, 4001)
    if layers == "film":
        r, _ = stack_rt(cos_binder, [1.5, n_film, 1.56], [d], waves)
    else:
        r, _ = platelet_rt(cos_binder, waves, 1.5, n_film, d, 1.56, 560.4, 179.3)
    return float(waves[np.argmax(r)])


@pytest.mark.parametrize("theta_deg", [0.0, 30.0, 50.0])
def test_first_order_maximum_follows_the_film_thickness(theta_deg):
    """A high-index film on a lower-index substrate reflects most where 2 n d cos θt = λ/2
    (m = 1: the π shift at the top interface only), and the maximum moves to the blue as
    the angle grows; the averaged platelet follows the same law within 2 %."""
    n, d = 2.5, 55.0
    cos_b = math.cos(math.radians(theta_deg))
    cos_t = math.sqrt(1.0 - (1.5 / n) ** 2 * (1.0 - cos_b**2))
    expected = 4.0 * n * d * cos_t
    assert _peak_wavelength(cos_b, n, d, "film") == pytest.approx(expected, abs=0.2)
    assert _peak_wavelength(cos_b, n, d, "platelet") == pytest.approx(expected, rel=0.02)
