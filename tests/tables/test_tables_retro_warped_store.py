"""tables.retro (the NDF from near-retro-reflection), tables.warped_fill and tables.h5warped."""

from __future__ import annotations

import math

import h5py
import numpy as np
import pytest

from sim.brdf import from_spec
from tables import StoreError
from tables import _warped_kernels as wk
from tables.h5warped import load_ndf, load_warped, read_warped_group, write_warped_group
from tables.metrics import cosine_weighted_rel_rmse, sample_pairs
from tables.retro import (
    NDFError, lobe_peak, ndf_error, ndf_from_retro, offset_bias, retro_g, split_directions, unique_nodes,
)
from tables.store import CampaignStore
from tables.warped import WarpedTable, WarpGrid, model_ndf
from tables.warped_fill import from_partial_readings, harmonic_fill


def gold(alpha: float):
    return from_spec({"model": "microfacet", "distribution": "ggx", "alpha": alpha,
                      "fresnel": {"conductor": {"material": "Au"}}})


def test_split_directions_keep_the_half_vector_and_the_separation():
    w = wk.retro_nodes((2, 9))
    wi, wo = split_directions(w, math.radians(6.0))
    h = (wi + wo) / np.linalg.norm(wi + wo, axis=-1, keepdims=True)
    np.testing.assert_allclose(h, w, atol=1e-12)
    gamma = np.degrees(np.arccos(np.clip(np.sum(wi * wo, -1), -1, 1)))
    np.testing.assert_allclose(gamma, 6.0, atol=1e-6)
    np.testing.assert_allclose(wi[:, 2], math.cos(math.radians(3.0)) * w[:, 2], atol=1e-12)  # θi <= θ


def test_unique_nodes_reference_values():
    keep, source = unique_nodes((2, 4))  # isotropic: both rows one direction
    assert keep.tolist() == [0, 1, 2, 3] and source.tolist() == [0, 1, 2, 3] * 2
    keep, source = unique_nodes((4, 3))  # φh = -180°, -60°, 60°, 180°: row 3 is row 0; the pole once
    assert keep.tolist() == [0, 1, 2, 4, 5, 7, 8]
    assert source.tolist() == [0, 1, 2, 0, 3, 4, 0, 5, 6, 0, 1, 2]


@pytest.mark.parametrize("alpha, limit", [(0.05, 0.035), (0.3, 0.012)])
def test_ndf_recovered_at_an_offset_matches_the_models_d(alpha, limit):
    m = gold(alpha)
    at_offset, exact, bias = offset_bias(m, (2, 32), math.radians(6.0))
    assert at_offset.converged and at_offset.iterations < 50
    err = ndf_error(at_offset.ndf, m.distribution)
    assert err < limit  # the grid's resolution dominates: the model's own D sampled at 32 nodes
    assert err < 1.5 * ndf_error(model_ndf(m.distribution, (2, 32)), m.distribution) + 0.005
    assert bias < 1e-3  # symmetric about w: h = w exactly; F(3°) ≈ F(0), G2 ≈ G1
    # the peak is 1/(π α²) for GGX
    assert lobe_peak(at_offset.ndf) == pytest.approx(1.0 / alpha ** 2, rel=0.05)


def test_wrong_ndf_fails_the_error_and_a_flat_sample_has_no_lobe():
    m = gold(0.3)
    assert ndf_error(model_ndf(gold(0.2).distribution, (2, 32)), m.distribution) > 0.3
    lamb = from_spec({"model": "lambertian", "albedo": [0.8]})
    r, _, _ = offset_bias(lamb, (2, 32), math.radians(6.0))
    assert lobe_peak(r.ndf) == pytest.approx(1.92, abs=0.05)


def test_blind_nodes_are_filled_and_marked_and_bad_data_refused():
    m, shape = gold(0.3), (2, 16)
    w = wk.retro_nodes(shape)
    wi, wo = split_directions(w, math.radians(6.0))
    g = retro_g(m.eval(wi, wo), wi, wo, w).reshape(shape)
    usable = np.ones(shape, bool)
    usable[:, -2:] = False  # the grazing nodes
    r = ndf_from_retro(g, usable, shape, math.radians(6.0))
    assert r.filled[:, -2:].all() and r.measured[:, :-2].all() and r.converged
    assert ndf_error(r.ndf, m.distribution) < 0.03
    slow = ndf_from_retro(g, usable, shape, 0.1, iterations=2)
    assert not slow.converged and slow.residual > 1e-7
    with pytest.raises(NDFError, match="no positive"):
        ndf_from_retro(np.zeros(shape), np.ones(shape, bool), shape, 0.1)
    one = np.zeros(shape, bool)
    one[:, 0] = True
    with pytest.raises(NDFError, match="at least 2"):
        ndf_from_retro(g, one, shape, 0.1)


