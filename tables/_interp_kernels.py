"""Compiled kernels of :mod:`tables.interpolate` (numba, ``JIT`` options of :mod:`sim.numerics`).

Per query: locate the bracketing nodes on every axis (:func:`_axis`), then blend the 2^D
corners (unrolled for D = 3 and 4 without a mask, by weight doubling otherwise).  Queries
run in blocks of :data:`BLOCK`: copy the block axis-major, locate it axis by axis, then
blend and write the block's results to the block's rows, so that its scratch stays in L1.
The blend prefetches each query's corners some rows ahead (up to 8 channels, nearest or
3-4 axes), which makes random queries on tables far larger than the caches cheap.  For the
other cases :func:`tables.interpolate.query_order` first sorts the queries of a large table
by cell bucket (:mod:`tables._order_kernels`); the kernel runs on them in that order and
:func:`tables._order_kernels.unpermute` puts each result back in its row.

Values are float32 or float64 (each dtype compiles once, into the same cache file); the
results are float64.  The RGB blend of :func:`_blend_rgb` runs in the values' precision.

Speed notes (one thread, measured; figures in the README):

* The locate loop of a uniform axis is branch-free and vectorizes; rows outside its interior
  (edges, the periodic seam, NaN) take a second, scalar pass.  The nearest node is chosen
  arithmetically (``t > 0.5`` is a coin flip that mispredicts half the time).
* Hot loops pass no arrays to inlined helpers (numba counts a reference for each: two NRT
  calls a row) and index flat arrays with unsigned offsets (no negative-index wraparound).
* The blend prefetches the corners of the row :data:`PREFETCH_ROWS` ahead into L2; with
  that, queries in random order beat sorted ones (sorting costs 12-20 ns a query).
* Sorted results go out in visiting order; writing each to its own row during the blend
  costs several times more than the separate gather of
  :func:`tables._order_kernels.unpermute`.
* Scratch is allocated once per chunk of blocks, not per block.
"""

from __future__ import annotations

import math

import numpy as np

from sim.numerics import JIT, njit, prange, prefetch, variant

#: Rows ahead whose corners the blend asks the CPU to fetch into L2 (measured: 4, 8, 16 and 32
#: within noise of each other on 3 axes; 16 best on 4 axes).
PREFETCH_ROWS = 16

#: Queries per block of the parallel kernel (scratch stays in L1).
BLOCK = 256
#: Most chunks of blocks the parallel kernel shares among its threads (one scratch each).
CHUNKS = 64


@njit(inline="always", **JIT)
def _u(i):
    """Index i (known >= 0) as unsigned, so that numba adds no negative-index wraparound."""
    return np.uint64(i)


@njit(inline="always", **JIT)
def _axis(x, lo, inv_step, n, period, uniform, nodes, o):
    """(i0, i1, t) of grid coordinate x on the axis whose nodes are nodes[o:o+n].

    i0, i1 bracket x (i1 = 0 across the seam of a periodic axis) and t is the weight of i1;
    t = NaN for a NaN x, or an infinite x on a periodic axis.  The interior of a uniform
    axis (periodic or not) takes the O(1) fast path inline; the rest is :func:`_axis_edge`.
    """
    u = (x - lo) * inv_step
    if uniform and u >= 0.0 and u < n - 1.0:
        # no correction of i by the nodes: if rounding put x a hair outside cell i, the
        # clamped t gives the node value, equal to the neighbour cell's result to rounding
        i = int(u)
        return i, i + 1, min(max((x - nodes[o + i]) * inv_step, 0.0), 1.0)
    return _axis_edge(x, lo, inv_step, n, period, uniform, nodes, o)


@njit(**JIT)
def _axis_edge(x, lo, inv_step, n, period, uniform, nodes, o):
    """:func:`_axis` outside the uniform interior: NaN, edges, periodic wrap and seam,
    non-uniform axes (binary search)."""
    if not (x == x) or (period > 0.0 and not math.isfinite(x)):
        return 0, 0, math.nan
    if n == 1:
        return 0, 0, 0.0
    if period > 0.0:
        if x < lo or x >= lo + period:
            x = lo + (x - lo) - period * math.floor((x - lo) / period)
            # for |x| >> period the rounding of the wrap may land a hair outside the period
            x = min(max(x, lo), lo + period)
        last = nodes[o + n - 1]
        if x >= last:
            return n - 1, 0, min(max((x - last) / (lo + period - last), 0.0), 1.0)
    elif x <= lo:
        return 0, 1, 0.0
    elif x >= nodes[o + n - 1]:
        return n - 2, n - 1, 1.0
    if uniform:
        i = min(max(int((x - lo) * inv_step), 0), n - 2)
        if x < nodes[o + i] and i > 0:
            i -= 1
        elif x >= nodes[o + i + 1] and i < n - 2:
            i += 1
        return i, i + 1, min(max((x - nodes[o + i]) * inv_step, 0.0), 1.0)
    a, b = 0, n - 1
    while b - a > 1:
        m = (a + b) >> 1
        if nodes[o + m] <= x:
            a = m
        else:
            b = m
    return a, a + 1, min(max((x - nodes[o + a]) / (nodes[o + a + 1] - nodes[o + a]), 0.0), 1.0)


