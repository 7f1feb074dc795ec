"""RefinedTable refusals (bad requests, bad readings, inconsistent arrays, corrupt trees) and blind-node filling."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from tables import TableError
from tables.refined import FILLED, MAX_LEVEL, MEASURED, PENDING, RefinedTable
from tables.refined.error import estimate
from tables.refined.layout import LAYOUT_NAMES, RefinedLayout
from refined_helpers import BASES, measure, random_values, built, table_arrays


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


@pytest.mark.parametrize("name, base, level, match", [
    ("iso3", (400, 400, 40), 2, "6,400,000 root cells; at most"),
    ("aniso4", (16, 16, 16, 16), 12, "more lattice nodes than int64 keys hold"),  # keys would collide
    ("iso3", (2, 2, 2), MAX_LEVEL + 1, "max_level"),
])
def test_sizes_past_the_bounds_are_refused_before_anything_is_built(name, base, level, match):
    with pytest.raises(TableError, match=match):
        RefinedTable.empty(RefinedLayout(name), base, level)
