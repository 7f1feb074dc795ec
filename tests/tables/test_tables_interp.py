"""Interpolation kernels against scipy's RegularGridInterpolator, edges, masks, NaN."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import RegularGridInterpolator

from tables.errors import GridError
from tables.interpolate import interpolate, locate_axis
from tables.param import Axis, cell_axis


def _index_values(shape, channels=2):
    """Values that encode their own multi-index: v = sum_d i_d * 10^(2d) (+ channel offset)."""
    idx = np.indices(shape).astype(float)
    base = sum(idx[d] * 100.0 ** d for d in range(len(shape)))
    return np.stack([base + 0.5 * c for c in range(channels)], axis=-1)


@st.composite
def grids(draw):
    ndim = draw(st.integers(1, 4))
    axes = []
    for d in range(ndim):
        n = draw(st.integers(2, 7))
        uniform = draw(st.booleans())
        lo = draw(st.floats(-3, 3))
        if uniform:
            nodes = lo + np.arange(n) * draw(st.floats(0.05, 2.0))
        else:
            steps = draw(st.lists(st.floats(0.05, 2.0), min_size=n - 1, max_size=n - 1))
            nodes = lo + np.concatenate([[0.0], np.cumsum(steps)])
        axes.append(Axis(f"a{d}", nodes))
    seed = draw(st.integers(0, 2**31 - 1))
    return tuple(axes), seed


@settings(max_examples=60, deadline=None)
@given(grids(), st.sampled_from([1, 2, 3, 5]))
def test_linear_and_nearest_equal_scipy_rgi(grid, channels):
    """On random grids, with 3 channels too (the kernel's RGB fast path)."""
    axes, seed = grid
    rng = np.random.default_rng(seed)
    shape = tuple(a.size for a in axes)
    values = _index_values(shape, channels)
    q = np.column_stack([rng.uniform(a.nodes[0], a.nodes[-1], 200) for a in axes])
    q[:5] = np.array([a.nodes[rng.integers(a.size)] for a in axes])  # exactly on nodes
    for method in ("linear", "nearest"):
        ref = RegularGridInterpolator([a.nodes for a in axes], values, method=method)(q)
        ours = interpolate(axes, values, q, method)
        if method == "linear":
            np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-12 * np.abs(values).max())
        else:
            # ties (t == 0.5 exactly) may differ in rounding; none occur with random floats
            np.testing.assert_array_equal(ours, ref)


def test_on_node_values_are_exact_and_encode_index():
    axes = (cell_axis("a", 5, 0, 1), cell_axis("b", 4, 0, 2, periodic=True), cell_axis("c", 3, 0, 1))
    values = _index_values((5, 4, 3), 1)
    mesh = np.stack(np.meshgrid(*[a.nodes for a in axes], indexing="ij"), -1)
    np.testing.assert_array_equal(interpolate(axes, values, mesh), values)


def test_periodic_axis_wraps_across_the_seam():
    ax = cell_axis("phi", 8, 0.0, 2 * math.pi, periodic=True)
    vals = np.cos(ax.nodes)[:, None]
    seam = np.array([[0.0], [2 * math.pi], [-2 * math.pi], [4 * math.pi + 1e-3]])
    # between the last node (15π/8) and the first (π/8 + 2π): the midpoint is 0 ≡ 2π
    expect = 0.5 * (vals[-1, 0] + vals[0, 0])
    res = interpolate((ax,), vals, seam)[:, 0]
    np.testing.assert_allclose(res[:3], expect, atol=1e-15)
    padded = np.concatenate([ax.nodes[-1:] - 2 * math.pi, ax.nodes, ax.nodes[:1] + 2 * math.pi])
    pv = np.concatenate([vals[-1:], vals, vals[:1]])
    q = np.random.default_rng(1).uniform(-10, 10, (300, 1))
    ref = RegularGridInterpolator([padded], pv)(np.mod(q - padded[0], 2 * math.pi) + padded[0])
    np.testing.assert_allclose(interpolate((ax,), vals, q), ref, atol=1e-13)


def test_clamped_edges_take_edge_values():
    ax = Axis("x", np.array([0.0, 1.0, 3.0]))
    vals = np.array([[1.0], [2.0], [5.0]])
    res = interpolate((ax,), vals, np.array([[-1e300], [-1.0], [0.0], [3.0], [7.0], [np.inf]]))[:, 0]
    np.testing.assert_array_equal(res, [1, 1, 1, 5, 5, 5])


