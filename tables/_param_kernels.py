"""Fused direction -> grid-coordinate kernels for the half/difference layouts.

:meth:`tables.param.Parameterization.coords` maps pairs to physical angles, then each axis
through its warp, in NumPy passes with temporaries.  For the isotropic half/difference
layouts with their standard warps (``halfdiff3``, ``halfdiff3u``: θh square-root warped, θd
and φd not), :func:`halfdiff3_coords` does it in one kernel: the same values as the NumPy
path to the last bit (the same operations in the same order).

Rows are handled in blocks of :data:`BLOCK`: copied to one array per component (the
(M, 3) rows are strided, and LLVM does not vectorize strided loads), mapped in a loop that
vectorizes (:func:`sim.geometry.half_diff_angles` is branch- and libm-free), then
interleaved back into the (M, 3) output.  Measured on one thread: 12 Mq/s for the same
loop on the strided rows, 27 Mq/s on the copies (a loaded 2-core machine; bench_tables.py
has the figures).
"""

from __future__ import annotations

import math

import numpy as np

from sim.geometry import half_diff_angles
from sim.numerics import JIT, njit, prange, variant

HALF_PI = 0.5 * math.pi
#: Rows per block (the scratch, 9 x BLOCK float64, stays in L1).
BLOCK = 256
#: Most blocks of rows processed in parallel, each with its own scratch.
CHUNKS = 64


@njit(inline="always", **JIT)
def _load_block(wi, wo, start, n_rows, comp):
    """comp[k, j] = component k of row start + j of (wi | wo), k = 0..5."""
    for j in range(n_rows):
        r = start + j
        comp[0, j], comp[1, j], comp[2, j] = wi[r, 0], wi[r, 1], wi[r, 2]
        comp[3, j], comp[4, j], comp[5, j] = wo[r, 0], wo[r, 1], wo[r, 2]


@njit(inline="always", **JIT)
def _map_block(comp, n_rows, fold_phi_d, res):
    """res[:, j] = (u_h, θd, φd) of the pair in comp[:, j]; the loop vectorizes."""
    ix, iy, iz, ox, oy, oz = comp[0], comp[1], comp[2], comp[3], comp[4], comp[5]
    u_h, theta_d, phi_d = res[0], res[1], res[2]
    for j in range(n_rows):
        th, _, td, pd = half_diff_angles(ix[j], iy[j], iz[j], ox[j], oy[j], oz[j], False)
        pd = pd - math.pi if (fold_phi_d and pd >= math.pi) else pd
        u_h[j] = math.sqrt(max(th, 0.0) / HALF_PI)
        theta_d[j] = td
        phi_d[j] = pd


@njit(parallel=True, **JIT)
def halfdiff3_coords(wi, wo, fold_phi_d, out):
    """Grid coordinates (u_h, θd, φd) of pairs ``(M, 3), (M, 3)`` into ``out`` (M, 3).

    u_h = sqrt(θh / (π/2)); φd in [0, π) when ``fold_phi_d`` (reciprocity), else [0, 2π).
    """
    m_rows = wi.shape[0]
    n_blocks = (m_rows + BLOCK - 1) // BLOCK
    n_chunks = min(n_blocks, CHUNKS)
    for chunk in prange(n_chunks):
        comp = np.empty((6, BLOCK))
        res = np.empty((3, BLOCK))
        for blk in range(chunk * n_blocks // n_chunks, (chunk + 1) * n_blocks // n_chunks):
            start = blk * BLOCK
            n_rows = min(BLOCK, m_rows - start)
            _load_block(wi, wo, start, n_rows, comp)
            _map_block(comp, n_rows, fold_phi_d, res)
            for j in range(n_rows):
                out[start + j, 0], out[start + j, 1], out[start + j, 2] = res[0, j], res[1, j], res[2, j]


#: The same kernel without the parallel machinery, for one numba thread (its own cache file).
halfdiff3_coords_serial = njit(**JIT)(variant(halfdiff3_coords.py_func, "halfdiff3_coords_serial"))
