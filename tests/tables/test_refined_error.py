"""tables.refined.error: the a posteriori estimate, its reference values, and which leaves and axes it marks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tables import TableError
from tables.metrics import cosine_weighted_rel_rmse, sample_pairs
from tables.refined import RefinedTable
from tables.refined.error import curvature, estimate, leaf_error, marked, surplus
from tables.refined.layout import LAYOUT_NAMES, RefinedLayout
from refined_helpers import BASES, measure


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


def test_no_split_is_asked_when_the_leaves_at_max_level_alone_miss_the_target():
    """Where the error sits in leaves that cannot be split further (a spike finer than the
    deepest cell), splitting every other leaf cannot meet the target: marked() says so (empty)
    instead of splitting them all, round after round (a measured satin once took 64,505
    readings for nothing)."""
    layout = RefinedLayout("iso3")
    spike = lambda x: (1.0 + 50.0 * np.exp(-((x[..., 0] - 0.4) ** 2 + (x[..., 1] - 0.4) ** 2) / 0.01)
                       + 0.1 * x[..., 2] ** 2)[..., None]  # noqa: E731
    table = RefinedTable.empty(layout, (2, 2, 2), 2)
    measure(table, spike)
    table.refine(table.leaves())
    measure(table, spike)
    first = table.leaves()[:8]  # the cells of root 0 (holding the spike) go to max_level
    table.refine(first)
    measure(table, spike)
    est = estimate(table)
    stuck = est.axes == 0
    assert stuck.any() and (~stuck).any()
    floor = float(np.sum(est.err2[stuck]))
    assert 0.0 < floor < float(np.sum(est.err2[np.isfinite(est.err2)]))
    target = 0.99 * math.sqrt(floor / est.norm2)  # just under what the stuck leaves alone leave
    leaves, axes = marked(table, est, target, safety=1.0)
    assert len(leaves) == 0 and len(axes) == 0
    total = float(np.sum(est.err2))
    if math.isfinite(total):  # a target between the floor and the total is still worked towards
        leaves, _ = marked(table, est, math.sqrt((floor + 0.5 * (total - floor)) / est.norm2), safety=1.0)
        assert len(leaves) and not np.any(np.isin(leaves, est.leaves[stuck]))
