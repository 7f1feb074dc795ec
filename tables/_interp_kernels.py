"""Compiled kernels of :mod:`tables.interpolate` (numba, ``JIT`` options of :mod:`sim.numerics`).

Per query: locate the bracketing nodes on every axis (:func:`_axis`), then blend the 2^D
corners (unrolled for D = 3 and 4 without a mask, by weight doubling otherwise).  Queries
run in blocks of :data:`BLOCK`: locate all rows of the block axis by axis, gather, then
scatter the results to their rows, so that a block's scratch stays in L1.
"""

from __future__ import annotations

import math

import numpy as np

from sim.numerics import JIT, njit, prange

#: Queries per block of the parallel kernel (scratch stays in L1).
BLOCK = 256


@njit(inline="always", **JIT)
def _axis(x, lo, inv_step, n, period, uniform, nodes, o):
    """(i0, i1, t) of grid coordinate x on the axis whose nodes are nodes[o:o+n].

    i0, i1 bracket x (i1 = 0 across the seam of a periodic axis) and t is the weight of i1;
    t = NaN for a NaN x, or an infinite x on a periodic axis.
    """
    if uniform and period == 0.0:  # fast path: interior of a uniform clamped axis
        u = (x - lo) * inv_step
        if u > 0.0 and u < n - 1.0:
            i = int(u)
            if x < nodes[o + i] and i > 0:
                i -= 1
            elif x >= nodes[o + i + 1] and i < n - 2:
                i += 1
            return i, i + 1, min(max((x - nodes[o + i]) * inv_step, 0.0), 1.0)
    if not (x == x) or (period > 0.0 and not math.isfinite(x)):
        return 0, 0, math.nan
    if n == 1:
        return 0, 0, 0.0
    if period > 0.0:
        x = lo + (x - lo) - period * math.floor((x - lo) / period)
        last = nodes[o + n - 1]
        if x >= last:
            return n - 1, 0, min(max((x - last) / (lo + period - last), 0.0), 1.0)
    elif x <= lo:
        return 0, 1, 0.0
    elif x >= nodes[o + n - 1]:
        return n - 2, n - 1, 1.0
    if uniform:
        i = min(max(int((x - lo) * inv_step), 0), n - 2)
        if x < nodes[o + i] and i > 0:  # rounding put x one cell too high
            i -= 1
        elif x >= nodes[o + i + 1] and i < n - 2:  # ... or one too low
            i += 1
        return i, i + 1, min(max((x - nodes[o + i]) * inv_step, 0.0), 1.0)
    a, b = 0, n - 1
    while b - a > 1:
        m = (a + b) >> 1
        if nodes[o + m] <= x:
            a = m
        else:
            b = m
    return a, a + 1, (x - nodes[o + a]) / (nodes[o + a + 1] - nodes[o + a])


@njit(**JIT)
def _locate_many(nodes, lo, inv_step, uniform, period, xs, i0, i1, t):
    """:func:`_axis` over a 1-D array xs, writing i0, i1, t (each shaped like xs)."""
    n = nodes.shape[0]
    for r in range(xs.shape[0]):
        i0[r], i1[r], t[r] = _axis(xs[r], lo, inv_step, n, period, uniform, nodes, 0)




@njit(inline="always", **JIT)
def _locate_block(coords, rows, n_rows, lo, inv_step, size, period, uniform, nodes, offset, stride, nearest,
                  bases, delta, tt):
    """For rows[:n_rows]: base cell (-1 if a coordinate is NaN), per-axis upper-neighbour
    offsets delta[d, j] and weights tt[d, j].  Axis-major, so each axis' constants stay in
    registers."""
    for j in range(n_rows):
        bases[j] = 0
    for d in range(coords.shape[1]):
        l, s, n, per, uni, o, st = lo[d], inv_step[d], size[d], period[d], uniform[d], offset[d], stride[d]
        for j in range(n_rows):
            a, b, t = _axis(coords[rows[j], d], l, s, n, per, uni, nodes, o)
            if not (t == t):
                bases[j] = -(1 << 62)
                t = 0.0
            if nearest:
                if t > 0.5:
                    a = b
                t = 0.0
            bases[j] += a * st
            delta[d, j] = (b - a) * st
            tt[d, j] = t


@njit(parallel=True, **JIT)
def _cell_keys(coords, lo, inv_step, size, period, stride, shift, keys):
    """keys[r] ≈ (base cell of row r) >> shift, from the uniform-step estimate of each index.

    Only used to order the queries, so an approximate cell (non-uniform axes, NaN) is fine.
    """
    m_rows, ndim = coords.shape
    for r in prange(m_rows):
        base = 0
        for d in range(ndim):
            u = (coords[r, d] - lo[d]) * inv_step[d]
            if period[d] > 0.0:
                n_eff = period[d] * inv_step[d]
                u -= n_eff * math.floor(u / n_eff)
            i = int(min(max(u, 0.0), size[d] - 1.0)) if u == u else 0
            base += i * stride[d]
        keys[r] = base >> shift


@njit(**JIT)
def _counting_order(keys, n_keys, coords, order, sorted_coords):
    """Stable counting sort by key (O(M + n_keys)): ``order[j]`` is the row visited j-th and
    ``sorted_coords[j] = coords[order[j]]`` (scattered here, so the kernel reads sequentially)."""
    start = np.zeros(n_keys + 1, dtype=np.int64)
    for r in range(keys.shape[0]):
        start[keys[r] + 1] += 1
    for k in range(n_keys):
        start[k + 1] += start[k]
    for r in range(keys.shape[0]):
        k = keys[r]
        j = start[k]
        order[j] = r
        for d in range(coords.shape[1]):
            sorted_coords[j, d] = coords[r, d]
        start[k] = j + 1