def test_masked_corners_are_renormalized_and_unsupported_is_nan():
    ax = (Axis("x", np.array([0.0, 1.0])), Axis("y", np.array([0.0, 1.0])))
    vals = np.array([[1.0, 2.0], [3.0, 100.0]])[..., None]
    mask = np.array([[True, True], [True, False]])
    r = interpolate(ax, vals, np.array([[0.5, 0.5]]), mask=mask)[0, 0]
    assert r == pytest.approx((1 + 2 + 3) / 3)  # equal weights 1/4 each, renormalized over 3
    none = np.zeros((2, 2), bool)
    assert np.isnan(interpolate(ax, vals, np.array([[0.2, 0.3]]), mask=none)[0, 0])
    # a masked corner with zero weight does not matter
    assert interpolate(ax, vals, np.array([[0.0, 0.0]]), mask=mask)[0, 0] == 1.0


def test_nan_and_inf_coordinates():
    per = cell_axis("p", 4, 0, 1, periodic=True)
    lin = cell_axis("l", 3, 0, 1)
    vals = np.ones((4, 3, 1))
    q = np.array([[np.nan, 0.5], [0.5, np.nan], [np.inf, 0.5], [0.5, np.inf]])
    res = interpolate((per, lin), vals, q)[:, 0]
    assert np.isnan(res[:3]).all() and res[3] == 1.0


def test_n_dimensional_queries_and_scalar_values():
    ax = (cell_axis("a", 4, 0, 1), cell_axis("b", 5, 0, 1))
    vals = np.arange(20.0).reshape(4, 5)
    q = np.random.default_rng(2).uniform(0, 1, (3, 2, 7, 2))
    out = interpolate(ax, vals, q)
    assert out.shape == (3, 2, 7)
    np.testing.assert_allclose(out.reshape(-1), interpolate(ax, vals, q.reshape(-1, 2)))


def test_cubic_reproduces_cubic_polynomial_inside():
    ax = (Axis("x", np.linspace(0, 1, 9)), Axis("y", np.linspace(0, 2, 7)))
    X, Y = np.meshgrid(ax[0].nodes, ax[1].nodes, indexing="ij")
    vals = (X**3 - X * Y + 0.5 * Y**2)[..., None]
    q = np.random.default_rng(3).uniform([0, 0], [1, 2], (100, 2))
    res = interpolate(ax, vals, q, "cubic")[:, 0]
    exact = q[:, 0] ** 3 - q[:, 0] * q[:, 1] + 0.5 * q[:, 1] ** 2
    np.testing.assert_allclose(res, exact, atol=1e-3)


def test_locate_axis_and_errors():
    ax = cell_axis("p", 4, 0, 4, periodic=True)
    i0, i1, t = locate_axis(ax, [0.5, 3.9, 0.1])
    assert i0.tolist() == [0, 3, 3] and i1.tolist() == [1, 0, 0]
    np.testing.assert_allclose(t, [0.0, 0.4, 0.6])
    with pytest.raises(GridError, match="values shape"):
        interpolate((ax,), np.ones(5), [[0.0]])
    with pytest.raises(GridError, match="coordinates"):
        interpolate((ax,), np.ones(4), [[0.0, 1.0]])
    with pytest.raises(GridError, match="method"):
        interpolate((ax,), np.ones(4), [[0.0]], "quintic")
    with pytest.raises(GridError, match="strictly increasing"):
        Axis("bad", np.array([0.0, 0.0]))
    with pytest.raises(GridError, match="period"):
        Axis("bad", np.array([0.0, 5.0]), period=4.0)


def test_one_thread_kernel_and_sorted_visiting_order_agree_with_scipy():
    """Big tables take the cell-sorted path where the kernel does not prefetch (9 channels);
    one thread takes the serial compile."""
    from tables.interpolate import set_threads
    from tables.param import halfdiff3

    p = halfdiff3(30, 40, 60)  # 5.2 MB of values: above the sorting threshold
    values = _index_values(p.shape, 9)
    rng = np.random.default_rng(4)
    q = np.column_stack([rng.uniform(a.nodes[0], a.nodes[-1], 5000) for a in p.axes])
    ref = RegularGridInterpolator([a.nodes for a in p.axes], values)(q)
    prev = set_threads(1)
    try:
        serial = interpolate(p.axes, values, q)
    finally:
        set_threads(prev)
    np.testing.assert_allclose(serial, ref, rtol=0, atol=1e-12 * values.max())
    np.testing.assert_array_equal(interpolate(p.axes, values, q), serial)


