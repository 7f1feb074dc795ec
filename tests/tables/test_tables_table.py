"""Table: parameterizations, BRDF conventions, masks, albedo, slices, hemisphere images."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.brdf import Distribution, Lambertian, Microfacet
from sim.errors import DirectionError
from sim.fresnel import Fresnel
from sim.geometry import spherical_to_cartesian
from tables import GridError, Table, halfdiff3, halfdiff4, spherical4


def _random_pairs(rng, n):
    ti, to = np.arccos(rng.uniform(0.05, 1, n)), np.arccos(rng.uniform(0.05, 1, n))
    return (spherical_to_cartesian(ti, rng.uniform(0, 2 * math.pi, n)),
            spherical_to_cartesian(to, rng.uniform(0, 2 * math.pi, n)))


@pytest.fixture(scope="module")
def gold():
    return Microfacet(Distribution("ggx", 0.3, 0.3), Fresnel.metal("Au"))


@pytest.mark.parametrize("param", [spherical4(6, 12, 6, 12), halfdiff3(9, 9, 18), halfdiff4(8, 16, 8, 16)])
def test_node_directions_map_back_to_their_coordinates(param):
    coords = param.node_coords().reshape(-1, param.ndim)
    wi, wo = param.directions(coords)
    back = param.coords(wi, wo)
    for d, a in enumerate(param.axes):
        diff = back[:, d] - coords[:, d]
        if a.period:
            diff = (diff + a.period / 2) % a.period - a.period / 2
        np.testing.assert_allclose(diff, 0.0, atol=1e-9)


def test_lambertian_table_is_exact_and_albedo_matches():
    lam = Lambertian([0.2, 0.5, 0.8])
    for param in (halfdiff3(10, 10, 20), spherical4(8, 16, 8, 16)):
        t = Table.from_brdf(lam, param, dtype=np.float64)
        wi, wo = _random_pairs(np.random.default_rng(0), 500)
        np.testing.assert_allclose(t.eval(wi, wo), lam.eval(wi, wo), rtol=1e-12)
        t32 = Table.from_brdf(lam, param)  # the default, float32: exact to its rounding
        np.testing.assert_allclose(t32.eval(wi, wo), lam.eval(wi, wo), rtol=3e-7)  # a few float32 ulps
        np.testing.assert_allclose(t.albedo(np.array([0.0, 0.0, 1.0])), [0.2, 0.5, 0.8], rtol=1e-3)


def test_merl_resolution_table_approximates_gold(gold):
    t = Table.from_brdf(gold, halfdiff3())
    wi, wo = _random_pairs(np.random.default_rng(1), 2000)
    ref, got = gold.eval(wi, wo), t.eval(wi, wo)
    rel = np.abs(got - ref) / (ref + 1e-3)
    assert np.median(rel) < 0.01
    assert t.is_reciprocal
    np.testing.assert_allclose(t.eval(wo, wi), got, rtol=1e-9)


def test_eval_conventions_shapes_horizon_and_bad_input(gold):
    t = Table.from_brdf(gold, halfdiff3(16, 16, 32))
    wi = np.array([0.0, 0.0, 1.0])
    wo = spherical_to_cartesian(np.linspace(0, 1.2, 6).reshape(2, 3), 0.4)
    assert t.eval(wi, wo).shape == (2, 3, 3)
    assert t.eval(wo[:, None, :, None], wo[None, :, None]).shape == (2, 2, 3, 3, 3)
    below = np.array([0.6, 0.0, -0.8])
    assert np.all(t.eval(wi, below) == 0.0) and np.all(t.eval(below, wi) == 0.0)
    grazing = np.array([1.0, 0.0, 0.0])
    assert np.all(np.isfinite(t.eval(wi, grazing)))
    for bad in ([np.nan, 0, 1], [0, 0, 2.0], [np.inf, 0, 0]):
        with pytest.raises(DirectionError):
            t.eval(wi, np.array(bad, dtype=float))


@settings(max_examples=40, deadline=None)
@given(st.floats(0, math.pi / 2), st.floats(-10, 10), st.floats(0, math.pi / 2), st.floats(-10, 10))
def test_eval_finite_nonnegative_and_periodic_in_phi(ti, pi_, to, po):
    t = _SPH
    wi, wo = spherical_to_cartesian(ti, pi_), spherical_to_cartesian(to, po)
    f = t.eval(wi, wo)
    assert np.all(np.isfinite(f)) and np.all(f >= 0)
    f2 = t.eval(spherical_to_cartesian(ti, pi_ + 2 * math.pi), spherical_to_cartesian(to, po - 2 * math.pi))
    np.testing.assert_allclose(f, f2, rtol=1e-9, atol=1e-12)


_SPH = Table.from_brdf(Microfacet(Distribution("ggx", 0.4, 0.4), Fresnel.metal("Au")), spherical4(9, 18, 9, 18))


def test_masked_cells_fall_back_to_nearest_valid_never_zero():
    p = halfdiff3(6, 6, 12)
    vals = np.full(p.shape + (1,), 2.0)
    mask = np.zeros(p.shape, bool)
    mask[0, 0, 0] = True
    vals[0, 0, 0] = 7.0
    t = Table(p, vals, mask)
    wi, wo = _random_pairs(np.random.default_rng(2), 50)
    np.testing.assert_array_equal(t.eval(wi, wo)[..., 0], 7.0)
    with pytest.raises(GridError, match="finite"):
        Table(p, np.full(p.shape, np.nan))
    t2 = Table(p, np.where(mask[..., None], vals, np.nan), mask)  # NaN allowed where masked
    assert np.all(np.isfinite(t2.eval(wi, wo)))


def test_methods_agree_on_nodes_and_cubic_is_close(gold):
    p = halfdiff3(16, 16, 32)
    t = Table.from_brdf(gold, p)
    coords = p.node_coords()[3:5, 2:6, ::5].reshape(-1, 3)
    wi, wo = p.directions(coords)
    expect = t.values[3:5, 2:6, ::5].reshape(-1, 3)
    for m, rtol in (("nearest", 1e-9), ("linear", 1e-9), ("cubic", 2e-4)):  # scipy's spline solve is iterative
        np.testing.assert_allclose(t.with_method(m).eval(wi, wo), expect, rtol=rtol, atol=1e-9)
    with pytest.raises(GridError):
        t.with_method("spline")


def test_slice_and_hemisphere():
    p = halfdiff3(10, 12, 20)
    lam = Lambertian(0.5)
    t = Table.from_brdf(lam, p)
    img = t.slice(phi_d=math.pi / 2)
    assert img.shape == (10, 12, 1)
    np.testing.assert_allclose(img, 0.5 / math.pi)
    hemi = t.hemisphere(np.array([0.0, 0.0, 1.0]), size=16)
    assert hemi.shape == (16, 16, 1)
    assert hemi[8, 8, 0] == pytest.approx(0.5 / math.pi) and hemi[0, 0, 0] == 0.0
    with pytest.raises(GridError, match="unknown axis"):
        t.slice(theta_x=0.1)


def test_constructor_validation():
    p = halfdiff3(4, 4, 8)
    with pytest.raises(GridError, match="grid shape"):
        Table(p, np.ones((4, 4, 7, 3)))
    with pytest.raises(GridError, match="mask"):
        Table(p, np.ones(p.shape), mask=np.ones((2, 2), bool))
    with pytest.raises(GridError, match="wavelengths"):
        Table(p, np.ones(p.shape + (2,)), wavelengths_nm=[500.0])
    with pytest.raises(GridError, match="Parameterization"):
        Table("halfdiff3", np.ones(p.shape))


def test_one_direction_against_many_on_tables_and_encoded_tables():
    """The BRDF base hands (M, 3) rows to every kernel, also when one direction is broadcast."""
    from tables.codecs import encode

    table = Table.from_brdf(Lambertian(0.4), halfdiff3(6, 6, 6))
    wo = np.array([[0.0, 0.6, 0.8], [0.6, 0.0, 0.8], [0.0, 0.0, 1.0]])
    for brdf in (table, encode(table, "lossless")):
        f = brdf.eval(np.array([0.0, 0.0, 1.0]), wo)
        assert f.shape == (3, 1)
        np.testing.assert_allclose(f, 0.4 / np.pi, rtol=3e-7)  # a float32 table: a few ulps