def test_harmonic_fill_reference_values():
    v = np.zeros((1, 3, 3))
    known = np.ones((3, 3), bool)
    known[1, 1] = False
    v[0] = [[1, 2, 3], [4, 99, 6], [7, 8, 9]]
    np.testing.assert_allclose(harmonic_fill(v, known)[0, 1, 1], (2 + 4 + 6 + 8) / 4)
    lin = np.tile(np.linspace(0.0, 1.0, 6), (5, 1))[None]  # linear data: filled exactly
    k = np.ones((5, 6), bool)
    k[1:4, 2:4] = False
    np.testing.assert_allclose(harmonic_fill(np.where(k, lin, -5.0), k), lin, atol=1e-12)


@pytest.fixture(scope="module")
def partial():
    m = gold(0.3)
    grid = WarpGrid.from_ndf(model_ndf(m.distribution, (2, 32)), np.radians([0.0, 30.0, 60.0, 89.0]), (0.0,), 8, 32)
    wi, wo, _ = grid.nodes()
    f = m.eval(wi, wo)
    rng = np.random.default_rng(1)
    measured = rng.random(f.shape[:-1]) > 0.1
    measured[0, 3] = False  # a whole slice blind (beyond the grazing limit)
    return m, grid, f, measured, from_partial_readings(grid, f, measured, description="partial")


def test_partial_readings_fill_the_blind_nodes(partial):
    m, grid, f, measured, table = partial
    up = grid.nodes()[1][..., 2] > 0.0
    assert np.array_equal(table.valid, measured & up)
    assert np.array_equal(table.filled, up & ~measured)
    full = WarpedTable.from_readings(grid, f)
    zero = WarpedTable.from_readings(grid, np.where(measured[..., None], f, 0.0))
    wi, wo = sample_pairs(1 << 13, theta_max=math.radians(60.0))
    truth = m.eval(wi, wo)
    e_full, e_fill, e_zero = (cosine_weighted_rel_rmse(truth, t.eval(wi, wo), wi[:, 2]) for t in (full, table, zero))
    assert e_fill < 1.3 * e_full + 0.005 and e_zero > 2 * e_fill


def test_warped_table_round_trips_through_the_store(partial, tmp_path):
    _, _, _, _, table = partial
    path = tmp_path / "c.h5"
    with CampaignStore.create(path, 1, spec={"x": 1}) as store:
        store.write_table(table, "w")
    back = load_warped(path)
    for name in ("values", "luminance", "valid", "filled"):
        assert np.array_equal(getattr(back, name), getattr(table, name)), name
    for name in ("theta_i", "phi_i", "ndf", "sigma", "vndf"):
        assert np.array_equal(getattr(back.grid, name), getattr(table.grid, name)), name
    wi, wo = sample_pairs(2048)
    assert np.array_equal(back.eval(wi, wo), table.eval(wi, wo))
    assert back.description == "partial" and back.provenance["campaign_spec"] == {"x": 1}
    with h5py.File(path, "a") as f:  # a damaged group: a StoreError naming it
        del f["/warped/w/vndf"]
        with pytest.raises(StoreError, match="vndf"):
            read_warped_group(f, "w")
        with pytest.raises(StoreError, match="no such warped table"):
            read_warped_group(f, "other")
        write_warped_group(f, table, "w2")
        f["/warped/w2/valid"].attrs["x"] = 1
    assert np.array_equal(load_warped(path, "w2").valid, table.valid)


def test_recovered_ndf_round_trips(tmp_path):
    r, _, _ = offset_bias(gold(0.3), (2, 16), math.radians(6.0))
    path = tmp_path / "n.h5"
    with CampaignStore.create(path, 1) as store:
        store.write_table(r, "n")
    back = load_ndf(path)
    assert np.array_equal(back.ndf, r.ndf) and np.array_equal(back.filled, r.filled)
    assert back.converged and back.iterations == r.iterations and back.offset == r.offset
