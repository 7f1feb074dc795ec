"""Compiled kernels that put queries in cell order and their results back in query order.

Used by :func:`tables.interpolate.query_order`: on a table larger than the caches, queries
visited bucket by bucket of table cells turn most corner fetches into cache hits.
"""

from __future__ import annotations

import math

import numpy as np

from sim.numerics import JIT, njit, prange


@njit(parallel=True, **JIT)
def cell_keys(coords, lo, inv_step, size, period, stride, shift, keys):
    """keys[r] ≈ (base cell of row r) >> shift, from the uniform-step estimate of each index.

    Only used to order the queries, so an approximate cell (non-uniform axes, NaN) is fine.
    """
    m_rows, ndim = coords.shape
    for r in prange(m_rows):
        base = 0
        for d in range(ndim):
            u = (coords[r, d] - lo[d]) * inv_step[d]
            if period[d] > 0.0 and not (0.0 <= u < period[d] * inv_step[d]):  # wrap only when needed
                n_eff = period[d] * inv_step[d]
                u -= n_eff * math.floor(u / n_eff)
            i = int(min(max(u, 0.0), size[d] - 1.0)) if u == u else 0
            base += i * stride[d]
        keys[r] = base >> shift


@njit(**JIT)
def counting_order(keys, n_keys, coords, position, sorted_coords):
    """Stable counting sort by key (O(M + n_keys)): row r is visited ``position[r]``-th and
    ``sorted_coords[position[r]] = coords[r]`` (rows, not axis-major: one write stream per key
    instead of D, measured twice as fast)."""
    start = np.zeros(n_keys + 1, dtype=np.int64)
    for r in range(keys.shape[0]):
        start[keys[r] + 1] += 1
    for k in range(n_keys):
        start[k + 1] += start[k]
    for r in range(keys.shape[0]):
        k = keys[r]
        j = start[k]
        position[r] = j
        for d in range(coords.shape[1]):
            sorted_coords[j, d] = coords[r, d]
        start[k] = j + 1


@njit(parallel=True, **JIT)
def unpermute(visited, position, out):
    """out[r] = visited[position[r]]: results back from visiting order to query order.

    Reads at random and writes in order, which overlaps far better than writing each result
    to its row during the blend (measured: 8 ns against 26 ns a query on a 33 MiB table)."""
    channels = out.shape[1]
    for r in prange(out.shape[0]):
        j = position[r]
        for c in range(channels):
            out[r, c] = visited[j, c]