@njit(**JIT)
def _locate_many(nodes, lo, inv_step, uniform, period, xs, i0, i1, t):
    """:func:`_axis` over a 1-D array xs, writing i0, i1, t (each shaped like xs)."""
    n = nodes.shape[0]
    for r in range(xs.shape[0]):
        i0[r], i1[r], t[r] = _axis(xs[r], lo, inv_step, n, period, uniform, nodes, 0)




@njit(inline="always", **JIT)
def _locate_block(xs, n_rows, lo, inv_step, size, period, uniform, nodes, offset, stride, nearest,
                  bases, delta, tt):
    """For the first n_rows of the axis-major coordinates xs (D, BLOCK): base cell
    (< 0 if a coordinate is NaN), per-axis upper-neighbour offsets delta[d, j] and weights
    tt[d, j] (nearest: the nearest node, t = 0).

    On a uniform axis a branch-free loop (it vectorizes) handles the interior cells and a
    second pass gives the few rows outside them (edges, periodic seam, NaN) to :func:`_axis`.
    """
    for j in range(n_rows):
        bases[j] = 0
    for d in range(xs.shape[0]):
        l, s, n, per, uni, o, st = lo[d], inv_step[d], size[d], period[d], uniform[d], offset[d], stride[d]
        x_d, delta_d, t_d = xs[d], delta[d], tt[d]
        if uni:
            last = n - 1.0
            for j in range(n_rows):
                u = (x_d[j] - l) * s
                inside = (u >= 0.0) & (u < last)
                i = int(u if inside else 0.0)
                t = min(max((x_d[j] - nodes[_u(o + i)]) * s, 0.0), 1.0) if inside else 0.0
                if nearest:
                    i += t > 0.5  # arithmetic, not a branch: t > 0.5 is a coin flip
                    t = 0.0
                bases[j] += i * st if inside else 0
                delta_d[j] = st if inside else 0
                t_d[j] = t
        for j in range(n_rows):
            if uni and delta_d[j] != 0:
                continue
            a, b, t = _axis(x_d[j], l, s, n, per, uni, nodes, o)
            if not (t == t):
                bases[j] = -(1 << 62)
                t = 0.0
            if nearest:
                a += (b - a) * (t > 0.5)
                t = 0.0
            bases[j] += a * st
            delta_d[j] = (b - a) * st
            t_d[j] = t


@njit(inline="always", **JIT)
def _lerp3(v, b, d0, d1, d2, s0, s1, s2, t0, t1, t2):
    """Trilinear blend of the 8 corners at flat offset b of the flat values v (no mask), with
    weights s = 1 - t and t per axis (in the precision of v, so that no value is converted)."""
    e00 = s2 * v[_u(b)] + t2 * v[_u(b + d2)]
    e01 = s2 * v[_u(b + d1)] + t2 * v[_u(b + d1 + d2)]
    e10 = s2 * v[_u(b + d0)] + t2 * v[_u(b + d0 + d2)]
    e11 = s2 * v[_u(b + d0 + d1)] + t2 * v[_u(b + d0 + d1 + d2)]
    return s0 * (s1 * e00 + t1 * e01) + t0 * (s1 * e10 + t1 * e11)


@njit(inline="always", **JIT)
def _prefetch_corners(address, row_bytes, node, d0, d1, d2, span, ndim):
    """Ask for the cache lines of the 2^D corners of a cell on 3 or 4 axes.

    ``address``: byte address of the values; ``row_bytes``: bytes of one node's channels;
    ``node``: the cell's base node; d0, d1 (and d2 for D = 4): node offsets along the axes
    before the last.  Corners adjacent along the last axis are adjacent in memory, so each
    of the 2^(D-1) pairs is asked for at its first byte and at ``span`` bytes on (its last).
    """
    for q in (node, node + d1, node + d0, node + d0 + d1):
        prefetch(address + row_bytes * q)
        prefetch(address + row_bytes * q + span)
        if ndim == 4:
            prefetch(address + row_bytes * (q + d2))
            prefetch(address + row_bytes * (q + d2) + span)


