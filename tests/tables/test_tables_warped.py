"""tables.warped: the adaptive (VNDF-warped) parameterization of Dupuy & Jakob 2018 as a table."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.brdf import Distribution, Microfacet, from_spec
from sim.brdf.base import BRDF
from sim.errors import DirectionError
from tables import GridError, TableError
from tables import _warped_kernels as wk
from tables.metrics import cosine_weighted_rel_rmse, sample_pairs
from tables.warped import (
    NDF_TOLERANCE, WarpedTable, WarpGrid, check_ndf, luminance, model_ndf, recover_ndf,
)

THETA_I = np.radians([0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 85.0])


def gold(alpha: float) -> BRDF:
    return from_spec({"model": "microfacet", "distribution": "ggx", "alpha": alpha,
                      "fresnel": {"conductor": {"material": "Au"}}})


@pytest.fixture(scope="module")
def ggx_table():
    m = gold(0.3)
    return m, WarpedTable.from_brdf(m, theta_i=THETA_I, resolution=16, vndf_resolution=64)


class RetroConsistent(BRDF):
    """D(h) min(G1(wi), G1(wo)) / (4 cos θi cos θo): in retro-reflection exactly D G1 / (4 cos²θ)."""

    def __init__(self, dist: Distribution) -> None:
        self.dist = dist

    def _eval_rows(self, wi, wo, out):
        h = wi + wo
        h /= np.linalg.norm(h, axis=-1, keepdims=True)
        g = np.minimum(self.dist.G1(wi), self.dist.G1(wo))
        out[:, 0] = self.dist.D(h) * g / (4.0 * wi[:, 2] * wo[:, 2])


# ---------------------------------------------------------------- NDF numerics
def test_quadrature_reference_values():
    dist = Distribution("ggx", 0.3, 0.3)
    raw = dist.D(wk.unit_to_direction(wk.node_units(2, 512)))
    h, a = wk.ndf_quadrature(raw)
    assert abs(a @ h[:, 2] - 1.0) < 1e-4  # GGX is normalized: ∫ D cos θh dω = 1
    # σ(w) = cos θ (1 + Λ(w)) for a Smith microsurface (Heitz 2014, Eq. 7)
    sigma = wk.sigma_table(model_ndf(dist, (2, 128)), (2, 16))
    w = wk.unit_to_direction(wk.node_units(2, 16))
    # residual (3e-5 at 77°): D interpolated linearly between 128 nodes, not the quadrature
    np.testing.assert_allclose(sigma[:, :-1], (w[..., 2] * (1.0 + dist.Lambda(w)))[:, :-1], rtol=1e-4)
    assert sigma[0, 0] == pytest.approx(1.0, abs=1e-9)


def test_vndf_slices_are_densities_on_the_square():
    d = model_ndf(Distribution("ggx", 0.2, 0.2), (2, 128))
    sigma = wk.sigma_table(d, d.shape)
    v = wk.vndf_table(d, sigma, THETA_I, np.array([0.0]), True, (129, 129))
    x = np.linspace(0.0, 1.0, 129)
    mass = np.trapezoid(np.trapezoid(v, x, axis=-1), x, axis=-1)
    np.testing.assert_allclose(mass, 1.0, atol=2e-3)
    assert np.all(v >= 0.0)


def test_recover_ndf_from_retro_reflection():
    dist = Distribution("ggx", 0.25, 0.25)
    d = recover_ndf(RetroConsistent(dist), (2, 128))
    ref = model_ndf(dist, (2, 128))
    np.testing.assert_allclose(d, ref, rtol=2e-3)
    # the height-correlated model is not retro-consistent (G2(w, w) = 1/(1 + 2Λ) < G1): the
    # peak still agrees, the grazing tail does not
    d2 = recover_ndf(gold(0.25), (2, 128))
    assert d2[0, 0] == pytest.approx(ref[0, 0], rel=0.02)


def test_check_ndf_refuses_bad_ndfs():
    good = model_ndf(Distribution("ggx", 0.3, 0.3), (2, 64))
    assert check_ndf(good) is not None
    zero = good.copy()
    zero[:, 40] = 0.0
    with pytest.raises(TableError, match=r"NDF is 0 .*node \[0, 40\]"):
        WarpGrid.from_ndf(zero)
    with pytest.raises(TableError, match="integrates to .* not 1 within 0.001"):
        WarpGrid.from_ndf(good * (1.0 + 2 * NDF_TOLERANCE))
    assert WarpGrid.from_ndf(good * (1.0 + 0.5 * NDF_TOLERANCE), resolution=4, vndf_resolution=8).slices == (1, 8)
    nan = good.copy()
    nan[1, 3] = np.nan
    with pytest.raises(TableError, match="non-finite"):
        WarpGrid.from_ndf(nan)
    aniso = model_ndf(Distribution("ggx", 0.3, 0.1), (9, 64))
    with pytest.raises(TableError, match="depends on φh"):
        check_ndf(aniso, isotropic=True)
    with pytest.raises(TableError, match="2-D grid"):
        check_ndf(good[0])
    with pytest.raises(TableError, match="'model'"):
        WarpedTable.from_brdf(from_spec({"model": "lambertian", "albedo": 0.5}), ndf="model")


def test_zero_retro_reflection_is_refused():
    black = from_spec({"model": "lambertian", "albedo": 0.0})
    with pytest.raises(TableError, match="retro-reflection"):
        WarpedTable.from_brdf(black)


# ---------------------------------------------------------------- the table
def test_eval_reproduces_the_readings_at_the_nodes(ggx_table):
    m, t = ggx_table
    wi, wo, factor = t.grid.nodes()
    up = wo[..., 2] > 1e-3
    assert np.all(factor[up] > 0.0)
    f = m.eval(wi[up], wo[up])
    np.testing.assert_allclose(t.eval(wi[up], wo[up]), f, rtol=1e-7, atol=1e-9 * f.max())
    assert t.valid.shape == t.luminance.shape == (1, THETA_I.size, 16, 16)
    np.testing.assert_array_equal(t.valid, wo[..., 2] > 0.0)


def test_nodes_crowd_into_the_specular_lobe():
    t = WarpedTable.from_brdf(gold(0.05), theta_i=THETA_I[:3], resolution=16, vndf_resolution=64)
    wi, wo, _ = t.grid.nodes()
    mirror = wi * [-1.0, -1.0, 1.0]
    angle = np.degrees(np.arccos(np.clip(np.sum(wo * mirror, -1), -1.0, 1.0)))
    # GGX α = 0.05: half the visible normals lie within ~3° of the normal, so half the nodes
    # sit within ~6° of the mirror direction (a uniform grid would put 0.3 % there)
    assert np.median(angle) < 8.0


@pytest.mark.parametrize("alpha, limit", [(0.05, 0.015), (0.3, 0.025)])
def test_error_against_the_analytic_sample(alpha, limit):
    m = gold(alpha)
    t = WarpedTable.from_brdf(m, theta_i=THETA_I, resolution=16, vndf_resolution=64)
    wi, wo = sample_pairs(1 << 14, seed=5)
    err = cosine_weighted_rel_rmse(m.eval(wi, wo), t.eval(wi, wo), wi[:, 2])
    assert 1e-4 < err < limit  # measured 0.010 and 0.019


def test_lambertian_reference_value():
    lam = from_spec({"model": "lambertian", "albedo": [0.2, 0.5, 0.8]})
    t = WarpedTable.from_brdf(lam, theta_i=THETA_I, resolution=16, vndf_resolution=64)
    rho_pi = np.array([0.2, 0.5, 0.8]) / math.pi
    wi, wo = sample_pairs(4096, seed=1)
    # on a measured slice (normal incidence) only the square's bilinear interpolation errs
    f0 = t.eval([0.0, 0.0, 1.0], wo[wo[:, 2] > 0.5])
    np.testing.assert_allclose(f0, np.broadcast_to(rho_pi, f0.shape), rtol=0.01)
    # between slices the linear blend at fixed square points adds (measured 0.033)
    assert cosine_weighted_rel_rmse(lam.eval(wi, wo), t.eval(wi, wo), wi[:, 2]) < 0.04
    assert t.is_isotropic and not t.is_reciprocal


def test_n_dimensional_input_and_extremes(ggx_table):
    _, t = ggx_table
    rng = np.random.default_rng(3)
    wi = rng.normal(size=(4, 1, 3))
    wi[..., 2] = np.abs(wi[..., 2])
    wi /= np.linalg.norm(wi, axis=-1, keepdims=True)
    wo = wi[:, 0][None, :, :] * [-1.0, -1.0, 1.0]
    f = t.eval(wi, wo)
    assert f.shape == (4, 4, 3) and np.all(np.isfinite(f)) and np.all(f >= 0.0)
    np.testing.assert_allclose(f[np.arange(4), np.arange(4)], t.eval(wi[:, 0], wo[0]))
    normal = [0.0, 0.0, 1.0]
    grazing = [math.sqrt(1.0 - 1e-24), 0.0, 1e-12]
    assert np.all(np.isfinite(t.eval(normal, grazing))) and np.all(np.isfinite(t.eval(grazing, grazing)))
    assert np.all(t.eval(normal, [0.6, 0.0, -0.8]) == 0.0) and np.all(t.eval([0.6, 0.0, -0.8], normal) == 0.0)
    assert np.all(t.eval(normal, [1.0, 0.0, 0.0]) == 0.0)
    for bad in ([np.nan, 0.0, 1.0], [np.inf, 0.0, 0.0], [0.0, 0.0, 2.0]):
        with pytest.raises(DirectionError):
            t.eval(bad, normal)


def test_from_readings_and_bad_values(ggx_table):
    m, t = ggx_table
    wi, wo, _ = t.grid.nodes()
    again = WarpedTable.from_readings(t.grid, m.eval(wi, wo))
    np.testing.assert_array_equal(again.values, t.values)
    with pytest.raises(GridError, match="readings must have shape"):
        WarpedTable.from_readings(t.grid, np.ones((1, 2, 16, 16, 3)))
    bad = t.values.copy()
    bad[0, 1, 2, 3, 4] = np.inf
    with pytest.raises(GridError, match="finite; 1 are not"):
        WarpedTable(t.grid, bad)
    with pytest.raises(GridError, match="values must have shape"):
        WarpedTable(t.grid, t.values[:, :3])
    with pytest.raises(GridError, match="wavelengths"):
        WarpedTable(t.grid, t.values, wavelengths_nm=(500.0,))
    with pytest.raises(GridError, match="theta_i"):
        WarpGrid.from_ndf(t.grid.ndf, theta_i=[0.0, 2.0])
    with pytest.raises(GridError, match="resolution"):
        WarpGrid.from_ndf(t.grid.ndf, resolution=1)


def test_luminance_weights():
    v = np.zeros((1, 1, 3, 2, 2))
    v[:, :, 1] = 1.0
    assert np.allclose(luminance(v, None), 0.7152)
    flat = np.ones((1, 1, 5, 2, 2))
    assert np.allclose(luminance(flat, (400.0, 500.0, 550.0, 600.0, 700.0)), 1.0)
    green = np.zeros((1, 1, 3, 1, 1))
    green[0, 0, 1] = 1.0  # 555 nm is near ȳ's peak, 400 nm far in its tail
    assert luminance(green, (400.0, 555.0, 700.0)).item() > 0.8


def test_anisotropic_grid_round_trip():
    dist = Distribution("ggx", 0.3, 0.15)
    m = Microfacet(dist)
    phi = np.radians([-180.0, -135.0, -90.0, -45.0, 0.0, 45.0, 90.0, 135.0, 180.0])
    t = WarpedTable.from_brdf(m, ndf_shape=(33, 64), theta_i=THETA_I[:5], phi_i=phi, resolution=12,
                              vndf_resolution=48)
    assert not t.isotropic and t.grid.reduction == 1
    wi, wo, _ = t.grid.nodes()
    up = (wo[..., 2] > 1e-3) & (np.abs(wi[..., 1]) > 1e-6)  # φi = ±180° nodes alias at the seam
    np.testing.assert_allclose(t.eval(wi[up], wo[up]), m.eval(wi[up], wo[up]), rtol=1e-6, atol=1e-9)
