"""tables.refined (RefinedTable), its layouts, its error estimate, its kernel and /refined/<name> in HDF5."""

from __future__ import annotations

import itertools
import json
import math

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gonio.poses import directions
from tables import StoreError, TableError
from tables.refined.store import load_refined, read_refined_group, write_refined_group
from tables.metrics import cosine_weighted_rel_rmse, sample_pairs
from tables.refined import FILLED, MAX_LEVEL, MEASURED, PENDING, RefinedTable
from tables.refined.error import curvature, estimate, leaf_error, marked, surplus
from tables.refined.layout import LAYOUT_NAMES, METRIC_THETA_MAX, TWO_PI, RefinedLayout
from tables.store import CampaignStore

BASES = {"iso3": (2, 2, 2), "iso3u": (2, 2, 3), "aniso4": (2, 2, 1, 2)}
#: The fields that define a table (compared bit for bit across a file round trip).
FIELDS = ("lattice", "values", "status", "origin", "level", "child", "split", "parent", "corners")


# ------------------------------------------------------------------------ helpers
def measure(table: RefinedTable, f, blind=()) -> np.ndarray:
    """Give every pending node f(its coordinates); the ids in ``blind`` are blind poses."""
    ids = np.flatnonzero(table.status == PENDING)
    table.set_readings(ids, f(table.coords_of(ids)), ~np.isin(ids, np.asarray(blind, dtype=np.int64)))
    return ids


def random_values(seed: int, channels: int = 2):
    rng = np.random.default_rng(seed)
    return lambda x: rng.uniform(0.1, 2.0, (len(x), channels))


def piecewise_multilinear(layout: RefinedLayout, base, seed: int, terms: int = 3, channels: int = 2):
    """Σ_terms Π_axes g_k(x_k), each g_k affine on every root cell (periodic on periodic axes).

    Every leaf lies in one root cell, so multilinear interpolation reproduces it exactly
    whatever the refinement; outside the box it is clamped (wrapped on periodic axes) as the
    table clamps its queries.
    """
    rng = np.random.default_rng(seed)
    lo, hi, per = layout.lo, layout.hi, layout.periodic
    knots = [np.linspace(lo[k], hi[k], b + 1) for k, b in enumerate(base)]
    coef = [rng.uniform(-1.0, 2.0, (terms, channels, b + 1)) for b in base]
    for k in np.flatnonzero(per):
        coef[k][..., -1] = coef[k][..., 0]

    def f(x):
        x = np.asarray(x, dtype=np.float64)
        out = np.zeros(x.shape[:-1] + (channels,))
        for t, c in itertools.product(range(terms), range(channels)):
            prod = np.ones(x.shape[:-1])
            for k in range(layout.ndim):
                xk = np.mod(x[..., k], hi[k]) if per[k] else np.clip(x[..., k], lo[k], hi[k])
                prod = prod * np.interp(xk, knots[k], coef[k][t, c])
            out[..., c] += prod
        return out

    return f