@njit(inline="always", **JIT)
def _blend_rgb(start, n_rows, v, bases, delta, tt, tw, o):
    """The common case of :func:`_blend_block`: 3 or 4 axes, 3 channels, no mask, linear;
    rows with a NaN coordinate (base < 0) get NaN.

    ``v`` may be float32 or float64 (a node's 3 channels span 12 or 24 bytes).  The blend
    runs in the precision of ``v``: each row's weights 1 - t and t go through the scratch
    ``tw`` (2, D) of v's dtype, which rounds them once.  On a float32 table that saves
    converting the 24 or 48 corner values of every query to float64 (measured: 13 % of the
    time on a cache-resident table), at a cost of a few float32 roundings (~2e-7 relative,
    the table's own precision).  On a float64 table it is the float64 blend it always was."""
    ndim = delta.shape[0]
    address, row_bytes = v.ctypes.data, 3 * v.itemsize
    for j in range(n_rows):
        r = 3 * (start + j)
        if bases[j] < 0:
            o[r] = o[r + 1] = o[r + 2] = math.nan
            continue
        b = 3 * bases[j]
        ahead = j + PREFETCH_ROWS
        if ahead < n_rows and bases[ahead] >= 0:
            _prefetch_corners(address, row_bytes, bases[ahead], delta[0, ahead], delta[1, ahead],
                              delta[min(2, ndim - 2), ahead], row_bytes * delta[ndim - 1, ahead] + row_bytes - 1, ndim)
        for d in range(ndim):
            tw[0, d] = 1.0 - tt[d, j]
            tw[1, d] = tt[d, j]
        if ndim == 3:
            d0, d1, d2 = 3 * delta[0, j], 3 * delta[1, j], 3 * delta[2, j]
            s0, s1, s2, t0, t1, t2 = tw[0, 0], tw[0, 1], tw[0, 2], tw[1, 0], tw[1, 1], tw[1, 2]
            o[r] = _lerp3(v, b, d0, d1, d2, s0, s1, s2, t0, t1, t2)
            o[r + 1] = _lerp3(v, b + 1, d0, d1, d2, s0, s1, s2, t0, t1, t2)
            o[r + 2] = _lerp3(v, b + 2, d0, d1, d2, s0, s1, s2, t0, t1, t2)
        else:
            d0, d1, d2, d3 = 3 * delta[0, j], 3 * delta[1, j], 3 * delta[2, j], 3 * delta[3, j]
            s0, s1, s2, s3 = tw[0, 0], tw[0, 1], tw[0, 2], tw[0, 3]
            t0, t1, t2, t3 = tw[1, 0], tw[1, 1], tw[1, 2], tw[1, 3]
            for c in range(3):
                o[r + c] = (s0 * _lerp3(v, b + c, d1, d2, d3, s1, s2, s3, t1, t2, t3)
                            + t0 * _lerp3(v, b + d0 + c, d1, d2, d3, s1, s2, s3, t1, t2, t3))


@njit(inline="always", **JIT)
def _blend_block(start, n_rows, values, mask, has_mask, nearest, random_order, bases, delta, tt, tw, cw, ci, out):
    """Results of a located block into rows start .. start + n_rows of out.

    Linear with 3 channels, no mask, on 3 or 4 axes takes :func:`_blend_rgb`.  Otherwise
    nearest copies the node's values (NaN where it is masked), and linear builds each row's
    corner weights and offsets by doubling (2^D products instead of D·2^D), drops masked
    corners and renormalizes the rest (NaN without support).
    With ``random_order`` (queries not sorted by cell) the corners of the row
    :data:`PREFETCH_ROWS` ahead are prefetched (nearest, or 3 and 4 axes; complete for
    up to 8 channels), with their mask bytes.
    """
    ndim, channels = delta.shape[0], values.shape[1]
    v = values.reshape(-1)
    o = out.reshape(-1)
    if not has_mask and channels == 3 and not nearest and (ndim == 3 or ndim == 4):
        _blend_rgb(start, n_rows, v, bases, delta, tt, tw, o)
        return
    address, row_bytes, mask_address = v.ctypes.data, channels * v.itemsize, mask.ctypes.data
    for j in range(n_rows):
        ahead = j + PREFETCH_ROWS
        if random_order and ahead < n_rows and bases[ahead] >= 0:
            node = bases[ahead]
            if nearest:
                prefetch(address + row_bytes * node)
                prefetch(address + row_bytes * node + row_bytes - 1)
            elif ndim == 3 or ndim == 4:
                d0, d1, d2, last = delta[0, ahead], delta[1, ahead], delta[min(2, ndim - 2), ahead], delta[ndim - 1, ahead]
                _prefetch_corners(address, row_bytes, node, d0, d1, d2, row_bytes * last + row_bytes - 1, ndim)
                if has_mask:
                    _prefetch_corners(mask_address, 1, node, d0, d1, d2, last, ndim)
        r = (start + j) * channels
        base = bases[j]
        if base < 0 or (nearest and has_mask and not mask[base]):
            for c in range(channels):
                o[r + c] = math.nan
            continue
        if nearest:
            # (an unrolled copy for 3 channels put float32 3 % ahead of float64 here, but slowed
            # float64 by 3-4 %, as did any extra branch in this loop: measured, not kept)
            for c in range(channels):
                o[_u(r + c)] = v[_u(base * channels + c)]
            continue
        cw[0] = 1.0
        ci[0] = base
        for d in range(ndim):
            half, t, step = 1 << d, tt[d, j], delta[d, j]
            for k in range(half):
                cw[k + half] = cw[k] * t
                ci[k + half] = ci[k] + step
                cw[k] *= 1.0 - t
        for c in range(channels):
            o[r + c] = 0.0
        wsum = 0.0
        for corner in range(1 << ndim):
            w, node = cw[corner], ci[corner]
            if w == 0.0 or (has_mask and not mask[node]):
                continue
            wsum += w
            for c in range(channels):
                o[_u(r + c)] += w * v[_u(node * channels + c)]
        if has_mask:
            for c in range(channels):
                o[r + c] = o[r + c] / wsum if wsum > 0.0 else math.nan