@pytest.mark.parametrize("method", ["linear", "nearest"])
@pytest.mark.parametrize("ndim,channels,masked", [(3, 3, False), (3, 3, True), (3, 9, False), (3, 9, True),
                                                   (4, 3, False), (4, 3, True)])
def test_big_batches_equal_small_ones_on_edges_seams_and_nan(method, ndim, channels, masked):
    """Big batches on a big table (sorted by cell and results put back where the kernel does
    not prefetch, here 9 channels; in random order with prefetching otherwise) give exactly
    what small batches (never sorted) give, also on rows at and beyond the edges, across the
    periodic seams, on nodes, and with NaN or inf."""
    from tables.interpolate import prefetches
    from tables.param import halfdiff3, spherical4

    assert prefetches(ndim, channels, method) == (channels <= 8)  # both paths are exercised
    # all above the sorting threshold: 5.2 MB at 9 channels, 6.3 MB at 3 on 4 axes
    p = (halfdiff3(30, 40, 60) if channels > 3 else halfdiff3(40, 60, 120)) if ndim == 3 else spherical4(16, 32, 16, 32)
    values = _index_values(p.shape, channels)
    mask = np.random.default_rng(1).random(p.shape) > 0.1 if masked else None
    rng = np.random.default_rng(5)
    q = np.column_stack([rng.uniform(a.nodes[0], a.nodes[-1], 6000) for a in p.axes])
    for d, a in enumerate(p.axes):
        seam = [a.nodes[-1] + 0.5 * (a.nodes[0] + a.period - a.nodes[-1])] if a.period > 0 else []
        special = [a.nodes[0] - 1.0, a.nodes[-1] + 1.0, 10.0, -10.0, math.nan, math.inf, -math.inf, *seam,
                   *a.nodes[[0, 1, -2, -1]]]
        rows = rng.choice(q.shape[0], 400, replace=False)
        q[rows, d] = rng.choice(special, 400)
    big = interpolate(p.axes, values, q, method, mask=mask)
    small = np.concatenate([interpolate(p.axes, values, q[i:i + 500], method, mask=mask)
                            for i in range(0, q.shape[0], 500)])
    np.testing.assert_array_equal(big, small)
    assert np.isnan(big).any() and np.isfinite(big).sum() > 0.7 * big.size


def test_huge_coordinates_on_an_uneven_periodic_axis_stay_within_the_values():
    """The wrap of |x| >> period may round a hair outside the period: the weight is clamped,
    so the result is a convex combination of node values, never an extrapolation."""
    a = Axis("a", np.array([0.0, 0.3, 1.0]), period=1.5)
    got = interpolate((a,), np.array([0.0, 1.0, 2.0]), [[-1e300], [1e300], [1e17], [-1e17], [1e16], [-7.25]])
    assert np.all((got >= 0.0) & (got <= 2.0))


@pytest.mark.parametrize("rows", [300, 5000])  # below and above the sorting threshold
def test_out_may_be_a_strided_or_fortran_array(rows):
    from tables.interpolate import interpolate_flat, pack_axes
    from tables.param import halfdiff3

    p = halfdiff3(30, 60, 120)
    values = np.ascontiguousarray(_index_values(p.shape, 3).reshape(-1, 3))
    rng = np.random.default_rng(2)
    q = np.column_stack([rng.uniform(ax.nodes[0], ax.nodes[-1], rows) for ax in p.axes])
    grid = pack_axes(p.axes)
    ref = interpolate_flat(grid, values, None, q)
    wide = np.zeros((rows, 5))
    interpolate_flat(grid, values, None, q, out=wide[:, 1:4])
    fortran = np.asfortranarray(np.zeros((rows, 3)))
    interpolate_flat(grid, values, None, q, out=fortran)
    np.testing.assert_array_equal(wide[:, 1:4], ref)
    np.testing.assert_array_equal(fortran, ref)
    assert not wide[:, 0].any() and not wide[:, 4].any()
    with pytest.raises(GridError, match="out must have shape"):
        interpolate_flat(grid, values, None, q, out=np.zeros((rows, 2)))
