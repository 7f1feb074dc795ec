"""A :class:`~tables.warped.WarpedTable` from readings at part of its nodes, the rest filled in the warped domain.

An instrument cannot take every node of a warped grid: a node whose detector direction lies
in the arms' blind cone around the light, or beyond the grazing limit, is skipped.  What the
table stores at a node, f_r cos θo / (D(h) / (4 σ(wi))) (Dupuy & Jakob 2018, Sec. 6), varies
slowly over the unit square, since the warp has divided out the lobe (for a microfacet
sample it is F G2 4σ(wi)/cos θi-like, nearly constant across the lobe).  So a skipped node
is filled in the square where it was planned: as the discrete harmonic interpolant of its
slice, the solution of Δv = 0 (5-point Laplacian) over the skipped nodes with the measured
nodes and the nodes below the horizon (which store 0, as f_r does there) as boundary
values.  A slice with no measured node at all (an incidence beyond the grazing limit) takes
the values of the nearest measured slice in θi.  Filled nodes are marked ``filled``;
measured ones ``valid``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike, NDArray

from tables.errors import GridError
from tables.warped import WarpedTable, WarpGrid

__all__ = ["harmonic_fill", "from_partial_readings"]


def harmonic_fill(values: NDArray, known: NDArray) -> NDArray[np.float64]:
    """Fill the unknown nodes of grids ``values`` (..., C, n, m) harmonically from ``known`` (..., n, m).

    Each (leading index, channel) grid is solved separately: unknown node values v satisfy
    4-neighbour averages (neighbours outside the grid are left out), the known values held.
    Grids with no known node are returned unchanged.
    """
    v = np.array(values, dtype=np.float64)
    n, m = v.shape[-2:]
    lead = v.shape[:-3]
    flat_v = v.reshape((-1,) + v.shape[-3:])
    flat_k = np.broadcast_to(known, lead + (n, m)).reshape(-1, n, m)
    idx = np.arange(n * m).reshape(n, m)
    for s in range(flat_v.shape[0]):
        unknown = ~flat_k[s]
        if not unknown.any() or unknown.all():
            continue
        pos = -np.ones(n * m, np.intp)
        u_nodes = idx[unknown]
        pos[u_nodes] = np.arange(u_nodes.size)
        rows, cols, diag = [], [], np.zeros(u_nodes.size)
        rhs = np.zeros((u_nodes.size, flat_v.shape[1]))
        grid = flat_v[s].reshape(flat_v.shape[1], -1)
        for dy, dx in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            y, x = np.divmod(u_nodes, m)
            y2, x2 = y + dy, x + dx
            inside = (y2 >= 0) & (y2 < n) & (x2 >= 0) & (x2 < m)
            k = np.flatnonzero(inside)
            nb = y2[k] * m + x2[k]
            diag[k] += 1.0
            free = pos[nb] >= 0
            rows.append(k[free])
            cols.append(pos[nb[free]])
            rhs[k[~free]] += grid[:, nb[~free]].T
        a = sp.csr_matrix((-np.ones(sum(r.size for r in rows)), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(u_nodes.size,) * 2) + sp.diags(diag)
        sol = spla.spsolve(a.tocsc(), rhs)
        grid[:, u_nodes] = np.asarray(sol).reshape(u_nodes.size, -1).T
    return flat_v.reshape(v.shape)


def from_partial_readings(grid: WarpGrid, f_r: ArrayLike, measured: ArrayLike, **kw: Any) -> WarpedTable:
    """A :class:`WarpedTable` from f_r (1/sr) at the ``measured`` nodes; the others filled.

    Parameters
    ----------
    grid : WarpGrid
    f_r : array_like, shape (P, T, n, n, C)
        Readings at the nodes of :meth:`WarpGrid.nodes`; ignored where not ``measured``.
    measured : array_like of bool, shape (P, T, n, n)
        Nodes with a reading (finite).  Nodes below the horizon are never measured (0).
    **kw
        Passed to :class:`WarpedTable` (``wavelengths_nm``, ``description``, ``provenance``).

    Raises
    ------
    GridError
        Shapes disagree, a measured reading is not finite, or no node at all was measured.
    """
    _, wo, factor = grid.nodes()
    f = np.asarray(f_r, dtype=np.float64)
    got = np.asarray(measured, dtype=bool)
    if f.shape[:-1] != factor.shape or got.shape != factor.shape:
        raise GridError(f"readings must have shape {factor.shape} + (C,) and measured {factor.shape}; "
                        f"got {f.shape} and {got.shape}")
    up = wo[..., 2] > 0.0
    got = got & up
    if not got.any():
        raise GridError("no node of the warped grid was measured; nothing to fill from")
    if not np.all(np.isfinite(f[got])):
        raise GridError("a measured reading is not finite")
    stored = WarpedTable.from_readings(grid, np.where(got[..., None], f, 0.0), valid=got).values
    known = got | ~up  # below the horizon: 0, a boundary value
    out = harmonic_fill(stored, known)
    has = got.reshape(-1, got.shape[-2] * got.shape[-1]).any(axis=1).reshape(got.shape[:2])
    if not has.any(axis=1).all():
        raise GridError(f"incident azimuths {grid.phi_i[~has.any(axis=1)]} rad have no measured slice")
    theta = grid.theta_i
    for p in range(got.shape[0]):
        donors = np.flatnonzero(has[p])
        for t in np.flatnonzero(~has[p]):
            src = donors[np.argmin(np.abs(theta[donors] - theta[t]))]
            out[p, t] = np.where(up[p, t][None], out[p, src], 0.0)
    return WarpedTable(grid, out, valid=got, filled=up & ~got, **kw)