def reference_eval(table: RefinedTable, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Values at ``x`` (Q, d) by a brute-force search of the leaf boxes, and the leaf of each query.

    Half-open boxes [o, o + s) in finest-cell units, closed at the top of the domain; the
    queries are clamped or wrapped into the box first, as the table does.
    """
    lay, base = table.layout, np.asarray(table.base)
    u = (x - lay.lo) / (lay.hi - lay.lo) * base
    u = np.where(lay.periodic, np.mod(u, base), np.clip(u, 0.0, base))
    p, ext = u * float(1 << table.max_level), base << table.max_level
    leaves = table.leaves()
    o, s = table.origin[leaves], table.sizes(table.level[leaves])
    inside = (o <= p[:, None]) & ((p[:, None] < o + s) | ((p[:, None] == ext) & (o + s == ext)))
    hit = np.all(inside, axis=-1)
    assert np.all(hit.sum(axis=1) == 1), "every point lies in exactly one leaf"
    leaf = leaves[np.argmax(hit, axis=1)]
    w = (p - table.origin[leaf]) / table.sizes(table.level[leaf])
    bits = np.asarray(list(itertools.product((0, 1), repeat=lay.ndim)))
    weight = np.prod(np.where(bits[None] == 1, w[:, None, :], 1.0 - w[:, None, :]), axis=-1)
    return np.einsum("qj,qjc->qc", weight, table.values[table.corners[leaf]]), leaf


def grow_randomly(table: RefinedTable, f, rng: np.random.Generator, rounds: int, share: float = 0.3) -> None:
    """``rounds`` times, split a random share of the leaves along random axes (room permitting)."""
    d = table.layout.ndim
    bits = 1 << np.arange(d - 1, -1, -1)
    for _ in range(rounds):
        leaves = table.leaves()
        room = table.level[leaves] < table.max_level
        leaves, room = leaves[room.any(axis=1)], room[room.any(axis=1)]
        if not len(leaves):
            return
        pick = rng.random(len(leaves)) < share
        pick[rng.integers(len(leaves))] = True
        masks = np.array([rng.choice([m for m in range(1, 1 << d) if not m & ~np.sum(r * bits)]) for r in room[pick]])
        table.refine(leaves[pick], masks)
        measure(table, f)


def queries(layout: RefinedLayout, table: RefinedTable, rng: np.random.Generator, n: int = 300) -> np.ndarray:
    """Points inside the box, on the finest lattice (faces of cells), at the nodes and a little outside."""
    lo, hi = layout.lo, layout.hi
    inside = lo + (hi - lo) * rng.random((n, layout.ndim))
    ext = np.asarray(table.base) << table.max_level
    on_lattice = lo + (hi - lo) * rng.integers(0, ext + 1, (n, layout.ndim)) / ext
    outside = lo + (hi - lo) * rng.uniform(-0.3, 1.3, (n // 3, layout.ndim))
    return np.concatenate([inside, on_lattice, table.coords_of(np.arange(len(table.lattice))), outside])


def built(name: str = "iso3u", seed: int = 0, channels: int = 2, rounds: int = 2) -> RefinedTable:
    """A refined table with measured and blind nodes, wavelengths, a description and provenance."""
    layout = RefinedLayout(name)
    table = RefinedTable.empty(layout, BASES[name], 3, name="t", wavelengths_nm=[450.0, 600.0][:channels],
                               description="a test table", provenance={"sample": "random", "n": 3})
    f = random_values(seed, channels)
    ids = np.flatnonzero(table.status == PENDING)
    measure(table, f, blind=ids[[1, -1]])
    table.refine(np.arange(len(table.origin)))
    new = np.flatnonzero(table.status == PENDING)
    measure(table, f, blind=new[::7])
    grow_randomly(table, f, np.random.default_rng(seed), rounds)
    return table


def table_arrays(table: RefinedTable) -> dict:
    return {k: getattr(table, k).copy() for k in FIELDS}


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


# ------------------------------------------------------------------------ 3: shapes, NaN, clamping, wrapping
@pytest.fixture(scope="module")
def tables_by_layout():
    return {name: built(name) for name in LAYOUT_NAMES}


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
    got = table.eval(bad, wo)
    assert np.isnan(got[0, 1]).all()
    keep = np.ones((2, 3), bool)
    keep[0, 1] = False
    assert np.array_equal(got[keep], out[keep])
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
    # a direction below the horizon (θ > π/2) is clamped to θmax, like any θ past it
    wi, wo = sample_pairs(50, seed=6)
    below = wo * [1.0, 1.0, -1.0]
    xb = lay.coords(wi, below)
    assert np.all(xb[:, 2 if name == "aniso4" else 1] > 0.5 * math.pi)
    xc = xb.copy()
    xc[:, 2 if name == "aniso4" else 1] = lay.theta_max
    np.testing.assert_allclose(table.eval(wi, below), table.eval_coords(xc), rtol=1e-12, atol=1e-13)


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


# ------------------------------------------------------------------------ 4: errors
@pytest.fixture()
def small():
    table = RefinedTable.empty(RefinedLayout("iso3"), (2, 2, 2), 1)
    measure(table, random_values(8))
    return table


def test_refine_refuses_bad_requests(small):
    m = len(small.origin)
    with pytest.raises(TableError, match=r"cell ids must be distinct and lie in \[0, 8\)"):
        small.refine([m])
    with pytest.raises(TableError, match="cell ids must be distinct"):
        small.refine([-1])
    with pytest.raises(TableError, match="cell ids must be distinct"):
        small.refine([1, 1])
    with pytest.raises(TableError, match=r"one bit mask in \[1, 7\] per cell"):
        small.refine([0, 1], [7])
    with pytest.raises(TableError, match=r"one bit mask in \[1, 7\] per cell"):
        small.refine([0], [[1, 2]])
    for bad in (0, 8, -1):
        with pytest.raises(TableError, match="bit mask"):
            small.refine([0], [bad])
    before = table_arrays(small)
    for k, v in before.items():  # refused requests change nothing
        assert np.array_equal(getattr(small, k), v), k
    small.refine([0], [0b100])  # θi only
    with pytest.raises(TableError, match="measure the pending nodes before splitting"):
        small.refine([1])
    measure(small, random_values(9))
    with pytest.raises(TableError, match="only leaf cells can be split"):
        small.refine([0])
    first = small.child[0]
    with pytest.raises(TableError, match="no axis past max_level"):
        small.refine([first], [0b110])  # θi is at max_level 1 already
    small.refine([first], [0b011])  # the other axes still have room
    assert small.level[small.child[first]].tolist() == [1, 1, 1]
    measure(small, random_values(9))
    before = table_arrays(small)
    assert small.refine([], []).size == 0 and small.refine(np.zeros(0, int)).size == 0  # nothing asked, nothing done
    for k, v in before.items():
        assert np.array_equal(getattr(small, k), v), k


def test_set_readings_refuses_bad_readings(small):
    small.refine([0])
    ids = np.flatnonzero(small.status == PENDING)
    k = len(ids)
    good = np.ones((k, 2))
    with pytest.raises(TableError, match=rf"values must be \(K, C\) and measured \(K,\) for K = {k} ids; got \({k},\)"):
        small.set_readings(ids, np.ones(k), np.ones(k, bool))
    with pytest.raises(TableError, match=r"for K = .* ids; got \(3, 2\)"):
        small.set_readings(ids, good[:3], np.ones(k, bool))
    with pytest.raises(TableError, match=r"got .*, \(2,\)"):
        small.set_readings(ids, good, np.ones(2, bool))
    with pytest.raises(TableError, match="1 channels; the table has 2"):
        small.set_readings(ids, np.ones((k, 1)), np.ones(k, bool))
    with pytest.raises(TableError, match="only be given to pending nodes"):
        small.set_readings([0], np.ones((1, 2)), [True])
    with pytest.raises(TableError, match="measured value is not finite"):
        small.set_readings(ids, np.where(np.arange(k)[:, None] == 2, np.inf, good), np.ones(k, bool))
    assert np.all(small.status[ids] == PENDING)
    small.set_readings(ids, np.where(np.arange(k)[:, None] == 2, np.nan, good), np.arange(k) != 2)  # blind: any value
    assert small.status[ids[2]] == FILLED and np.isfinite(small.values[ids[2]]).all()


def test_empty_and_layout_refuse_bad_arguments():
    lay = RefinedLayout("iso3")
    for base in ((2, 2), (2, 2, 0), (2, 2, 1.5), (2, 2, 2, 2)):
        with pytest.raises(TableError, match=r"base must be 3 integers >= 1"):
            RefinedTable.empty(lay, base, 2)
    for level in (-1, MAX_LEVEL + 1, 1.0):
        with pytest.raises(TableError, match=rf"max_level must be an integer in \[0, {MAX_LEVEL}\]"):
            RefinedTable.empty(lay, (1, 1, 1), level)
    with pytest.raises(TableError, match="refined layout must be one of"):
        RefinedLayout("iso4")
    for t in (0.0, -0.1, 1.6, "1.0"):
        with pytest.raises(TableError, match="theta_max must lie in"):
            RefinedLayout("iso3", t)
    empty = RefinedTable.empty(lay, (1, 2, 1), 1)
    assert empty.channels == 0 and len(empty.lattice) == 12 and np.all(empty.status == PENDING)
    with pytest.raises(TableError, match="no readings yet"):
        estimate(empty)
    with pytest.raises(TableError, match="measure the pending nodes"):
        empty.refine([0])


def _corrupt(table: RefinedTable, **changes):
    kw = table_arrays(table)
    kw.update(changes)
    base = kw.pop("base", table.base)
    level = kw.pop("max_level", table.max_level)
    return RefinedTable(table.layout, base, level, **kw)


def test_constructor_rejects_inconsistent_arrays():
    table = built("iso3", rounds=1)
    _corrupt(table)  # the arrays as they are pass
    n, m, d = len(table.lattice), len(table.origin), table.layout.ndim
    inner = np.flatnonzero(table.child >= 0)
    leaf = table.leaves()[-1]

    def changed(name, index, value):
        a = getattr(table, name).copy()
        a[index] = value
        return {name: a}

    cases = [
        (dict(lattice=table.lattice[:, :2]), r"lattice must have shape \(\d+, 3\)"),
        (dict(status=table.status[:-1]), "status must have shape"),
        (dict(corners=table.corners[:, :4]), r"corners must have shape \(\d+, 8\)"),
        (dict(values=table.values[:-1]), r"values must be \(N = \d+, C\)"),
        (dict(values=table.values[:, 0]), r"values must be \(N"),
        (changed("corners", (leaf, 3), n), "a cell refers to a node"),
        (changed("corners", (leaf, 0), -1), "a cell refers to a node"),
        (changed("level", (leaf, 1), -1), "level"),
        (changed("level", (leaf, 1), table.max_level + 1), "level"),
        (changed("child", 0, m), "child"),
        (changed("child", leaf, -2), "child"),
        (changed("split", inner[0], 0), "split"),
        (changed("split", leaf, 1), "split"),
        (changed("split", inner[0], 1 << d), "split"),
        (changed("parent", leaf, m), "parent"),
        (changed("status", 0, 3), "status must be 0"),
        (changed("values", (0, 1), np.nan), "not finite"),
        # the tree: a split cell's children after it and within the cells, their parent that cell
        (changed("child", inner[0], inner[0]), "children must follow it"),
        (changed("child", inner[-1], m - 1), "children must follow it within"),
        (changed("parent", table.child[inner[0]], inner[-1] if inner[-1] != inner[0] else 0), "parent is not"),
        (changed("parent", 0, 1), "parent is not"),
        # ... and each child in its place: levels, origin inside its half, corners at its corners
        (changed("level", (m - 1, 0), table.level[m - 1, 0] - 1), "levels must be its parent's"),
        (changed("origin", (m - 1, 0), table.origin[m - 1, 0] + 1), "in its parent's half"),
        (changed("corners", (m - 1, 0), table.corners[m - 1, 1]), "corner nodes must sit at its corners"),
        (changed("lattice", (0, 0), -1), "outside the lattice"),
        (dict(base=(9, 9, 9)), r"\d+ cells cannot hold the 729 roots"),
        (dict(base=(2, 2)), "base must be 3 integers"),
        (dict(base=(2, 2, 0)), "base must be 3 integers"),
        (dict(max_level=-1), "max_level"),
        (dict(max_level=MAX_LEVEL + 1), "max_level"),
    ]
    for change, match in cases:
        with pytest.raises(TableError, match=match):
            _corrupt(table, **change)
    # pending nodes may be NaN (a plan's table between its rounds); measured ones may not
    status = table.status.copy()
    status[0] = PENDING
    values = table.values.copy()
    values[0] = np.nan
    _corrupt(table, status=status, values=values)


def test_a_corrupt_tree_is_refused_not_evaluated():
    """A cycle would hang the kernel's descent and a child past the end read out of bounds."""
    table = built("iso3", rounds=0)
    inner = np.flatnonzero(table.child >= 0)
    for child in (0, inner[0], len(table.origin) - 1):
        c = table.child.copy()
        c[inner[0]] = child
        with pytest.raises(TableError, match="children must follow"):
            _corrupt(table, child=c)
    skeleton = RefinedTable(table.layout, table.base, 3, np.zeros((0, 3)), np.zeros((0, 0)), np.zeros(0),
                            np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros((0, 8)))
    with pytest.raises(TableError, match="no cells to evaluate"):
        skeleton.eval_coords(np.zeros((1, 3)))


# ------------------------------------------------------------------------ 5: blind nodes
def _neighbour_mean(table: RefinedTable, i: int, known: np.ndarray) -> np.ndarray:
    """Mean of the known base nodes one base step from node i along one axis (wrapped where periodic)."""
    step, ext = 1 << table.max_level, np.asarray(table.base) << table.max_level
    found = []
    for k, sign in itertools.product(range(table.layout.ndim), (1, -1)):
        q = table.lattice[i].copy()
        q[k] += sign * step
        if table.layout.periodic[k]:
            q[k] %= ext[k]
        elif not 0 <= q[k] <= ext[k]:
            continue
        j = np.flatnonzero(np.all(table.lattice == q, axis=1))
        if len(j) and known[j[0]]:
            found.append(table.values[j[0]])
    assert found, i
    return np.mean(found, axis=0)


@pytest.mark.parametrize("name, max_level", [("iso3", 0), ("iso3", 2), ("iso3u", 1), ("aniso4", 1)])
def test_blind_base_nodes_take_the_mean_of_their_measured_neighbours(name, max_level):
    layout = RefinedLayout(name)
    table = RefinedTable.empty(layout, BASES[name], max_level)
    ids = np.flatnonzero(table.status == PENDING)
    lat = table.lattice[ids] >> max_level
    # blind nodes on the faces of the non-periodic axes (one step out of the box there must not be
    # taken for another node: with max_level 0 its key is a real node's), and inside; none of them
    # neighbours, so each takes the mean of all its neighbours in one pass
    d, ext = layout.ndim, np.asarray(BASES[name])
    faces = {tuple(np.eye(d, dtype=int)[k] * ext[k]) for k in range(d) if not layout.periodic[k]}
    order = sorted(range(len(ids)), key=lambda j: (tuple(lat[j]) not in faces, j))
    chosen: list[int] = []
    for j in order:
        gap = np.abs(lat[chosen] - lat[j])
        gap = np.where(layout.periodic, np.minimum(gap, ext - gap), gap)
        if (tuple(lat[j]) in faces or j % 3 == 0) and not np.any(gap.sum(axis=1) <= 1):
            chosen.append(j)
    blind = ids[chosen]
    assert {tuple(q) for q in lat[chosen]} >= faces and len(chosen) > len(faces)
    f = random_values(10)
    vals = f(table.coords_of(ids))
    table.set_readings(ids, vals, ~np.isin(ids, blind))
    known = table.status == MEASURED
    assert np.array_equal(table.status[ids], np.where(np.isin(ids, blind), FILLED, MEASURED))
    assert np.array_equal(table.values[known], vals[~np.isin(ids, blind)])
    for i in blind:
        np.testing.assert_allclose(table.values[i], _neighbour_mean(table, i, known), rtol=1e-14, err_msg=str(i))
    c = table.counts()
    assert c["measured"] + c["filled"] == c["nodes"] == len(ids) and c["filled"] == len(blind)


def test_blind_base_regions_are_filled_inwards_and_all_blind_is_refused():
    layout = RefinedLayout("iso3")
    table = RefinedTable.empty(layout, (4, 4, 2), 1)
    ids = np.flatnonzero(table.status == PENDING)
    measured = table.lattice[ids, 0] == 0  # only the θi = 0 face: the rest is filled face by face
    table.set_readings(ids, np.ones((len(ids), 1)) * (1 + table.lattice[ids, 2:3]), measured)
    assert np.all(np.isfinite(table.values)) and np.sum(table.status == FILLED) == np.sum(~measured)
    assert np.all(np.diff(table.values[np.lexsort(table.lattice.T[::-1])].reshape(5, 5, 3), axis=0) == 0.0)
    other = RefinedTable.empty(layout, (1, 1, 1), 1)
    n = len(other.lattice)
    with pytest.raises(TableError, match="8 blind base nodes have no measured neighbour"):
        other.set_readings(np.arange(n), np.zeros((n, 1)), np.zeros(n, bool))


@pytest.mark.parametrize("name", LAYOUT_NAMES)
def test_blind_split_nodes_keep_the_parent_interpolant(name):
    layout = RefinedLayout(name)
    table = RefinedTable.empty(layout, BASES[name], 2)
    measure(table, random_values(11))
    twin = RefinedTable.empty(layout, BASES[name], 2)  # the same table, left unsplit
    measure(twin, random_values(11))
    cells = np.arange(0, len(table.origin), 2)
    new = table.refine(cells)
    before = twin.eval_coords(table.coords_of(new))  # what the cells interpolated there before the split
    np.testing.assert_array_equal(table.values[new], before)
    blind = new[::2]
    readings = np.full((len(new), 2), 1e6)  # a blind reading is ignored, whatever it says
    table.set_readings(new, readings, ~np.isin(new, blind))
    np.testing.assert_array_equal(table.values[blind], before[::2])
    assert np.all(table.values[new[1::2]] == 1e6)
    assert np.all(table.status[blind] == FILLED) and np.all(table.status[new[1::2]] == MEASURED)
    assert table.counts()["filled"] == len(blind)


# ------------------------------------------------------------------------ 6: the estimate
def bilinear_in_theta(layout: RefinedLayout):
    """Multilinear in (θi, θo) and constant along φ: no curvature, no surplus on any refined leaf."""
    ti, to = 0, (2 if layout.name == "aniso4" else 1)
    return lambda x: np.stack([(1.0 + 0.5 * x[..., ti]) * (2.0 - 0.7 * x[..., to]) + 0.3 * x[..., to],
                               0.5 + x[..., ti] * x[..., to]], axis=-1)


@pytest.mark.parametrize("name", LAYOUT_NAMES)
def test_estimate_of_a_multilinear_function(name):
    layout = RefinedLayout(name)
    table = RefinedTable.empty(layout, BASES[name], 3)
    f = bilinear_in_theta(layout)
    measure(table, f)
    est = estimate(table)
    # roots have no parent, hence no estimate: inf (0 where the metric's weight is 0), and all are split first
    positive = est.weight > 0
    assert np.all(np.isinf(est.err2[positive])) and np.all(est.err2[~positive] == 0.0) and est.value == math.inf
    assert np.all(est.axes == (1 << layout.ndim) - 1)
    leaves, axes = marked(table, est, 0.01)
    assert np.array_equal(leaves, est.leaves[positive]) and np.all(axes == (1 << layout.ndim) - 1)
    table.refine(leaves, axes)
    measure(table, f)
    est = estimate(table)
    assert np.all(np.isfinite(est.err2)) and np.all(est.err2 <= 1e-26 * est.norm2)
    assert est.value < 1e-12 and est.norm2 > 0.0
    np.testing.assert_allclose(surplus(table, est.leaves), 0.0, atol=1e-24)
    np.testing.assert_allclose(curvature(table, est.leaves), 0.0, atol=1e-13)
    assert np.isnan(surplus(table, np.arange(len(table.origin))[table.parent < 0])).all()
    assert marked(table, est, 1e-6)[0].size == 0


def test_surplus_curvature_and_leaf_error_reference_values():
    """f = θi²: halving [a, a + 2h] misses its midpoint by h², and every second difference is 2h²."""
    layout = RefinedLayout("iso3")
    f = lambda x: (x[..., 0] ** 2)[..., None]  # noqa: E731
    table = RefinedTable.empty(layout, (2, 1, 1), 3)
    measure(table, f)
    for split in (1, 2):
        table.refine(table.leaves())  # uniform: every neighbour as wide as the leaf
        measure(table, f)
        leaves = table.leaves()
        h = layout.theta_max / 2 / 2 ** split
        # 7 of a child's 8 corners are new; the 4 on the parent's θi midplane missed by h²
        s = surplus(table, leaves)
        np.testing.assert_allclose(s, 4 * h ** 4 / 7, rtol=1e-9)
        e = curvature(table, leaves)
        np.testing.assert_allclose(e[:, 0], 2 * h * h / 8, rtol=1e-9)
        np.testing.assert_allclose(e[:, 1:], 0.0, atol=1e-15)
        err2, axes = leaf_error(table, leaves)
        # r² = 1/4 without a grandparent; then S / S_parent = 1/16 (error ∝ h²)
        r2 = 0.25 if split == 1 else 1.0 / 16.0
        want = max(0.5 * 4 * h ** 4 / 7 * r2, 0.2 * (h * h / 4) ** 2)
        np.testing.assert_allclose(err2, want, rtol=1e-9)
        assert np.all(axes == 0b100)
        est = estimate(table)
        np.testing.assert_allclose(est.err2, est.weight * want, rtol=1e-9)
        assert est.value == pytest.approx(math.sqrt(est.err2.sum() / est.norm2), rel=1e-12)


def test_roots_past_the_metric_cap_carry_no_error_and_are_never_split():
    layout = RefinedLayout("iso3", 0.5 * math.pi)
    table = RefinedTable.empty(layout, (9, 9, 1), 2)  # the last θ cells cover 80° … 90°: weight 0
    f = quadratic(layout)
    measure(table, f)
    est = estimate(table)
    zero = est.weight == 0.0
    assert zero.sum() == 17 and np.all(est.err2[zero] == 0.0) and np.all(np.isinf(est.err2[~zero]))
    leaves, _ = marked(table, est, 0.01)
    assert np.array_equal(leaves, est.leaves[~zero])
    table.refine(leaves)
    measure(table, f)
    est = estimate(table)
    assert np.isfinite(est.value) and np.all(est.err2[est.weight == 0.0] == 0.0)
    assert not np.isin(marked(table, est, 1e-6)[0], est.leaves[est.weight == 0.0]).any()


def quadratic(layout: RefinedLayout):
    if layout.name == "aniso4":
        return lambda x: (1 + 2 * (x[..., 0] - 0.3) ** 2 + (x[..., 2] - 0.5) ** 2 + 0.5 * np.cos(x[..., 1])
                          + 0.3 * np.sin(x[..., 3]))[..., None]
    if layout.name == "iso3u":
        return lambda x: (1 + 2 * (x[..., 0] - 0.3) ** 2 + 3 * (x[..., 1] - 0.5) ** 2
                          + 0.5 * np.cos(x[..., 2]))[..., None]
    return lambda x: np.stack([1 + 2 * (x[..., 0] - 0.3) ** 2 + 3 * (x[..., 1] - 0.5) ** 2
                               + 0.5 * (x[..., 2] - 1) ** 2, 2 + x[..., 0] * x[..., 2] ** 2], axis=-1)


@pytest.mark.parametrize("name", LAYOUT_NAMES)
def test_estimate_tracks_the_true_error_of_a_smooth_function(name):
    layout = RefinedLayout(name)
    f = quadratic(layout)
    table = RefinedTable.empty(layout, BASES[name], 4)
    measure(table, f)
    wi, wo = sample_pairs(1 << 14, seed=12)  # uniform on the metric's caps: Monte Carlo over its density
    truth = f(layout.coords(wi, wo))
    seen = []
    for _ in range(4):
        est = estimate(table)
        leaves, axes = marked(table, est, 1e-4)
        if np.isfinite(est.value):
            true = cosine_weighted_rel_rmse(truth, table.eval(wi, wo), wi[:, 2])
            seen.append(est.value)
            assert 0.5 * true < est.value < 2.0 * true, (est.value, true)
        table.refine(leaves, axes)
        measure(table, f)
    assert len(seen) == 3 and seen[0] > seen[1] > seen[2]  # refinement pays off


def test_marked_is_empty_at_the_target_and_a_bulk_of_the_largest_otherwise():
    layout = RefinedLayout("iso3")
    f = quadratic(layout)
    table = RefinedTable.empty(layout, BASES["iso3"], 4)
    measure(table, f)
    table.refine(table.leaves())
    measure(table, f)
    est = estimate(table)
    assert 0.0 < est.value < math.inf
    for safety in (0.8, 1.0):
        assert marked(table, est, est.value / safety * 1.001, safety)[0].size == 0
        leaves, axes = marked(table, est, est.value / safety * 0.999, safety)
        assert 0 < leaves.size and leaves.size == axes.size
    leaves, axes = marked(table, est, 1e-6, bulk=0.5)
    e2 = dict(zip(est.leaves.tolist(), est.err2.tolist()))
    chosen = np.array([e2[c] for c in leaves])
    rest = np.array([e2[c] for c in est.leaves if c not in set(leaves.tolist())])
    assert chosen.min() >= rest.max()  # the largest first
    total = est.err2.sum()
    assert chosen.sum() >= 0.5 * total > chosen.sum() - chosen.min()  # the fewest that carry the bulk
    assert np.all(table.child[leaves] < 0) and np.all((axes >= 1) & (axes < 8))
    everything, _ = marked(table, est, 1e-6, bulk=1.0)
    assert leaves.size < everything.size <= np.sum(est.err2 > 0)
    for bad in (dict(target=0.0), dict(target=0.1, safety=0.0), dict(target=0.1, safety=1.5),
                dict(target=0.1, reduction=1.0), dict(target=0.1, bulk=0.0)):
        with pytest.raises(TableError, match="target must be > 0"):
            marked(table, est, **bad)


@pytest.mark.parametrize("name, axis, f", [
    ("iso3", 1, lambda x: (1.0 + 3.0 * (x[..., 1] - 0.4) ** 2)[..., None]),
    ("iso3u", 2, lambda x: (1.5 + np.cos(x[..., 2]))[..., None]),
    ("aniso4", 3, lambda x: (1.5 + np.sin(x[..., 3]))[..., None]),
    ("aniso4", 0, lambda x: (1.0 + x[..., 0] ** 2)[..., None]),
])
def test_only_the_axes_a_function_varies_along_are_marked(name, axis, f):
    layout = RefinedLayout(name)
    table = RefinedTable.empty(layout, BASES[name], 4)
    measure(table, f)
    table.refine(table.leaves())
    measure(table, f)
    bit = 1 << (layout.ndim - 1 - axis)
    for _ in range(2):
        est = estimate(table)
        err2, axes = leaf_error(table, est.leaves)
        varies = est.err2 > 0
        assert varies.any() and np.all(axes[varies] == bit)
        leaves, axes = marked(table, est, 1e-4)
        assert leaves.size and np.all(axes == bit)
        table.refine(leaves, axes)
        measure(table, f)
    others = np.arange(layout.ndim) != axis
    assert np.all(table.level[table.leaves()][:, others] == 1)  # never split again along the others
    assert table.level[:, axis].max() == 2


# ------------------------------------------------------------------------ 7: HDF5
def assert_same(a: RefinedTable, b: RefinedTable) -> None:
    for k in FIELDS:
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype and np.array_equal(x, y), k
    assert a.layout == b.layout and a.base == b.base and a.max_level == b.max_level and a.name == b.name
    assert a.wavelengths_nm == b.wavelengths_nm and a.description == b.description
    wi, wo = sample_pairs(2000, seed=13, theta_max=0.5 * math.pi)
    assert np.array_equal(a.eval(wi, wo), b.eval(wi, wo))


@pytest.mark.parametrize("name", LAYOUT_NAMES)
def test_hdf5_round_trip_is_bit_identical(tables_by_layout, tmp_path, name):
    table = tables_by_layout[name]
    assert table.counts()["filled"] > 0 and table.counts()["depth"] >= 2
    path = tmp_path / "r.h5"
    with h5py.File(path, "w") as f:
        assert write_refined_group(f, table, "t", {"extra": [1, 2]}) == "/refined/t"
        write_refined_group(f, table, "t")  # replaced, not duplicated
        write_refined_group(f, table, "copy", {"extra": 1})
    with h5py.File(path, "r") as f:
        assert sorted(f["refined"]) == ["copy", "t"]
        back = read_refined_group(f, "t")
        assert f["/refined/t"].attrs["kind"] == "refined"
    assert_same(back, table)
    assert back.provenance == {"sample": "random", "n": 3}
    assert load_refined(path).name == "copy" and load_refined(path, "copy").provenance["extra"] == 1
    # the reloaded table goes on refining exactly as the original would
    again = built(name)
    leaves = again.leaves()
    leaves = leaves[np.all(again.level[leaves] < again.max_level, axis=1)][::5]
    f = random_values(14)
    new_a, new_b = again.refine(leaves), back.refine(leaves)
    assert np.array_equal(new_a, new_b)
    vals = f(again.coords_of(new_a))
    again.set_readings(new_a, vals, np.ones(len(new_a), bool))
    back.set_readings(new_b, vals, np.ones(len(new_b), bool))
    assert_same(again, back)


def test_campaign_store_routes_a_refined_table_to_its_group(tables_by_layout, tmp_path):
    table = tables_by_layout["aniso4"]
    path = tmp_path / "c.h5"
    CampaignStore.create(path, 2, spec={"kind": "refine"}, seed=5).close()
    with pytest.raises(StoreError, match="/refined: the file holds no refined table"):
        load_refined(path)
    with CampaignStore.open(path) as store:
        assert store.write_table(table) == "/refined/t"
        assert store.write_table(table, "other") == "/refined/other"
    back = load_refined(path, "t")
    assert_same(back, table)
    assert back.provenance["campaign_spec"] == {"kind": "refine"} and back.provenance["seed"] == 5
    assert back.provenance["sample"] == "random"
    with pytest.raises(StoreError, match=r"/refined/nope: no such refined table; have \['other', 't'\]"):
        load_refined(path, "nope")
    pending = RefinedTable.empty(RefinedLayout("iso3"), (1, 1, 1), 1)
    with h5py.File(tmp_path / "p.h5", "w") as f:
        with pytest.raises(StoreError, match="not yet measured"):
            write_refined_group(f, pending, "p")
        with pytest.raises(StoreError, match="expected a RefinedTable; got dict"):
            write_refined_group(f, {}, "p")
        with pytest.raises(StoreError, match="name must be non-empty"):
            write_refined_group(f, table, "a/b")
        assert "refined" not in f or "p" not in f["refined"]


def _replace(g: h5py.Group, key: str, data) -> None:
    del g[key]
    g.create_dataset(key, data=data)


def _edit(key: str, fn):
    return lambda g: _replace(g, key, fn(g[key][...]))


def _set(key: str, index, value):
    def edit(a):
        a = a.copy()
        a[index] = value
        return a
    return _edit(key, edit)


def _attr(key: str, value):
    def edit(g):
        if value is None:
            del g.attrs[key]
        else:
            g.attrs[key] = value
    return edit


CORRUPTIONS = [
    ("lattice wrong width", _edit("lattice", lambda a: a[:, :2]), "/refined/t", r"lattice must have shape"),
    ("lattice float", _edit("lattice", lambda a: a.astype(float)), "/refined/t/lattice", "kind 'iu'"),
    ("values 1-D", _edit("values", lambda a: a[:, 0]), "/refined/t/values", "expected a 2-D array"),
    ("values short", _edit("values", lambda a: a[:-1]), "/refined/t", r"values must be \(N"),
    ("values NaN", _set("values", (0, 0), np.nan), "/refined/t", "not finite"),
    ("corners missing", lambda g: g.__delitem__("corners"), "/refined/t/corners", "missing"),
    ("corners out of range", _set("corners", (0, 0), 10 ** 6), "/refined/t", "refers to a node"),
    ("child out of range", _set("child", 0, 10 ** 6), "/refined/t", "out of range"),
    ("child a cycle", _set("child", 0, 0), "/refined/t", "children must follow"),
    ("child past the end", _edit("child", lambda a: np.where(a >= 0, a.max() + 1, a)), "/refined/t",
     "out of range|children must follow"),
    ("parent wrong", _set("parent", -1, 0), "/refined/t", "parent"),
    ("status pending", _set("status", 0, 0), "/refined/t/status", "never measured"),
    ("status unknown", _set("status", 0, 7), "/refined/t", "status must be 0"),
    ("layout unknown", _attr("layout", "iso9"), "/refined/t", "refined layout must be one of"),
    ("layout missing", _attr("layout", None), "/refined/t", "refined layout must be one of"),
    ("theta_max out of range", _attr("theta_max", 2.0), "/refined/t", "theta_max must lie"),
    ("base short", _attr("base", np.array([2, 2])), "/refined/t", "base must be 3 integers"),
    ("base float", _attr("base", np.array([2.0, 2.0, 3.0])), "/refined/t@base", "1-D integer array"),
    ("base too many roots", _attr("base", np.array([9, 9, 9])), "/refined/t", "cannot hold the 729 roots"),
    ("max_level missing", _attr("max_level", None), "/refined/t@max_level", "must be an integer"),
    ("max_level too deep", _attr("max_level", 40), "/refined/t", "max_level"),
    ("provenance not JSON", _attr("provenance_json", "{"), "/refined/t@provenance_json", "not JSON"),
]


@pytest.mark.parametrize("label, mutate, where, problem", CORRUPTIONS, ids=[c[0] for c in CORRUPTIONS])
def test_a_damaged_group_raises_a_store_error_naming_it(tables_by_layout, tmp_path, label, mutate, where, problem):
    table = tables_by_layout["iso3u"]
    path = tmp_path / "d.h5"
    with h5py.File(path, "w") as f:
        write_refined_group(f, table, "t")
        mutate(f["/refined/t"])
    with h5py.File(path, "r") as f:
        with pytest.raises(StoreError, match=problem) as info:
            read_refined_group(f, "t")
    err = info.value
    assert err.path == str(path) and err.where == where and str(err).startswith(f"{path}: {where}: "), str(err)
    assert str(path) not in err.problem  # named once, not wrapped twice
    with pytest.raises(StoreError, match=problem):
        load_refined(path)


def test_missing_group_and_file(tmp_path):
    path = tmp_path / "e.h5"
    with h5py.File(path, "w") as f:
        f.create_group("tables")
    with pytest.raises(StoreError, match="/refined: the file holds no refined table"):
        load_refined(path)
    with h5py.File(path, "r") as f:
        with pytest.raises(StoreError, match=r"/refined/x: no such refined table; have \[\]"):
            read_refined_group(f, "x")
    with pytest.raises(StoreError):
        load_refined(tmp_path / "absent.h5")
    (tmp_path / "junk.h5").write_bytes(b"not an hdf5 file" * 64)
    with pytest.raises(StoreError):
        load_refined(tmp_path / "junk.h5")


# ------------------------------------------------------------------------ 8: layouts
@pytest.mark.parametrize("name", LAYOUT_NAMES)
def test_coordinates_poses_and_directions_round_trip(name):
    lay = RefinedLayout(name)
    rng = np.random.default_rng(15)
    x = lay.lo + (lay.hi - lay.lo) * rng.random((500, lay.ndim))
    theta = [0, 2] if name == "aniso4" else [0, 1]
    x[:, theta] = np.clip(x[:, theta], 0.02, None)  # φ is undefined on the pole
    poses = lay.poses(x)
    assert poses.shape == (500, 4) and np.all((poses[:, [1, 3]] >= 0) & (poses[:, [1, 3]] < TWO_PI))
    if name != "aniso4":
        assert np.all(poses[:, 1] == 0.0)
    np.testing.assert_array_equal(poses[:, [0, 2]], x[:, theta])
    wi, wo = directions(poses)
    back = lay.coords(wi, wo)
    diff = back - x
    diff[:, lay.periodic] = (diff[:, lay.periodic] + math.pi) % TWO_PI - math.pi
    np.testing.assert_allclose(diff, 0.0, atol=1e-9)
    assert np.all(back >= lay.lo) and np.all(back[:, ~lay.periodic] <= lay.hi[~lay.periodic] + 1e-12)
    assert np.all(back[:, lay.periodic] < TWO_PI)
    # poses of coordinates past 2π wrap; the pose of a table node is that of its coordinates
    shifted = x.copy()
    shifted[:, lay.periodic] += TWO_PI
    np.testing.assert_allclose(lay.poses(shifted), poses, atol=1e-12)
    table = RefinedTable.empty(lay, BASES[name], 1)
    np.testing.assert_array_equal(table.poses_of([0, 3]), lay.poses(table.coords_of([0, 3])))


def test_iso3_folds_the_azimuth_difference_and_iso3u_keeps_its_sign():
    wi = directions(np.array([[0.5, 0.3, 0.7, 0.3 + 1.5 * math.pi]]))[0]
    wo = directions(np.array([[0.5, 0.3, 0.7, 0.3 + 1.5 * math.pi]]))[1]
    np.testing.assert_allclose(RefinedLayout("iso3").coords(wi, wo), [[0.5, 0.7, 0.5 * math.pi]], atol=1e-12)
    np.testing.assert_allclose(RefinedLayout("iso3u").coords(wi, wo), [[0.5, 0.7, 1.5 * math.pi]], atol=1e-12)
    np.testing.assert_allclose(RefinedLayout("aniso4").coords(wi, wo), [[0.5, 0.3, 0.7, 0.3 + 1.5 * math.pi]],
                               atol=1e-12)
    assert RefinedLayout("iso3").coords(np.zeros((2, 5, 3)) + [0, 0, 1], np.zeros((2, 5, 3)) + [1, 0, 0]).shape \
        == (2, 5, 3)


@pytest.mark.parametrize("name", LAYOUT_NAMES)
def test_density_and_description(name):
    lay = RefinedLayout(name, math.radians(88.0))
    rng = np.random.default_rng(16)
    x = lay.lo + (lay.hi - lay.lo) * rng.uniform(-0.2, 1.2, (4000, lay.ndim))
    w = lay.density(x)
    ti, to = x[:, 0], x[:, 2 if name == "aniso4" else 1]
    inside = (ti < METRIC_THETA_MAX) & (to < METRIC_THETA_MAX)
    assert np.all(w[~inside] == 0.0) and inside.any() and (~inside).any()
    np.testing.assert_allclose(w[inside], (np.cos(ti) ** 2 * np.sin(ti) * np.sin(to))[inside], rtol=1e-14)
    box = (lay.lo <= x) & (x <= lay.hi)
    assert np.all(w[np.all(box, axis=1)] >= 0.0)
    assert lay.density(x.reshape(2, 2000, lay.ndim)).shape == (2, 2000)
    # the density integrates to the cosine-weighted measure of the two caps (midpoint rule)
    n = 400
    t = (np.arange(n) + 0.5) * lay.theta_max / n
    cap = METRIC_THETA_MAX
    grid = np.zeros((n, n, lay.ndim))
    grid[..., 0], grid[..., 2 if name == "aniso4" else 1] = np.meshgrid(t, t, indexing="ij")
    phi = [k for k, a in enumerate(lay.axes) if a.startswith("phi")]
    integral = lay.density(grid).sum() * (lay.theta_max / n) ** 2 * np.prod(lay.hi[phi] - lay.lo[phi])
    want = (1 - math.cos(cap) ** 3) / 3 * (1 - math.cos(cap)) * (math.pi if name == "iso3" else TWO_PI ** (len(phi)))
    assert integral == pytest.approx(want, rel=0.02)
    d = lay.describe()
    assert d == {"name": name, "theta_max": math.radians(88.0)} and json.loads(json.dumps(d)) == d
    assert RefinedLayout(**d) == lay
    assert len(lay.axes) == lay.ndim == len(lay.lo) == len(lay.hi) == len(lay.periodic)
    assert np.all(lay.hi[lay.periodic] == TWO_PI) and np.all(lay.lo == 0.0)
    assert lay.axes[0] == "theta_i" and lay.hi[0] == lay.theta_max
