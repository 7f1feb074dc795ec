"""Low-rank codec: the Eckart-Young RMS log bound holds; factor-by-factor eval is the log-trilinear table."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from _codec_cases import CASES, case_table
from tables.codecs import CodecError, encode, load
from tables.codecs.base import above_horizon, fill_invalid, node_directions
from tables.interpolate import interpolate
from tables.metrics import sample_pairs


def _log_errors(table, enc):
    keep = (table.mask & above_horizon(table.param)).reshape(-1)
    wi, wo = node_directions(table.param)
    cos = (np.clip(wi[:, 2], 0, None) * np.clip(wo[:, 2], 0, None))[:, None]
    exact = enc.forward(np.asarray(table.values).reshape(-1, 3), cos)
    return (enc.log_table().reshape(-1, 3) - exact)[keep]


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("rank,mapping,c_floor", [(1, "cos-log", 0.0), (4, "log", 0.0), (12, "cos-log", 0.0),
                                                  (6, "cos-log", 1e-3)])
def test_lowrank_meets_its_rms_log_bound(case, rank, mapping, c_floor):
    table = case_table(case)
    enc = encode(table, "lowrank", rank=rank, mapping=mapping, c_floor=c_floor)
    err = _log_errors(table, enc)
    assert np.sqrt(np.mean(err ** 2)) <= enc.log_bound()
    assert enc.rank == rank


def test_lowrank_rank_from_tolerance_and_size():
    table = case_table("mix")
    enc = encode(table, "lowrank", tol=0.05)
    assert enc.log_bound() <= 0.05 + 1e-6
    smaller = encode(table, "lowrank", rank=max(enc.rank - 1, 1))
    assert smaller.log_bound() > 0.05 or enc.rank == 1
    n0, n1, n2 = table.param.shape
    assert enc.nbytes <= enc.rank * (n0 * n1 + n2 * 3) * 4  # float32 factors (filters may shrink them)


def test_lowrank_eval_is_factor_by_factor_trilinear_in_log_space():
    table = case_table("ggx")
    enc = encode(table, "lowrank", rank=6)
    wi, wo = sample_pairs(3000, seed=2)
    got = enc.eval(wi, wo)
    # the product of interpolated factors = the interpolated rank-r log table, then unmapped
    # by the nodes' c interpolated the same way (below-horizon nodes take their nearest kept one's)
    coords = table.param.coords(wi, wo)
    log_q = interpolate(table.param.axes, enc.log_table(), coords)
    ni, no = node_directions(table.param)
    c_nodes = (np.clip(ni[..., 2], 0, None) * np.clip(no[..., 2], 0, None)).reshape(table.param.shape + (1,))
    cos = interpolate(table.param.axes, fill_invalid(c_nodes, table.mask & above_horizon(table.param)), coords)
    expected = np.maximum(np.exp(log_q) - enc._eps, 0.0) / cos
    up = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    assert np.allclose(got[up], expected[up], rtol=1e-9, atol=1e-12)


def test_lowrank_keeps_the_grazing_albedo_of_its_source():
    """Dividing the interpolated ln(f c + ε) by the query's own c (not the nodes') made a
    GGX's albedo at θi = 89.9° 29 times its table's (12.2 against 0.41; issue 17)."""
    from sim.brdf import Distribution, Microfacet
    from tables import Table, halfdiff3
    from tables.table import directional_albedo

    param = halfdiff3(24, 24, 32)
    ni, no = node_directions(param)
    table = Table(param, Microfacet(Distribution("ggx", 0.1, 0.1)).eval(ni, no).reshape(param.shape + (1,)))
    t = np.radians([0.0, 60.0, 89.0, 89.9])
    wi = np.stack([np.sin(t), np.zeros_like(t), np.cos(t)], axis=-1)
    for rank in (4, 24):
        ratio = directional_albedo(encode(table, "lowrank", rank=rank), wi) / directional_albedo(table, wi)
        assert np.all((ratio > 0.5) & (ratio < 2.0)), (rank, ratio.ravel())


def test_lowrank_hdf5_round_trip(tmp_path):
    enc = encode(case_table("mix"), "lowrank", rank=3)
    with h5py.File(tmp_path / "l.h5", "w") as f:
        enc.to_hdf5(f.create_group("l"))
    with h5py.File(tmp_path / "l.h5", "r") as f:
        back = load(f["l"])
    assert np.array_equal(back.decode().values, enc.decode().values)
    assert back.log_bound() == enc.log_bound()


def test_lowrank_rejects_bad_parameters():
    table = case_table("ggx")
    with pytest.raises(CodecError, match="split"):
        encode(table, "lowrank", split=3)
    with pytest.raises(CodecError, match="rank"):
        encode(table, "lowrank", rank=0)
    with pytest.raises(CodecError, match="mapping"):
        encode(table, "lowrank", mapping="sqrt")
