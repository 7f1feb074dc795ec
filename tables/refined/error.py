"""A posteriori error of a :class:`~tables.refined.RefinedTable`, leaf by leaf, and which leaves to split.

Two estimates of a leaf's mean-square interpolation error, from the nodes the table has:

* **curvature** (:func:`curvature`): along each axis k, second differences of the values
  across the leaf's edges, D = f(x − h) − 2 f(x) + f(x + h) (h the leaf's width along k),
  bound linear interpolation's error by |D| / 8 (the remainder h² |f''| / 8); this also says
  *along which axes* the leaf needs splitting;
* **surplus** (:func:`surplus`): how far the parent's multilinear interpolant missed the
  leaf's own corners (the hierarchical surplus; H.-J. Bungartz & M. Griebel, "Sparse
  grids", Acta Numerica 13, 2004, Sec. 3.1), the parent's error, divided by what one more
  split gained last time (the surplus ratio to the grandparent, its square clamped to [1/16, 1]: :data:`R2_MIN`).

A leaf's E_c² is the larger of the two (each times its mean-square factor), times w V, the
error metric's density (:meth:`~tables.refined.layout.RefinedLayout.density`) at the centre
and the volume.  With N² = Σ_c w V mean_corners(f²),

    estimate = sqrt(Σ E_c² / N²),

which is the cosine-weighted relative RMSE (:func:`tables.metrics.cosine_weighted_rel_rmse`)
over pairs uniform on the θ < 80° caps: what a run compares with its target.
:func:`marked` picks the fewest leaves (largest E_c² first) that should bring it under the
target.  A root leaf has no parent and no estimate (infinite): split every root once first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tables.errors import TableError
from tables.refined.checks import corner_bits
from tables.refined.table import RefinedTable

Array = NDArray[np.float64]
#: Mean square over a cell of linear interpolation's error bubble, relative to its peak²
#: (8/15 for one axis; 0.47 for three equal ones): the surplus estimate's factor.
BUBBLE_MEAN_SQUARE = 0.5
#: The curvature estimate's factor: |D| / 8 is each edge's largest error, summed over axes;
#: the mean square over the cell is about a fifth of that bound's square (calibrated on GGX
#: conductors and the RGL materials, where the estimate then stays within a factor 1.5 of
#: the error against the sample: ``bench/bench_refine.py``).
CURVATURE_MEAN_SQUARE = 0.2
#: Smallest surplus ratio² a split is assumed to gain (1/16: a resolved function, error ∝ h²).
R2_MIN = 1.0 / 16.0
#: An axis is split when its curvature error is at least this share of the leaf's largest.
AXIS_SHARE = 0.5


@dataclass(frozen=True)
class RefinedEstimate:
    """The estimate of one table (module docstring).

    Attributes
    ----------
    leaves : ndarray of int, (L,)
        Leaf cell ids.
    err2 : ndarray, (L,)
        E_c² of each leaf (inf for a root leaf; 0 where the metric's density is 0).
    axes : ndarray of int, (L,)
        Bit mask of the axes each leaf should be split along (bit d − 1 − k: axis k).
    weight : ndarray, (L,)
        w V of each leaf.
    norm2 : float
        N².
    value : float
        The estimated relative RMSE (dimensionless).
    """

    leaves: NDArray[np.int64]
    err2: Array
    axes: NDArray[np.int64]
    weight: Array
    norm2: float
    value: float


def surplus(table: RefinedTable, cells: NDArray[np.int64]) -> Array:
    """Mean over each cell's corners that its parent lacks of Σ_channels (f − L_parent)², (K,).

    L_parent is the parent's multilinear interpolant, so this is the surplus of the split
    that made the cell, (1/sr)²; NaN for a root.
    """
    out = np.full(len(cells), np.nan)
    c = cells[table.parent[cells] >= 0]
    if not len(c):
        return out
    d, parent = table.layout.ndim, table.parent[c]
    corner = table.corner_lattice(table.origin[c], table.level[c])
    x = (corner - table.origin[parent][:, None, :]) / table.sizes(table.level[parent])[:, None, :]  # (K, 2^d, d)
    weights = np.prod(np.where(corner_bits(d)[None, None] == 1, x[:, :, None, :], 1.0 - x[:, :, None, :]), axis=-1)
    predicted = np.einsum("lkj,ljc->lkc", weights, table.values[table.corners[parent]])
    sq = np.sum((table.values[table.corners[c]] - predicted) ** 2, axis=-1)
    new = np.maximum(np.sum(np.any((x > 0.0) & (x < 1.0), axis=-1), axis=1), 1)
    out[table.parent[cells] >= 0] = np.sum(sq, axis=1) / new
    return out


def _mirror(table: RefinedTable, x: Array) -> Array:
    """Coordinates past a mirror face folded back (iso3's φd = 0 and π); NaN past θ limits."""
    lo, hi, out = table.layout.lo, table.layout.hi, x.copy()
    for k, name in enumerate(table.layout.axes):
        if table.layout.periodic[k]:
            continue
        if name == "phi_d":
            out[..., k] = np.where(x[..., k] < lo[k], 2 * lo[k] - x[..., k], x[..., k])
            out[..., k] = np.where(out[..., k] > hi[k], 2 * hi[k] - out[..., k], out[..., k])
        else:
            out[..., k] = np.where((x[..., k] < lo[k]) | (x[..., k] > hi[k]), np.nan, x[..., k])
    return out


def curvature(table: RefinedTable, leaves: NDArray[np.int64]) -> Array:
    """Largest linear-interpolation error along each axis, mean over the leaf's edges, (L, d), 1/sr.

    Along axis k, for each of the leaf's 2^(d−1) edges on it, the second differences at both
    ends, with the outer values read from the table (a node where there is one), give the
    edge's error max(|D0|, |D1|) / 8 (channels in quadrature).  Mirror faces fold the outer
    point back (a peak on the plane of symmetry is seen); past a θ limit only the inner end
    counts.
    """
    d = table.layout.ndim
    span = table.span
    size = table.sizes(table.level[leaves]).astype(np.float64)  # (L, d)
    corner = table.corner_lattice(table.origin[leaves], table.level[leaves])  # (L, 2^d, d)
    f = table.values[table.corners[leaves]]  # (L, 2^d, C)
    out = np.zeros((len(leaves), d))
    for k in range(d):
        lower = corner_bits(d)[:, k] == 0
        step = np.zeros(d)
        step[k] = 1.0
        x0, f0, f1 = corner[:, lower], f[:, lower], f[:, ~lower]
        h = size[:, None, k, None] * step
        fm, f2 = (table.eval_coords(_mirror(table, table.layout.lo + o * span)) for o in (x0 - h, x0 + 2 * h))
        d0 = np.sqrt(np.sum((fm - 2 * f0 + f1) ** 2, axis=-1))
        d1 = np.sqrt(np.sum((f0 - 2 * f1 + f2) ** 2, axis=-1))
        out[:, k] = np.nan_to_num(np.mean(np.fmax(d0, d1), axis=1)) / 8.0
    return out


def leaf_error(table: RefinedTable, leaves: NDArray[np.int64]) -> tuple[Array, NDArray[np.int64]]:
    """Mean-square interpolation error (1/sr)² and axes to split of leaves with a parent, (L,) x 2.

    The error is the larger of :data:`CURVATURE_MEAN_SQUARE` (Σ_k e_k)² (:func:`curvature`)
    and :data:`BUBBLE_MEAN_SQUARE` S r² (S the :func:`surplus`, r² = S / S_parent clamped to
    [:data:`R2_MIN` = 1/16, 1]; 1/4 without a grandparent).  The axes are those whose e_k reaches
    :data:`AXIS_SHARE` of the largest, among those not yet at ``max_level``; where the
    curvature sees nothing, the parent's split axes.
    """
    d = table.layout.ndim
    e = curvature(table, leaves)
    s_leaf = surplus(table, leaves)
    s_parent = surplus(table, np.maximum(table.parent[leaves], 0))
    with np.errstate(invalid="ignore", divide="ignore"):
        r2 = np.clip(s_leaf / s_parent, R2_MIN, 1.0)
    r2 = np.where(np.isfinite(r2) & (table.parent[np.maximum(table.parent[leaves], 0)] >= 0), r2, 0.25)
    err2 = np.fmax(BUBBLE_MEAN_SQUARE * s_leaf * r2, CURVATURE_MEAN_SQUARE * np.sum(e, axis=1) ** 2)
    room = table.level[leaves] < table.max_level
    e = np.where(room, e, 0.0)
    pick = room & (e >= AXIS_SHARE * np.max(e, axis=1, keepdims=True)) & (e > 0.0)
    bits = 1 << np.arange(d - 1, -1, -1)
    axes = np.sum(pick * bits, axis=1)
    parent_split = np.where(table.parent[leaves] >= 0, table.split[np.maximum(table.parent[leaves], 0)], 0)
    fallback = np.where(room.any(axis=1), parent_split & np.sum(room * bits, axis=1), 0)
    fallback = np.where((fallback == 0) & room.any(axis=1), np.sum(room * bits, axis=1), fallback)
    return err2, np.where(axes > 0, axes, fallback)


def estimate(table: RefinedTable) -> RefinedEstimate:
    """The a posteriori estimate of ``table`` (module docstring)."""
    if table.channels == 0:
        raise TableError("refined table: no readings yet to estimate an error from")
    leaves = table.leaves()
    span = table.span
    size = table.sizes(table.level[leaves]).astype(np.float64)
    centre = table.layout.lo + (table.origin[leaves] + 0.5 * size) * span
    weight = table.layout.density(centre) * np.prod(span * size, axis=1)
    norm2 = float(np.sum(weight * np.mean(np.sum(table.values[table.corners[leaves]] ** 2, axis=-1), axis=1)))
    room = table.level[leaves] < table.max_level  # roots split along every axis with room left
    err2, axes = np.full(len(leaves), np.inf), np.sum(room << np.arange(table.layout.ndim - 1, -1, -1), axis=1)
    deep = table.parent[leaves] >= 0
    if np.any(deep):
        e2, ax = leaf_error(table, leaves[deep])
        err2[deep], axes[deep] = weight[deep] * e2, ax
    err2[weight == 0.0] = 0.0
    total = float(np.sum(err2))
    value = float(np.sqrt(total / norm2)) if norm2 > 0.0 else (0.0 if total == 0.0 else np.inf)
    return RefinedEstimate(leaves, err2, axes, weight, norm2, value)


def marked(table: RefinedTable, est: RefinedEstimate, target: float, safety: float = 0.8,
           reduction: float = 0.25, bulk: float = 0.5) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The fewest leaves to split (and their axes) so the estimate should fall to ``safety · target``.

    Leaves are taken largest E_c² first (Dörfler's bulk criterion, W. Dörfler, SIAM J. Numer.
    Anal. 33, 1996, Eq. 4.4, the bulk set by the target) until the error left,
    Σ_kept E² + ``reduction`` Σ_split E², is at most (safety · target)² N²; a split is
    assumed to leave ``reduction`` of a leaf's E² (1/4: the error halves).  A round takes at
    most the leaves that carry ``bulk`` of Σ E² (Dörfler's θ), so a far-off estimate is
    approached in several rounds, each re-estimated, rather than by splitting everything.
    Leaves with no axis left to split do not qualify, and when their error alone exceeds the
    allowance no split can meet the target: the result is empty then too (the plan stops at
    ``max_level``) rather than splitting every other leaf in vain.  Empty when the target is met.
    """
    if not (0.0 < target and 0.0 < safety <= 1.0 and 0.0 <= reduction < 1.0 and 0.0 < bulk <= 1.0):
        raise TableError(f"target must be > 0, safety and bulk in (0, 1] and reduction in [0, 1); got "
                         f"{target!r}, {safety!r}, {bulk!r}, {reduction!r}")
    allowed, total = (safety * target) ** 2 * est.norm2, float(np.sum(est.err2))
    none = np.zeros(0, dtype=np.int64)
    if total <= allowed:
        return none, none
    if not np.isfinite(total):  # leaves without an estimate (roots) are split first, along every axis
        keep = np.flatnonzero(~np.isfinite(est.err2) & (est.axes > 0))
        return est.leaves[keep], est.axes[keep]
    floor = float(np.sum(est.err2[est.axes == 0]))  # in leaves already at max_level on every axis
    if floor >= allowed:  # no split can bring the estimate to the target: stop rather than split all else
        return none, none
    can = np.flatnonzero((est.axes > 0) & (est.err2 > 0.0))
    order = can[np.argsort(-est.err2[can], kind="stable")]
    gained = np.cumsum(est.err2[order])
    k = int(np.searchsorted(-(total - (1.0 - reduction) * gained), -allowed)) + 1
    k_bulk = int(np.searchsorted(gained, bulk * total)) + 1
    keep = order[:min(k, k_bulk)]
    return est.leaves[keep], est.axes[keep]


__all__ = ["RefinedEstimate", "estimate", "marked", "surplus", "curvature", "leaf_error",
           "BUBBLE_MEAN_SQUARE", "CURVATURE_MEAN_SQUARE", "AXIS_SHARE"]