@njit(inline="always", **JIT)
def _lerp3(v, b, d0, d1, d2, t0, t1, t2, res, j):
    """Trilinear blend of the 8 corners of cell b (unrolled fast path, no mask)."""
    for c in range(v.shape[1]):
        res[j, c] = _lerp3_value(v, b, d0, d1, d2, t0, t1, t2, c)


@njit(inline="always", **JIT)
def _lerp4(v, b, d0, d1, d2, d3, t0, t1, t2, t3, res, j):
    """Quadrilinear blend of the 16 corners of cell b (unrolled fast path, no mask)."""
    s0 = 1.0 - t0
    for c in range(v.shape[1]):
        lo = _lerp3_value(v, b, d1, d2, d3, t1, t2, t3, c)
        hi = _lerp3_value(v, b + d0, d1, d2, d3, t1, t2, t3, c)
        res[j, c] = s0 * lo + t0 * hi


@njit(inline="always", **JIT)
def _lerp3_value(v, b, d0, d1, d2, t0, t1, t2, c):
    """Channel c of the trilinear blend at cell b."""
    s1, s2 = 1.0 - t1, 1.0 - t2
    e00 = s2 * v[b, c] + t2 * v[b + d2, c]
    e01 = s2 * v[b + d1, c] + t2 * v[b + d1 + d2, c]
    e10 = s2 * v[b + d0, c] + t2 * v[b + d0 + d2, c]
    e11 = s2 * v[b + d0 + d1, c] + t2 * v[b + d0 + d1 + d2, c]
    return (1.0 - t0) * (s1 * e00 + t1 * e01) + t0 * (s1 * e10 + t1 * e11)


@njit(parallel=True, **JIT)
def _kernel(coords, order, use_order, values, mask, has_mask, lo, inv_step, size, period, uniform, nodes,
            offset, stride, nearest, out):
    """Interpolate rows of coords (M, D) into out (M, C) (module docstring rules).

    With ``use_order``, coords are already in visiting order (sorted by cell, so consecutive
    queries touch nearby memory) and row j's result goes to ``out[order[j]]``.  Each block
    first locates all its rows, then gathers their corners, then scatters the results.
    """
    m_rows, ndim = coords.shape
    channels = values.shape[1]
    n_corners = 1 << ndim
    n_blocks = (m_rows + BLOCK - 1) // BLOCK
    for blk in prange(n_blocks):
        start = blk * BLOCK
        stop = min(start + BLOCK, m_rows)
        rows = np.empty(BLOCK, dtype=np.int64)
        res = np.empty((BLOCK, channels), dtype=np.float64)
        cw = np.empty(n_corners, dtype=np.float64)
        ci = np.empty(n_corners, dtype=np.int64)
        bases = np.empty(BLOCK, dtype=np.int64)
        delta = np.empty((ndim, BLOCK), dtype=np.int64)
        tt = np.empty((ndim, BLOCK), dtype=np.float64)
        for j in range(stop - start):
            rows[j] = start + j
        _locate_block(coords, rows, stop - start, lo, inv_step, size, period, uniform, nodes, offset, stride,
                      nearest, bases, delta, tt)
        for j in range(stop - start):
            base = bases[j]
            if base < 0:
                for c in range(channels):
                    res[j, c] = math.nan
                continue
            if nearest:
                ok = (not has_mask) or mask[base]
                for c in range(channels):
                    res[j, c] = values[base, c] if ok else math.nan
                continue
            if not has_mask and ndim == 3:
                _lerp3(values, base, delta[0, j], delta[1, j], delta[2, j], tt[0, j], tt[1, j], tt[2, j], res, j)
                continue
            if not has_mask and ndim == 4:
                _lerp4(values, base, delta[0, j], delta[1, j], delta[2, j], delta[3, j],
                       tt[0, j], tt[1, j], tt[2, j], tt[3, j], res, j)
                continue
            for c in range(channels):
                res[j, c] = 0.0
            # corner weights and offsets by doubling: 2^D products instead of D·2^D
            cw[0] = 1.0
            ci[0] = base
            for d in range(ndim):
                half = 1 << d
                t = tt[d, j]
                step = delta[d, j]
                for k in range(half):
                    cw[k + half] = cw[k] * t
                    ci[k + half] = ci[k] + step
                    cw[k] *= 1.0 - t
            wsum = 0.0
            for corner in range(n_corners):
                w = cw[corner]
                idx = ci[corner]
                if w == 0.0 or (has_mask and not mask[idx]):
                    continue
                wsum += w
                for c in range(channels):
                    res[j, c] += w * values[idx, c]
            if has_mask:
                if wsum > 0.0:
                    for c in range(channels):
                        res[j, c] /= wsum
                else:
                    for c in range(channels):
                        res[j, c] = math.nan
        for j in range(stop - start):  # scatter back to the callers' row order
            r = order[start + j] if use_order else start + j
            for c in range(channels):
                out[r, c] = res[j, c]


#: The same kernel compiled without the parallel machinery, for runs on one numba thread
#: (about a third faster there).  Not cached: it shares ``_kernel``'s Python function, and
#: numba's cache index is keyed by that function, not by the compile options.
_kernel_serial = njit(**dict(JIT, cache=False))(_kernel.py_func)
