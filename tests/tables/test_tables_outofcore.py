"""Tables larger than memory: the slab cache keeps its byte budget, a query batch reads
only the slabs it falls between, and the dask-array operations equal their in-memory ones."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import tables
from sim.brdf import from_spec
from tables.errors import GridError, StoreError
from tables.h5build import GridBuild
from tables.h5tables import read_table
from tables.outofcore import coarsen, difference
from tables.param import halfdiff3u, spherical4

GOLD = {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "fresnel": {"conductor": {"material": "Au"}}}


@pytest.fixture(scope="module")
def table_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("ooc") / "t.h5"
    ref = tables.Table.from_brdf(from_spec(GOLD), spherical4(8, 32, 8, 32))
    tables.save(path, {"t": ref})
    return str(path), ref


def _directions(rng, n, theta_max=np.pi / 2):
    th = rng.uniform(0, theta_max, n)
    ph = rng.uniform(0, 2 * np.pi, n)
    return np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=-1)


@settings(max_examples=25)
@given(slabs=st.integers(0, 4), seed=st.integers(0, 1000), n=st.integers(1, 400))
def test_the_cache_never_exceeds_its_budget(table_file, slabs, seed, n):
    path, ref = table_file
    with tables.open(path, lazy=True, cache_bytes=0) as probe:
        slab = probe["t"].values.slab_bytes
    budget = slabs * slab + slab // 2
    rng = np.random.default_rng(seed)
    with tables.open(path, lazy=True, cache_bytes=budget) as f:
        t = f["t"]
        for _ in range(3):
            wi, wo = _directions(rng, n), _directions(rng, n)
            np.testing.assert_array_equal(t.eval(wi, wo), ref.eval(wi, wo))
            assert t.values.cached_bytes <= budget


def test_a_batch_within_one_theta_i_cell_reads_at_most_two_slabs(table_file):
    path, ref = table_file
    rng = np.random.default_rng(1)
    th = rng.uniform(np.radians(30.5), np.radians(33.0), 10_000)  # between two θi nodes (8 cells of 11.25°)
    ph = rng.uniform(0, 2 * np.pi, th.size)
    wi = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=-1)
    wo = _directions(rng, th.size)
    with tables.open(path, lazy=True, cache_bytes=0) as f:
        t = f["t"]
        t.eval(wi, wo)
        assert t.values.bytes_read <= 2 * t.values.slab_bytes


def test_coarsen_equals_the_block_mean_lazy_or_not(table_file):
    path, ref = table_file
    with tables.open(path, lazy=True) as f:
        coarse = coarsen(f["t"], 2)
    direct = spherical4(4, 16, 4, 16)
    for a, b in zip(coarse.param.axes, direct.axes):
        np.testing.assert_allclose(a.nodes, b.nodes, rtol=1e-14)
    blocks = ref.values.astype(np.float64).reshape(4, 2, 16, 2, 4, 2, 16, 2, 3).mean(axis=(1, 3, 5, 7))
    np.testing.assert_allclose(coarse.values, blocks.astype(np.float32), rtol=1e-6)
    assert coarse.dtype == ref.dtype and coarse.mask.all()
    np.testing.assert_array_equal(coarsen(ref, 2).values, coarse.values)


def test_coarsen_averages_only_valid_cells():
    param = halfdiff3u(4, 4, 8)
    values = np.ones(param.shape + (1,))
    mask = np.ones(param.shape, bool)
    mask[0, 0, 0] = False
    values[0, 0, 0] = 99.0  # an invalid cell's value must not leak into the mean
    c = coarsen(tables.Table(param, values, mask), (2, 2, 4))
    np.testing.assert_array_equal(c.values, 1.0)


@pytest.mark.parametrize("factor", [0, 3, (2, 2), True, 2.0])
def test_bad_factors_are_refused(table_file, factor):
    _, ref = table_file
    with pytest.raises(GridError, match="factor|split"):
        coarsen(ref, factor)


def test_difference_of_precisions_and_of_layouts(table_file):
    path, ref = table_file
    ref64 = tables.Table.from_brdf(from_spec(GOLD), ref.param, dtype=np.float64)
    with tables.open(path, lazy=True) as f:
        d = difference(ref64, f["t"])
    assert 0 < d["rel_rms"] < 1e-7 and d["cells"] == ref.mask.sum()
    assert difference(ref, ref)["rel_rms"] == 0.0
    with pytest.raises(GridError, match="layout"):
        difference(ref, tables.Table.from_brdf(from_spec(GOLD), spherical4(4, 16, 4, 16)))


def test_a_bad_cache_budget_is_refused(table_file):
    with pytest.raises(StoreError, match="cache_bytes"):
        tables.open(table_file[0], cache_bytes=-1)


def test_an_unfinished_build_is_not_read_as_a_table(tmp_path):
    build = GridBuild.open(str(tmp_path / "t.h5"), "t", spherical4(4, 8, 4, 8), 3, key="k")
    build.close()
    with h5py.File(str(tmp_path / "t.h5.partial"), "r") as f, pytest.raises(StoreError, match="unfinished"):
        read_table(f, "t")


def test_coarsen_ignores_a_masked_cell_that_holds_nan():
    param = halfdiff3u(4, 4, 8)
    values = np.ones(param.shape + (1,))
    mask = np.ones(param.shape, bool)
    mask[0, 0, 0], values[0, 0, 0] = False, np.nan
    np.testing.assert_array_equal(coarsen(tables.Table(param, values, mask), 2).values, 1.0)


def test_lazy_slabs_handed_out_are_not_recycled(table_file):
    path, ref = table_file
    with tables.open(path, lazy=True, cache_bytes=1) as probe:
        slab = probe["t"].values.slab_bytes
    with tables.open(path, lazy=True, cache_bytes=slab) as f:
        grid = f["t"].values
        a = grid[0]
        grid[1], grid[2]
        np.testing.assert_array_equal(a, ref.values[0])


def test_empty_and_cubic_queries_on_a_lazy_table(table_file):
    path, ref = table_file
    with tables.open(path, lazy=True) as f:
        t = f["t"]
        assert t.eval(np.zeros((0, 3)), np.zeros((0, 3))).shape == (0, 3)
        assert t.lookup(np.zeros((0, 4))).shape == (0, 3)
        with pytest.raises(GridError, match="cubic"):
            t.lookup(np.full((1, 4), 0.3), method="cubic")


def test_a_build_killed_before_its_rename_is_finished_by_the_next_open(tmp_path):
    import shutil

    param, brdf = spherical4(4, 8, 4, 8), from_spec(GOLD)
    out = str(tmp_path / "t.h5")
    build = GridBuild.open(out, "t", param, 3, key="k")
    nodes = [a.nodes for a in param.axes]
    from tables.table import node_values

    for k, (s0, s1) in enumerate(build.chunks):
        mesh = np.meshgrid(nodes[0][s0], nodes[1][s1], *nodes[2:], indexing="ij")
        v, m = node_values(brdf, *param.directions(np.stack(mesh, axis=-1)))
        build.write(k, v.astype(np.float32), m)
    build.close()  # every flag set, killed before finish(): the file is whole
    shutil.copy(out + ".partial", str(tmp_path / "copy.h5"))
    with h5py.File(str(tmp_path / "copy.h5"), "r") as f:
        read_table(f, "t")  # all flags set: a finished table, readable as is
    again = GridBuild.open(out, "t", param, 3, key="k")
    assert again.pending() == []
    again.finish()
    with tables.open(out) as f:
        np.testing.assert_array_equal(np.asarray(f["t"].values), tables.Table.from_brdf(brdf, param).values)
