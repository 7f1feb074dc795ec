"""RefinedTable evaluation: exactness on piecewise-multilinear functions, node values, shapes, NaN, clamping, wrapping."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.errors import DirectionError
from tables.metrics import sample_pairs
from tables.refined import PENDING, RefinedTable
from tables.refined.layout import LAYOUT_NAMES, TWO_PI, RefinedLayout
from refined_helpers import (  # noqa: F401 (tables_by_layout is a fixture)
    BASES, measure, random_values, piecewise_multilinear, reference_eval, grow_randomly, queries,
    tables_by_layout,
)


# ------------------------------------------------------------------------ 1, 2: exactness, values at nodes
@settings(max_examples=15, deadline=None)
@given(st.data(), st.sampled_from(LAYOUT_NAMES), st.integers(1, 3), st.integers(0, 2 ** 32 - 1))
def test_piecewise_multilinear_functions_are_reproduced_after_random_refinement(data, name, max_level, seed):
    layout = RefinedLayout(name)
    base = tuple(data.draw(st.lists(st.integers(1, 3), min_size=layout.ndim, max_size=layout.ndim), label="base"))
    f = piecewise_multilinear(layout, base, seed)
    table = RefinedTable.empty(layout, base, max_level)
    measure(table, f)
    d = layout.ndim
    for _ in range(data.draw(st.integers(1, 3), label="rounds")):
        leaves = table.leaves()
        free = leaves[np.any(table.level[leaves] < max_level, axis=1)]
        if not len(free):
            break
        cells = data.draw(st.lists(st.sampled_from(free.tolist()), min_size=1, max_size=6, unique=True), label="cells")
        masks = []
        for c in cells:
            room = sum(1 << (d - 1 - k) for k in range(d) if table.level[c, k] < max_level)
            masks.append(data.draw(st.sampled_from([m for m in range(1, 1 << d) if not m & ~room]), label="mask"))
        new = table.refine(cells, masks)
        assert np.all(table.status[new] == PENDING) and len(new) == np.sum(table.status == PENDING)
        measure(table, f)
    rng = np.random.default_rng(seed)
    x = queries(layout, table, rng)
    scale = np.max(np.abs(f(x)))
    np.testing.assert_allclose(table.eval_coords(x), f(x), rtol=0, atol=1e-12 * max(scale, 1.0))
    # the direction interface is the layout's coordinates followed by eval_coords
    wi, wo = sample_pairs(64, seed=seed % 1000, theta_max=0.5 * math.pi)
    got = table.eval(wi, wo)
    assert np.array_equal(got, table.eval_coords(layout.coords(wi, wo)))
    np.testing.assert_allclose(got, f(layout.coords(wi, wo)), rtol=0, atol=1e-12 * max(scale, 1.0))
    # the tree is consistent: every non-root cell's parent lists it among its children
    kids = np.flatnonzero(table.parent >= 0)
    par = table.parent[kids]
    assert np.all((kids >= table.child[par]) & (kids < table.child[par] + (1 << np.array(
        [bin(m).count("1") for m in table.split[par]]))))


@pytest.mark.parametrize("name", LAYOUT_NAMES)
@pytest.mark.parametrize("seed", [0, 1])
def test_kernel_matches_a_brute_force_leaf_search(name, seed):
    layout = RefinedLayout(name)
    table = RefinedTable.empty(layout, BASES[name], 3)
    f = random_values(seed)
    measure(table, f)
    rng = np.random.default_rng(seed)
    grow_randomly(table, f, rng, rounds=3, share=0.4)
    x = queries(layout, table, rng)
    want, _ = reference_eval(table, x)
    np.testing.assert_allclose(table.eval_coords(x), want, rtol=1e-13, atol=1e-14)


@pytest.mark.parametrize("name", LAYOUT_NAMES)
def test_nodes_return_their_own_values(name):
    layout = RefinedLayout(name)
    f = random_values(3)
    # split uniformly (every leaf, the same axes): no hanging nodes, every node is a leaf's corner
    uniform = RefinedTable.empty(layout, BASES[name], 2)
    measure(uniform, f)
    for mask in (1 << layout.ndim) - 1, 1:
        uniform.refine(uniform.leaves(), np.full(len(uniform.leaves()), mask))
        measure(uniform, f)
    ids = np.arange(len(uniform.lattice))
    np.testing.assert_allclose(uniform.eval_coords(uniform.coords_of(ids)), uniform.values, rtol=1e-12, atol=1e-14)
    # split locally: a node gives its value wherever it is a corner of the leaf its point falls in (every
    # base node and many others); a hanging node, on the face of a coarser leaf above it, gets that leaf's
    # interpolant (the faces are not constrained), which differs from its own reading
    local = RefinedTable.empty(layout, BASES[name], 3)
    measure(local, f)
    grow_randomly(local, f, np.random.default_rng(3), rounds=3)
    ids = np.arange(len(local.lattice))
    got = local.eval_coords(local.coords_of(ids))
    want, leaf = reference_eval(local, local.coords_of(ids))
    corner = np.any(local.corners[leaf] == ids[:, None], axis=1)
    base_nodes = np.all(local.lattice % (1 << local.max_level) == 0, axis=1)
    assert corner[base_nodes].all() and corner.sum() > base_nodes.sum() and not corner.all()
    np.testing.assert_allclose(got[corner], local.values[corner], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(got[~corner], want[~corner], rtol=1e-12, atol=1e-14)
    assert np.all(np.any(np.abs(got[~corner] - local.values[~corner]) > 1e-6, axis=1))



def test_n_dimensional_input_and_nan_rows(tables_by_layout):
    table = tables_by_layout["iso3"]
    wi, wo = (a.reshape(2, 3, 3) for a in sample_pairs(6, seed=4))
    out = table.eval(wi, wo)
    assert out.shape == (2, 3, 2)
    assert np.array_equal(out, table.eval(wi.reshape(-1, 3), wo.reshape(-1, 3)).reshape(2, 3, 2))
    assert table.eval(wi[0, 0], wo[0, 0]).shape == (2,)  # a single pair
    assert table.eval(wi, wo[0, 0]).shape == (2, 3, 2)  # broadcast
    bad = wi.copy()
    bad[0, 1, 2] = np.nan
    with pytest.raises(DirectionError):  # the BRDF contract: a bad direction is an error, never a NaN
        table.eval(bad, wo)
    with pytest.raises(DirectionError, match="broadcast"):
        table.eval(wi, wo[:, :2])
    with pytest.raises(DirectionError):
        table.eval(wi[..., :2], wo[..., :2])
    x = table.layout.coords(wi, wo)
    x_in = x.copy()
    x[1, 2, 1] = np.nan
    got = table.eval_coords(x)
    assert got.shape == (2, 3, 2) and np.isnan(got[1, 2]).all()
    assert np.isfinite(np.delete(got.reshape(6, 2), 5, 0)).all()
    assert table.eval_coords(np.zeros((0, 3))).shape == (0, 2)
    # a non-finite coordinate has no position in the box (on a periodic axis not even modulo 2π): NaN, not clamped
    for v in (np.inf, -np.inf):
        x = x_in.copy()
        x[0, 0, 0] = v
        got = table.eval_coords(x)
        assert np.isnan(got[0, 0]).all() and np.array_equal(got.reshape(6, 2)[1:], out.reshape(6, 2)[1:])
    assert np.array_equal(table.eval_coords(x_in), out)  # the input was not modified


@pytest.mark.parametrize("name", LAYOUT_NAMES)
def test_out_of_box_queries_are_clamped_and_periodic_axes_wrap(tables_by_layout, name):
    table = tables_by_layout[name]
    lay = table.layout
    rng = np.random.default_rng(5)
    x = lay.lo + (lay.hi - lay.lo) * rng.random((200, lay.ndim))
    ref = table.eval_coords(x)
    for k in range(lay.ndim):
        for edge, shift in ((lay.hi[k], 0.7), (lay.lo[k], -0.7)):
            y = x.copy()
            y[:, k] = edge + shift
            z = x.copy()
            z[:, k] = edge if not lay.periodic[k] else np.mod(edge + shift, lay.hi[k])
            np.testing.assert_allclose(table.eval_coords(y), table.eval_coords(z), rtol=1e-12, atol=1e-13)
        if lay.periodic[k]:
            for turns in (1, -1, 3):
                y = x.copy()
                y[:, k] += turns * TWO_PI
                np.testing.assert_allclose(table.eval_coords(y), ref, rtol=1e-12, atol=1e-12)
            # continuous across 2π = 0 (one node at both), where no face holds hanging nodes
            uniform = RefinedTable.empty(lay, BASES[name], 1)
            measure(uniform, random_values(5))
            uniform.refine(uniform.leaves())
            measure(uniform, random_values(6))
            y, z = x.copy(), x.copy()
            y[:, k], z[:, k] = TWO_PI - 1e-12, 0.0
            np.testing.assert_allclose(uniform.eval_coords(y), uniform.eval_coords(z), rtol=1e-9, atol=1e-10)
            assert not np.allclose(uniform.eval_coords(y), uniform.eval_coords(x))
    # a direction below the horizon gives 0 through eval (the BRDF contract); its coordinates
    # (θ > π/2) are clamped to θmax by eval_coords, like any θ past it
    wi, wo = sample_pairs(50, seed=6)
    below = wo * [1.0, 1.0, -1.0]
    assert np.all(table.eval(wi, below) == 0.0) and np.all(table.eval(below, wo) == 0.0)
    xb = lay.coords(wi, below)
    assert np.all(xb[:, 2 if name == "aniso4" else 1] > 0.5 * math.pi)
    xc = xb.copy()
    xc[:, 2 if name == "aniso4" else 1] = lay.theta_max
    np.testing.assert_allclose(table.eval_coords(xb), table.eval_coords(xc), rtol=1e-12, atol=1e-13)
    assert table.is_isotropic == (name != "aniso4") and not table.is_reciprocal


def test_isotropic_layouts_are_invariant_under_rotation_and_iso3_under_mirroring(tables_by_layout):
    wi, wo = sample_pairs(300, seed=7)
    a = 1.234
    rot = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    for name in ("iso3", "iso3u"):
        t = tables_by_layout[name]
        np.testing.assert_allclose(t.eval(wi @ rot.T, wo @ rot.T), t.eval(wi, wo), rtol=1e-9, atol=1e-9)
    t = tables_by_layout["iso3"]
    mirror = np.array([1.0, -1.0, 1.0])
    np.testing.assert_allclose(t.eval(wi * mirror, wo * mirror), t.eval(wi, wo), rtol=1e-9, atol=1e-9)
    u = tables_by_layout["iso3u"]  # φd and 2π − φd are different points without mirror symmetry
    assert not np.allclose(u.eval(wi * mirror, wo * mirror), u.eval(wi, wo))
