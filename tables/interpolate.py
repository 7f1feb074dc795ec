"""Nearest and multilinear interpolation on rectilinear grids with periodic/clamped axes.

Shapes: ``values`` is ``grid_shape + (C,)``; queries are grid coordinates ``(..., D)``;
results are ``(..., C)``.  Nodes may be non-uniform (binary search) or uniform (O(1) index).
Values may be float32 or float64, read as they are stored (a float32 table moves half the
bytes).  Results are float64 either way.  Weights and blends are float64, except the common
case of 3 channels, linear, 3 or 4 axes and no mask, which blends in the values' precision
(:mod:`tables._interp_kernels`): on a float32 table it agrees with the float64 blend of the
same values to a few float32 ulps (~2e-7 relative).

Edges
-----
A clamped axis takes the edge value outside [nodes[0], nodes[-1]] (no extrapolation).  A
periodic axis of period P wraps the query into [nodes[0], nodes[0] + P) and interpolates
across the seam between the last node and ``nodes[0] + P``.

Masked cells (the documented rule)
----------------------------------
``mask`` (``grid_shape``, True = valid) marks cells that were blind or never measured.
*Linear*: corners that are masked are dropped and the weights of the valid corners are
renormalized to sum to 1.  *Nearest*: the nearest node is used if valid.  A query whose
corners with positive weight are all masked (or whose nearest node is masked) has **no
support**: these functions return NaN there, and :class:`tables.Table` replaces it by the
value of the nearest valid cell (Euclidean distance in index space), never by a silent 0.

Queries with a NaN coordinate, or ±inf on a periodic axis, give NaN.  With all cells valid
and in-range queries the linear result on float64 values equals
``scipy.interpolate.RegularGridInterpolator`` (``method="linear"``) to rounding.

*Cubic* goes through scipy's ``RegularGridInterpolator(method="cubic")`` on a grid padded
by three wrapped nodes on each side of every periodic axis; masked cells take their
nearest valid value first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from tables._interp_kernels import BLOCK, _kernel, _kernel_serial, _locate_many
from tables._order_kernels import cell_keys, counting_order, unpermute
from tables.errors import GridError
from tables.param import Axis
from tables.precision import kept_dtype

METHODS = ("nearest", "linear", "cubic")
#: Largest number of dimensions handled by the compiled kernels.
MAX_DIM = 8


@dataclass(frozen=True)
class GridArrays:
    """Per-axis arrays the kernels read (built once per table by :func:`pack_axes`)."""

    lo: NDArray[np.float64]
    inv_step: NDArray[np.float64]
    size: NDArray[np.int64]
    period: NDArray[np.float64]
    uniform: NDArray[np.bool_]
    nodes: NDArray[np.float64]
    offset: NDArray[np.int64]
    stride: NDArray[np.int64]


def pack_axes(axes: tuple[Axis, ...]) -> GridArrays:
    """Flatten axes into the arrays of :class:`GridArrays` (C-order cell strides)."""
    if not 1 <= len(axes) <= MAX_DIM:
        raise GridError(f"grids need 1 to {MAX_DIM} axes; got {len(axes)}")
    size = np.array([a.size for a in axes], dtype=np.int64)
    step = np.array([(a.nodes[-1] - a.nodes[0]) / (a.size - 1) if a.size > 1 else 1.0 for a in axes])
    stride = np.ones(len(axes), dtype=np.int64)
    for d in range(len(axes) - 2, -1, -1):
        stride[d] = stride[d + 1] * size[d + 1]
    return GridArrays(
        lo=np.array([a.nodes[0] for a in axes]), inv_step=1.0 / step, size=size,
        period=np.array([a.period for a in axes]), uniform=np.array([a.uniform for a in axes]),
        nodes=np.concatenate([a.nodes for a in axes]),
        offset=np.concatenate([[0], np.cumsum(size)]).astype(np.int64), stride=stride,
    )


def locate_axis(axis: Axis, x: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Bracketing node indices (i0, i1) and weight t of i1 for grid coordinates x on one axis.

    Parameters
    ----------
    axis : Axis
    x : array_like, shape (M,)

    Returns
    -------
    i0, i1 : ndarray of int64, shape (M,)
    t : ndarray of float64, shape (M,)
        NaN for a NaN coordinate.
    """
    xs = np.ascontiguousarray(np.asarray(x, dtype=np.float64).reshape(-1))
    i0 = np.empty(xs.size, dtype=np.int64)
    i1 = np.empty(xs.size, dtype=np.int64)
    t = np.empty(xs.size)
    step = (axis.nodes[-1] - axis.nodes[0]) / (axis.size - 1) if axis.size > 1 else 1.0
    _locate_many(axis.nodes, axis.nodes[0], 1.0 / step, axis.uniform, axis.period, xs, i0, i1, t)
    return i0, i1, t


