"""tables.h5build.GridBuild: a table written chunk by chunk equals the in-memory one; a
build closed half-way resumes; the output appears only when whole; bad input is refused."""

from __future__ import annotations

import collections
import os

import numpy as np
import pytest

import tables
from sim.brdf import from_spec
from tables.errors import StoreError
from tables.h5build import GridBuild, grid_chunks
from tables.param import spherical4
from tables.table import node_values

GOLD = {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "fresnel": {"conductor": {"material": "Au"}}}


def _chunk(param, brdf, s0, s1):
    nodes = [a.nodes for a in param.axes]
    mesh = np.meshgrid(nodes[0][s0], nodes[1][s1], *nodes[2:], indexing="ij")
    values, mask = node_values(brdf, *param.directions(np.stack(mesh, axis=-1)))
    return values.astype(np.float32), mask


def _write(build, param, brdf, ks):
    for k in ks:
        build.write(k, *_chunk(param, brdf, *build.chunks[k]))


def test_grid_chunks_cover_the_grid_once():
    shape = (3, 200, 30, 120, 3)  # a 1.3 MB slab: split along axis 1
    counts = np.zeros(shape[:2], int)
    for s0, s1 in grid_chunks(shape, 8):
        counts[s0, s1] += 1
    assert np.all(counts == 1)
    assert len(grid_chunks((4, 10, 3), 4)) == 4  # small slabs: one chunk each


def test_build_equals_in_memory_table_and_resumes(tmp_path):
    param, brdf = spherical4(6, 24, 6, 24), from_spec(GOLD)
    out = str(tmp_path / "t.h5")
    build = GridBuild.open(out, "t", param, 3, key="k1")
    n = len(build.chunks)
    _write(build, param, brdf, range(n // 2))
    build.close()
    assert not os.path.exists(out)  # nothing under the output's name until whole
    build = GridBuild.open(out, "t", param, 3, key="k1")
    assert build.pending() == list(range(n // 2, n))
    _write(build, param, brdf, build.pending())
    assert build.finish() == out
    assert not os.path.exists(out + ".partial")
    ref = tables.Table.from_brdf(brdf, param)
    with tables.open(out) as f:
        t = f["t"]
        assert t.dtype == np.float32
        np.testing.assert_array_equal(np.asarray(t.values), ref.values)
        np.testing.assert_array_equal(t.mask, ref.mask)


def test_lazy_reading_of_a_built_table_equals_in_memory(tmp_path):
    param, brdf = spherical4(6, 24, 6, 24), from_spec(GOLD)
    out = str(tmp_path / "t.h5")
    build = GridBuild.open(out, "t", param, 3, key="k")
    _write(build, param, brdf, build.pending())
    build.finish()
    rng = np.random.default_rng(3)
    wi = rng.normal(size=(500, 3))
    wo = rng.normal(size=(500, 3))
    wi[:, 2], wo[:, 2] = np.abs(wi[:, 2]), np.abs(wo[:, 2])
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    with tables.open(out, lazy=True) as lazy, tables.open(out, lazy=False) as dense:
        assert lazy["t"].is_lazy and not dense["t"].is_lazy
        np.testing.assert_array_equal(lazy["t"].eval(wi, wo), dense["t"].eval(wi, wo))


def test_a_partial_of_another_tabulation_is_refused(tmp_path):
    param = spherical4(4, 8, 4, 8)
    out = str(tmp_path / "t.h5")
    GridBuild.open(out, "t", param, 3, key="one").close()
    with pytest.raises(StoreError, match="another tabulation"):
        GridBuild.open(out, "t", param, 3, key="two")


def test_finish_refuses_missing_chunks_and_wrong_shapes(tmp_path):
    param, brdf = spherical4(4, 8, 4, 8), from_spec(GOLD)
    build = GridBuild.open(str(tmp_path / "t.h5"), "t", param, 3, key="k")
    with pytest.raises(StoreError, match="chunk 0 must have shape"):
        build.write(0, np.zeros((1, 3, 4, 8, 3), np.float32), np.ones((1, 3, 4, 8), bool))
    _write(build, param, brdf, [0])
    with pytest.raises(StoreError, match="3 of 4 chunks are not written"):
        build.finish()
    build.close()


def test_not_enough_disk_is_refused_before_writing(tmp_path, monkeypatch):
    usage = collections.namedtuple("usage", "total used free")
    monkeypatch.setattr("tables.h5build.shutil.disk_usage", lambda p: usage(10, 10, 1000))
    out = str(tmp_path / "t.h5")
    with pytest.raises(StoreError, match="GiB free"):
        GridBuild.open(out, "t", spherical4(8, 32, 8, 32), 3, key="k")
    assert os.listdir(tmp_path) == []


def test_unknown_filter_is_refused(tmp_path):
    with pytest.raises(StoreError, match="unknown filter"):
        GridBuild.open(str(tmp_path / "t.h5"), "t", spherical4(4, 8, 4, 8), 3, key="k", filter="zstd99")
    assert os.listdir(tmp_path) == []
