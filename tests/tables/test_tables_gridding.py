"""Gridding scattered readings: exact on the grid, weighted elsewhere, symmetries, masks."""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest

from sim.brdf import Distribution, Lambertian, Microfacet
from sim.fresnel import Fresnel
from sim.geometry import spherical_to_cartesian
from tables import GridError, ScatteredSamples, Table, halfdiff3, new_batch, spherical4
from tables.formats.astm import read_astm
from tables.gridding import embed, grid, samples_from_readings
from tables.store import FLAG_BLIND

ASTM = sorted((pathlib.Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "measured"
               / "cornell_astm").glob("*.astm"))
GOLD = Microfacet(Distribution("ggx", 0.3, 0.3), Fresnel.metal("Au"))


def _node_samples(param, brdf, unc=0.01):
    wi, wo = param.directions(param.node_coords().reshape(-1, param.ndim))
    up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    return ScatteredSamples(wi[up], wo[up], brdf.eval(wi[up], wo[up]), unc)


def _random_samples(rng, n, brdf, max_theta=1.5):
    ti = np.arccos(rng.uniform(math.cos(max_theta), 1, n))
    to = np.arccos(rng.uniform(math.cos(max_theta), 1, n))
    wi = spherical_to_cartesian(ti, rng.uniform(0, 2 * math.pi, n))
    wo = spherical_to_cartesian(to, rng.uniform(0, 2 * math.pi, n))
    return ScatteredSamples(wi, wo, brdf.eval(wi, wo))


@pytest.mark.parametrize("param", [halfdiff3(10, 10, 20), spherical4(5, 10, 5, 10)])
def test_readings_on_the_grid_are_reproduced_exactly(param):
    s = _node_samples(param, GOLD)
    g = grid(s, param)
    ref = Table.from_brdf(GOLD, param)
    np.testing.assert_array_equal(g.mask, ref.mask)
    np.testing.assert_allclose(g.values[g.mask], ref.values[ref.mask], rtol=1e-12)
    np.testing.assert_allclose(g.uncertainty[g.mask], 0.01 / math.sqrt(2) if param.kind == "spherical4" else 0.01,
                               rtol=0.5)


def test_scattered_readings_interpolate_smoothly():
    p = halfdiff3(8, 8, 16)
    s = _random_samples(np.random.default_rng(0), 30000, GOLD)
    g = grid(s, p)
    ref = Table.from_brdf(GOLD, p)
    both = g.mask & ref.mask
    assert both.sum() > 0.8 * ref.mask.sum()
    rel = np.abs(g.values[both] - ref.values[both]) / (ref.values[both] + 0.05)
    assert np.median(rel) < 0.05
    assert g.uncertainty is None and g.provenance["gridding"]["samples"] == 30000


def test_uncertainty_weights_favour_precise_readings():
    p = halfdiff3(4, 4, 8)
    rng = np.random.default_rng(1)
    s = _random_samples(rng, 4000, Lambertian(0.5))
    vals = np.where(np.arange(s.count)[:, None] % 2 == 0, 1.0, 3.0)
    unc = np.where(np.arange(s.count)[:, None] % 2 == 0, 0.01, 10.0)
    g = grid(ScatteredSamples(s.wi, s.wo, vals, unc), p, exact_tol=0.0)
    assert np.all(np.abs(g.values[g.mask] - 1.0) < 0.01)
    assert np.all(g.uncertainty[g.mask] < 0.01)


def test_no_support_is_masked_and_isotropy_fills_azimuths():
    p = spherical4(6, 8, 6, 8)
    rng = np.random.default_rng(2)
    n = 6000
    # every sample has φi = 0 and θi, θo < 45°
    ti, to = rng.uniform(0, math.pi / 4, n), rng.uniform(0, math.pi / 4, n)
    wi = spherical_to_cartesian(ti, np.zeros(n))
    wo = spherical_to_cartesian(to, rng.uniform(0, 2 * math.pi, n))
    lam = Lambertian(0.4)
    s = ScatteredSamples(wi, wo, lam.eval(wi, wo))
    iso = grid(s, p, reciprocal=False, bandwidth=0.08)
    assert np.all(iso.mask[:2, :, :2])  # θ < 30°: every φi cell is supported through isotropy
    assert not np.any(iso.mask[5, :, 5])  # θi = θo = 82.5°: far from every sample, masked
    np.testing.assert_allclose(iso.values[iso.mask], 0.4 / math.pi, rtol=1e-7)  # stored as float32
    aniso = grid(s, p, reciprocal=False, isotropic=False, bandwidth=0.08)
    assert aniso.mask.sum() < iso.mask.sum()


def test_samples_from_readings_drop_flagged_rows():
    rows = new_batch(3, 1, actual=[[0.1, 0, 0.2, 1.0]] * 3, value=[[0.3], [0.4], [0.5]],
                     uncertainty=0.01, flags=[0, FLAG_BLIND, 0])
    s = samples_from_readings(rows)
    assert s.count == 2 and s.values[:, 0].tolist() == [0.3, 0.5]
    np.testing.assert_allclose(s.wi[0], spherical_to_cartesian(0.1, 0.0))


def test_embedding_is_reciprocal_mirror_and_errors():
    rng = np.random.default_rng(3)
    s = _random_samples(rng, 10, GOLD)
    e, f = embed(s.wi, s.wo, True), embed(s.wo, s.wi, True)
    np.testing.assert_allclose(e[:, 0], f[:, 0], atol=1e-12)
    np.testing.assert_allclose(e[:, 1:3], -f[:, 1:3], atol=1e-9)
    with pytest.raises(GridError, match="bandwidth"):
        grid(s, halfdiff3(4, 4, 8), bandwidth=-1.0)


@pytest.mark.skipif(not ASTM, reason="Cornell ASTM data not found beside the checkout")
def test_cornell_astm_grids_to_a_spectral_table():
    s = read_astm(ASTM[0])
    g = grid(s, halfdiff3(12, 12, 24))
    assert g.channels == 31 and g.wavelengths_nm == s.wavelengths_nm
    assert 0.2 < g.mask.mean() < 1.0 and np.all(np.isfinite(g.values)) and np.all(g.values >= 0)
    f = g.eval(s.wi, s.wo)
    rel = np.abs(f - s.values) / (s.values + 0.01)
    assert np.median(rel) < 0.15