#: Tables larger than this (bytes) get their queries sorted by cell first, unless the kernel
#: takes a path that prefetches (:func:`prefetches`).
SORT_BYTES = 4 << 20
#: Bytes of table per sorting bucket: small, so that the 2^D corner regions a bucket touches
#: (one per neighbour along the outer axes) stay in L1/L2 together.
BUCKET_BYTES = 64 << 10


def prefetches(ndim: int, channels: int, method: str) -> bool:
    """True when the kernel prefetches all of each query's corners: up to 8 channels, and
    nearest or linear on 3 or 4 axes.  There random queries need no sorting: measured on one
    thread, 3 channels, linear took 33 ns a query unsorted against 46 sorted on a 33 MiB
    table, and 78 against 94 on a 375 MiB one (nearest: 26-32 against 45-49, 31-41 against
    81-85).  With more channels a corner spans more cache lines than it prefetches, and
    sorting still wins (31 channels: 181 ns sorted, 405 unsorted)."""
    return channels <= 8 and (method == "nearest" or ndim in (3, 4))


def query_order(grid: GridArrays, values: NDArray, coords: NDArray) -> tuple[NDArray, NDArray] | None:
    """Visiting order of the queries, cell bucket by bucket, and the coordinates in that order.

    Random queries on a table larger than the caches are bound by memory latency; visiting
    them bucket by bucket turns most corner fetches into cache hits.  Returns
    ``(position, visited)``: row r is visited ``position[r]``-th and ``visited`` (M, D) holds
    the coordinates in visiting order, which the kernel reads sequentially.
    Returns None when the table is small or there are few queries (no reordering needed).
    """
    if values.nbytes <= SORT_BYTES or coords.shape[0] < 4 * BLOCK:
        return None
    per_cell = values.shape[1] * values.itemsize
    shift = max(0, int(math.log2(max(BUCKET_BYTES // per_cell, 1))))
    keys = np.empty(coords.shape[0], dtype=np.int64)
    cell_keys(coords, grid.lo, grid.inv_step, grid.size, grid.period, grid.stride, shift, keys)
    position = np.empty(coords.shape[0], dtype=np.int64)
    visited = np.empty_like(coords)
    counting_order(keys, (values.shape[0] >> shift) + 1, coords, position, visited)
    return position, visited


def interpolate_flat(grid: GridArrays, values: NDArray, mask: NDArray | None, coords: NDArray,
                     method: str = "linear", out: NDArray | None = None) -> NDArray[np.float64]:
    """Low-level entry: ``values`` (N_cells, C) C-contiguous float32 or float64, ``coords`` (M, D).

    ``mask`` is a flat uint8/bool array of N_cells (1 = valid) or None.  Writes ``out``
    (M, C) float64 if given.  ``method`` is ``"nearest"`` or ``"linear"``.  On a large table the
    queries are visited in cell order (:func:`query_order`), their results gathered in
    visiting order and then put back in query order.
    """
    if method not in ("nearest", "linear"):
        raise GridError(f"method must be 'nearest' or 'linear' here; got {method!r}")
    if values.dtype not in (np.float32, np.float64) or not values.flags.c_contiguous:
        raise GridError(f"values must be C-contiguous float32 or float64; got {values.dtype}")
    coords = np.ascontiguousarray(coords, dtype=np.float64)
    if out is None:
        out = np.empty((coords.shape[0], values.shape[1]), dtype=np.float64)
    elif out.shape != (coords.shape[0], values.shape[1]):
        raise GridError(f"out must have shape {(coords.shape[0], values.shape[1])}; got {out.shape}")
    elif not out.flags.c_contiguous:  # the kernels write rows of a C-contiguous array
        out[...] = interpolate_flat(grid, values, mask, coords, method)
        return out
    has_mask = mask is not None
    m = mask if has_mask else np.ones(1, dtype=np.bool_)
    sorted_ = None if prefetches(coords.shape[1], values.shape[1], method) else query_order(grid, values, coords)
    kernel = _kernel_serial if numba.get_num_threads() == 1 else _kernel
    target, src = out, coords
    if sorted_ is not None:
        position, src = sorted_
        target = np.empty_like(out)
    kernel(src, values, m, has_mask, grid.lo, grid.inv_step, grid.size, grid.period,
           grid.uniform, grid.nodes, grid.offset, grid.stride, method == "nearest", sorted_ is None, target)
    if sorted_ is not None:
        unpermute(target, position, out)
    return out


def interpolate(axes: tuple[Axis, ...], values: ArrayLike, coords: ArrayLike, method: str = "linear",
                mask: ArrayLike | None = None) -> NDArray[np.float64]:
    """Interpolate gridded values at grid coordinates.

    Parameters
    ----------
    axes : tuple of Axis, length D
    values : array_like, shape ``grid_shape + (C,)`` or ``grid_shape``
        float32 or float64 values are read as they are; other input is converted to float64.
    coords : array_like, shape (..., D)
        Grid coordinates (warped where an axis has a warp).
    method : {"nearest", "linear", "cubic"}
    mask : array_like of bool, shape grid_shape, optional
        True where the cell is valid.

    Returns
    -------
    ndarray of float64, shape ``coords.shape[:-1] + (C,)`` (or ``coords.shape[:-1]`` for scalar values)
        NaN where a query has no support (see the module docstring).
    """
    shape = tuple(a.size for a in axes)
    vals = np.asarray(values)
    vals = vals.astype(kept_dtype(vals.dtype), copy=False)
    scalar = vals.shape == shape
    if scalar:
        vals = vals[..., None]
    if vals.shape[:-1] != shape:
        raise GridError(f"values shape {vals.shape} does not match grid shape {shape} (+ channels)")
    q = np.asarray(coords, dtype=np.float64)
    if q.ndim == 0 or q.shape[-1] != len(axes):
        raise GridError(f"coordinates must have shape (..., {len(axes)}); got {q.shape}")
    flat_mask = None if mask is None else np.ascontiguousarray(np.asarray(mask, dtype=bool).reshape(-1))
    if flat_mask is not None and flat_mask.size != vals[..., 0].size:
        raise GridError(f"mask must have the grid shape {shape}; got {np.shape(mask)}")
    rows = q.reshape(-1, len(axes))
    if method == "cubic":
        res = interpolate_cubic(axes, vals, rows, flat_mask)
    elif method in METHODS:
        flat_vals = np.ascontiguousarray(vals.reshape(-1, vals.shape[-1]))
        res = interpolate_flat(pack_axes(tuple(axes)), flat_vals, flat_mask, rows, method)
    else:
        raise GridError(f"unknown interpolation method {method!r}; allowed {METHODS}")
    res = res.reshape(q.shape[:-1] + (vals.shape[-1],))
    return res[..., 0] if scalar else res


def nearest_valid_index(mask: NDArray[np.bool_]) -> NDArray[np.int64]:
    """For every cell, the flat index of the nearest valid cell (Euclidean, index space).

    Raises
    ------
    GridError
        If no cell is valid.
    """
    from scipy.ndimage import distance_transform_edt

    if not mask.any():
        raise GridError("the table has no valid cell to fall back on")
    idx = distance_transform_edt(~mask, return_distances=False, return_indices=True)
    return np.ravel_multi_index(tuple(idx), mask.shape).reshape(-1)


def _pad_periodic(axes, values):
    """Nodes and values padded by 3 wrapped nodes per side on each periodic axis."""
    grids = []
    for d, a in enumerate(axes):
        if a.period > 0.0 and a.size >= 3:
            k = 3
            nodes = np.concatenate([a.nodes[-k:] - a.period, a.nodes, a.nodes[:k] + a.period])
            values = np.concatenate([np.take(values, range(a.size - k, a.size), axis=d), values,
                                     np.take(values, range(k), axis=d)], axis=d)
        else:
            nodes = a.nodes
        grids.append(nodes)
    return grids, values


def interpolate_cubic(axes, values, rows, flat_mask) -> NDArray[np.float64]:
    """Cubic spline interpolation via scipy (see module docstring); rows (M, D)."""
    from scipy.interpolate import RegularGridInterpolator

    if any(a.size < 4 for a in axes):
        raise GridError("cubic interpolation needs at least 4 nodes on every axis")
    shape = values.shape[:-1]
    if flat_mask is not None and not flat_mask.all():
        src = nearest_valid_index(flat_mask.reshape(shape))
        values = values.reshape(-1, values.shape[-1])[src].reshape(values.shape)
    grids, padded = _pad_periodic(axes, np.asarray(values, dtype=np.float64))  # splines in float64
    q = np.array(rows, dtype=np.float64)
    for d, a in enumerate(axes):
        if a.period > 0.0:
            q[:, d] = a.nodes[0] + np.mod(q[:, d] - a.nodes[0], a.period)
        else:
            q[:, d] = np.clip(q[:, d], a.nodes[0], a.nodes[-1])
    rgi = RegularGridInterpolator(grids, padded, method="cubic", bounds_error=False, fill_value=np.nan)
    return np.asarray(rgi(q), dtype=np.float64)


def set_threads(n: int) -> int:
    """Set the number of numba threads used by the kernels; returns the previous value."""
    prev = numba.get_num_threads()
    numba.set_num_threads(int(n))
    return prev
