"""The numba kernel of :class:`tables.refined.RefinedTable`: descend the cell tree, then
interpolate multilinearly from the leaf's 2^d corners.

A cell ``c`` split along the axes of the bit mask ``split[c]`` (bit ``d − 1 − k`` for axis
``k``) has 2^s children ``child[c] + j``, j = 0 … 2^s − 1, whose bits (one per split axis,
the first axis most significant) say upper or lower half; a leaf has ``child[c] = −1``.
Its corners are ``corners[c, j]``, j = 0 … 2^d − 1, bit ``d − 1 − k`` of ``j`` the upper
corner along axis ``k``.  The roots are cells 0 … R − 1, a regular grid in C order.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, error_model="numpy", parallel=True)
def refined_eval(u, base, child, split, corners, values, out):  # pragma: no cover - compiled
    """Interpolate ``values`` at ``u`` (Q, d) in base-cell units; writes ``out`` (Q, C).

    ``u[:, k]`` lies in [0, base[k]] (the caller clamps or wraps it); ``u`` is overwritten
    with the local position inside the leaf cell (a work array the caller owns).
    """
    q, d = u.shape
    n_corner = 1 << d
    n_channel = values.shape[1]
    for i in prange(q):
        cell = 0
        for k in range(d):
            r = int(np.floor(u[i, k]))
            if r > base[k] - 1:
                r = base[k] - 1
            if r < 0:
                r = 0
            u[i, k] = u[i, k] - r
            cell = cell * base[k] + r
        while child[cell] >= 0:
            mask = split[cell]
            j = 0
            for k in range(d):
                if (mask >> (d - 1 - k)) & 1:
                    t = 2.0 * u[i, k]
                    bit = 0
                    if t >= 1.0:
                        bit = 1
                        t -= 1.0
                    u[i, k] = t
                    j = 2 * j + bit
            cell = child[cell] + j
        for ch in range(n_channel):
            out[i, ch] = 0.0
        for j in range(n_corner):
            w = 1.0
            for k in range(d):
                if (j >> (d - 1 - k)) & 1:
                    w *= u[i, k]
                else:
                    w *= 1.0 - u[i, k]
            node = corners[cell, j]
            for ch in range(n_channel):
                out[i, ch] += w * values[node, ch]


__all__ = ["refined_eval"]