@njit(inline="always", **JIT)
def _axis_major(flat_coords, start, n_rows, xs):
    """xs[d, j] = coordinate d of row start + j (rows of D = xs.shape[0] values in flat_coords).

    Written out for D = 3 and 4, so that the loop vectorizes (with shuffles)."""
    ndim = xs.shape[0]
    if ndim == 3:
        x0, x1, x2 = xs[0], xs[1], xs[2]
        for j in range(n_rows):
            r = 3 * (start + j)
            x0[j], x1[j], x2[j] = flat_coords[_u(r)], flat_coords[_u(r + 1)], flat_coords[_u(r + 2)]
    elif ndim == 4:
        x0, x1, x2, x3 = xs[0], xs[1], xs[2], xs[3]
        for j in range(n_rows):
            r = 4 * (start + j)
            x0[j], x1[j] = flat_coords[_u(r)], flat_coords[_u(r + 1)]
            x2[j], x3[j] = flat_coords[_u(r + 2)], flat_coords[_u(r + 3)]
    else:
        for d in range(ndim):
            x_d = xs[d]
            for j in range(n_rows):
                x_d[j] = flat_coords[_u((start + j) * ndim + d)]


@njit(parallel=True, fastmath={"contract"}, **JIT)
def _kernel(coords, values, mask, has_mask, lo, inv_step, size, period, uniform, nodes, offset, stride, nearest,
            random_order, out):
    """Interpolate the rows of coords (M, D) into out (M, C) (module docstring rules).

    The blocks are shared among at most :data:`CHUNKS` chunks, each with its own scratch: a
    block is copied axis-major, located axis by axis, then blended.
    """
    m_rows, ndim = coords.shape
    flat_coords = coords.reshape(-1)
    n_blocks = (m_rows + BLOCK - 1) // BLOCK
    n_chunks = min(n_blocks, CHUNKS)
    for chunk in prange(n_chunks):
        bases = np.empty(BLOCK, dtype=np.int64)
        delta = np.empty((ndim, BLOCK), dtype=np.int64)
        tt = np.empty((ndim, BLOCK), dtype=np.float64)
        tw = np.empty((2, ndim), dtype=values.dtype)
        xs = np.empty((ndim, BLOCK), dtype=np.float64)
        cw = np.empty(1 << ndim, dtype=np.float64)
        ci = np.empty(1 << ndim, dtype=np.int64)
        for blk in range(chunk * n_blocks // n_chunks, (chunk + 1) * n_blocks // n_chunks):
            start = blk * BLOCK
            n_rows = min(BLOCK, m_rows - start)
            _axis_major(flat_coords, start, n_rows, xs)
            _locate_block(xs, n_rows, lo, inv_step, size, period, uniform, nodes, offset, stride, nearest,
                          bases, delta, tt)
            _blend_block(start, n_rows, values, mask, has_mask, nearest, random_order, bases, delta, tt, tw, cw, ci,
                         out)


#: The same kernel compiled without the parallel machinery, for runs on one numba thread
#: (about a third faster there); a renamed copy of its source, so it has its own cache file.
_kernel_serial = njit(fastmath={"contract"}, **JIT)(variant(_kernel.py_func, "_kernel_serial"))
