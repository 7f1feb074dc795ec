"""Low-rank codec: truncated SVD of the log table in half/difference coordinates.

The table is unfolded into a matrix whose rows are the leading ``split`` axes and whose
columns are the remaining axes times the channels (for ``halfdiff3`` with split 2: rows
(θh, θd), columns (φd, C)), mapped by ℓ = ln(f c + ε_c) with c = cosθi cosθo (the
cosine weighting of Nielsen et al. 2015; ``mapping="log"`` drops it) and ε_c = ``eps``
times the median positive f c of channel c (robust to a few huge grazing values), and
truncated to rank r:

    ℓ(x, y) ≈ Σ_k g_k(x) h_k(y)      (Kautz & McCool 1999, Eq. 4; Lawrence et al. 2004,
                                       Sec. 4, who factor in the same half/diff variables)

A query interpolates each factor on its own axes (g_k multilinearly on the row axes, h_k on
the column axes) and sums the products, so evaluation never rebuilds the table; the product
of multilinear factors is exactly the multilinear interpolation of the rank-r log table.

Claimed bound (Eckart-Young): the RMS log error over the N valid above-horizon nodes is at
most sqrt(Σ_{k>r} σ_k² / N), plus the float32 storage error of the factors.  Masked and
below-horizon nodes are filled from their nearest valid node before factoring and decode
to 0 below the horizon.

References
----------
J. Kautz, M. McCool, "Interactive Rendering with Arbitrary BRDFs using Separable
Approximations", EGWR 1999.  J. Lawrence, S. Rusinkiewicz, R. Ramamoorthi, "Efficient BRDF
Importance Sampling Using a Factored Representation", SIGGRAPH 2004.
"""

from __future__ import annotations

import math
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from tables.codecs.base import (
    EncodedTable, above_horizon, channel_scale, dense_values, fill_invalid, node_directions, read_array, read_mask,
    table_like, write_array, write_mask,
)
from tables.codecs.errors import CodecError
from tables.codecs.threads import single_threaded
from tables.interpolate import interpolate_flat, pack_axes
from tables.precision import DEFAULT_DTYPE, kept_dtype
from tables.table import Table

FLOAT32_EPS = 2.0 ** -24
#: Relative rounding of the discarded energy computed through the Gram matrix (a margin).
GRAM_ROUNDING = 1e-12


class LowRankTable(EncodedTable):
    """Rank-r factors of the log table: ``row_factors`` (rows..., r), ``col_factors`` (cols..., r, C)."""

    codec = "lowrank"
    _node_cos: NDArray[np.float64] | None = None  #: c at the nodes, filled (built on first use)

    def _write(self, group: h5py.Group) -> None:
        write_array(group, "row_factors", self._g)
        write_array(group, "col_factors", self._h)
        write_array(group, "eps", self._eps)
        write_mask(group, self._mask)

    def _read(self, group: h5py.Group) -> None:
        self._g = read_array(group, "row_factors")
        self._h = read_array(group, "col_factors")
        self._eps = np.asarray(read_array(group, "eps"), dtype=np.float64)
        self._mask = read_mask(group)

    @property
    def split(self) -> int:
        return int(self.params["split"])

    @property
    def rank(self) -> int:
        return int(self._g.shape[-1])

    def log_bound(self) -> float:
        """Claimed bound on the RMS of |ℓ̂ - ℓ| over valid above-horizon nodes (nats)."""
        return float(self.params["rms_log_bound"])

    def _factor_grids(self):
        axes = self.param.axes
        return pack_axes(tuple(axes[: self.split])), pack_axes(tuple(axes[self.split:]))

    def log_values(self, coords: NDArray) -> NDArray[np.float64]:
        """ℓ̂ at grid coordinates ``(M, D) -> (M, C)``, factor by factor."""
        rows_grid, cols_grid = self._factor_grids()
        r, c = self.rank, self.channels
        # the factors are read in their stored precision (float32): the kernels take it as it is
        g = interpolate_flat(rows_grid, _as_kernel_values(self._g.reshape(-1, r)), None,
                             np.ascontiguousarray(coords[:, : self.split]), self.method if self.method != "cubic"
                             else "linear")
        h = interpolate_flat(cols_grid, _as_kernel_values(self._h.reshape(-1, r * c)), None,
                             np.ascontiguousarray(coords[:, self.split:]), self.method if self.method != "cubic"
                             else "linear")
        return np.einsum("mk,mkc->mc", g, h.reshape(-1, r, c))

    @property
    def mapping(self) -> str:
        return str(self.params.get("mapping", "log"))

    @property
    def c_floor(self) -> float:
        return float(self.params.get("c_floor", 0.0))

    def forward(self, values: NDArray, cos: NDArray) -> NDArray[np.float64]:
        """The codec's mapping ℓ of values ``(M, C)`` with c = cosθi cosθo ``(M, 1)``."""
        return _forward(values, _floored(cos, self.c_floor), self._eps, self.mapping)

    def _inverse(self, log_v: NDArray, cos: NDArray) -> NDArray[np.float64]:
        cos = _floored(cos, self.c_floor)
        w = np.maximum(np.exp(log_v) - self._eps, 0.0)
        if self.mapping == "cos-log":
            w = np.where(cos > 0.0, w / np.where(cos > 0.0, cos, 1.0), 0.0)
        return w

    def node_cosines(self, coords: NDArray) -> NDArray[np.float64]:
        """c at grid coordinates ``(M, D) -> (M, 1)``, interpolated from the nodes as ℓ̂ is.

        ℓ̂ interpolates ln(f c + ε) between nodes, so it carries the nodes' c; dividing it by
        the query's own c (which tends to 0 at grazing angles while the nodes' stays at the
        outermost cell centre) would multiply f by c_node / c_query: 20x at θi = 89.9° on a
        24-node θd axis, a tenfold albedo.  Below-horizon and masked nodes take the c of
        their nearest kept node, as their ℓ does (:func:`fill_invalid`).
        """
        if self._node_cos is None:
            wi, wo = node_directions(self.param)
            cos = _floored(_cosines(wi, wo), self.c_floor).reshape(self.param.shape + (1,))
            self._node_cos = np.ascontiguousarray(
                fill_invalid(cos, self._mask & above_horizon(self.param)).reshape(-1, 1), dtype=np.float64)
        return interpolate_flat(pack_axes(self.param.axes), self._node_cos, None, np.ascontiguousarray(coords),
                                "linear")

    def lookup_rows(self, coords: NDArray) -> NDArray[np.float64]:
        cos = self.node_cosines(coords) if self.mapping == "cos-log" else np.ones((coords.shape[0], 1))
        return self._inverse(self.log_values(coords), cos)

    def log_table(self) -> NDArray[np.float64]:
        """ℓ̂ at every node, ``param.shape + (C,)``."""
        r = self.rank
        g = self._g.reshape(-1, r).astype(np.float64)
        h = self._h.reshape(-1, r, self.channels).astype(np.float64)
        return np.einsum("ak,bkc->abc", g, h).reshape(self.param.shape + (self.channels,))

    def decode(self, dtype: Any = DEFAULT_DTYPE) -> Table:
        wi, wo = node_directions(self.param)
        cos = _cosines(wi, wo).reshape(self.param.shape + (1,))
        values = self._inverse(self.log_table(), cos)
        values[~(self._mask & above_horizon(self.param))] = 0.0
        return table_like(self.param, values, self._mask.copy(), self.method, f"lowrank-{self.rank}", dtype)


def _as_kernel_values(a: NDArray) -> NDArray[np.floating]:
    """``a`` as C-contiguous float32 or float64 (its own precision when it is one of them)."""
    return np.ascontiguousarray(a, dtype=kept_dtype(a.dtype))


def _cosines(wi: NDArray, wo: NDArray) -> NDArray[np.float64]:
    """c = max(cosθi, 0) max(cosθo, 0) as a column ``(M, 1)``."""
    return (np.clip(wi[..., 2], 0.0, None) * np.clip(wo[..., 2], 0.0, None))[..., None]


def _floored(cos: NDArray, floor: float) -> NDArray[np.float64]:
    """c raised to at least ``floor`` where positive (0 stays 0: below the horizon)."""
    return np.where(cos > 0.0, np.maximum(cos, floor), 0.0) if floor > 0.0 else cos


def _forward(values: NDArray, cos: NDArray, e: NDArray, mapping: str) -> NDArray[np.float64]:
    w = np.maximum(values, 0.0) * (cos if mapping == "cos-log" else 1.0)
    return np.log(w + e)


def _log_matrix(table: Table, split: int, eps: float, mapping: str, c_floor: float):
    values, mask = dense_values(table)
    keep = mask & above_horizon(table.param)
    if not keep.any():
        raise CodecError("the table has no valid above-horizon cell to factor")
    wi, wo = node_directions(table.param)
    cos = _floored(_cosines(wi, wo), c_floor).reshape(table.param.shape + (1,))
    weighted = np.maximum(values, 0.0) * (cos if mapping == "cos-log" else 1.0)
    e = eps * channel_scale(weighted, keep)
    # masked and below-horizon nodes (c = 0) take the ℓ of their nearest kept node
    log_t = fill_invalid(_forward(values, cos, e, mapping), keep)
    rows = int(np.prod(table.param.shape[:split]))
    return log_t.reshape(rows, -1), e, mask, keep


def truncated_svd(mat: NDArray) -> tuple[NDArray, NDArray, NDArray, float]:
    """SVD of an (m, n) matrix through the Gram matrix of its smaller side.

    Returns ``u (m, q), s (q,), vt (q, n), ‖mat‖_F²`` with q = min(m, n), singular values in
    decreasing order.  Squaring costs precision only in components with σ_k/σ_1 < 1e-8,
    far below any rank kept here, and is several times faster than a full SVD of a tall
    matrix (an 8100 x 540 table: one 540 x 540 eigenproblem).
    """
    tall = mat.shape[0] >= mat.shape[1]
    a = mat if tall else mat.T
    lam, v = np.linalg.eigh(a.T @ a)
    order = np.argsort(lam)[::-1]
    s = np.sqrt(np.maximum(lam[order], 0.0))
    v = v[:, order]
    u = (a @ v) / np.where(s > 0.0, s, 1.0)
    energy = float(np.sum(a * a))
    return (u, s, v.T, energy) if tall else (v, s, u.T, energy)


def encode_lowrank(table: Table, rank: int | None = None, tol: float | None = None, split: int = 2,
                   eps: float = 1e-2, mapping: str = "cos-log", c_floor: float = 0.0) -> LowRankTable:
    """Factor ``table`` to rank ``rank`` (or the smallest rank whose bound is <= ``tol`` nats).

    Parameters
    ----------
    table : Table
    rank : int, optional
        Number of factor pairs kept (default 8 when ``tol`` is not given either).
    tol : float, optional
        Target RMS log error (nats) used to choose the rank.
    split : int
        Number of leading axes in the row factor, 1 <= split < D.
    eps : float
        Offset of the log mapping relative to the channel's median positive value (default 1e-2).
    mapping : {"cos-log", "log"}
        ℓ = ln(f c + ε) with c = cosθi cosθo (default; the cosine weighting of Nielsen et
        al. 2015, Eq. 4, which keeps the huge grazing values of measured data from taking
        the rank budget), or ℓ = ln(f + ε).
    c_floor : float
        ``cos-log`` only: c is raised to at least this.  Decoding divides by c, which
        amplifies the log error by ε/c at grazing angles (θ > 80°, outside the metrics); a
        floor of 1e-3 keeps grazing albedos near the source's at some cost in the
        cosine-weighted error of measured data (0.035 -> 0.086 on a felt at rank 12).
    """
    ndim = table.param.ndim
    if not 1 <= split < ndim:
        raise CodecError(f"split must lie in [1, {ndim - 1}]; got {split!r}")
    if not 0.0 < eps < 1.0:
        raise CodecError(f"eps must lie in (0, 1); got {eps!r}")
    if mapping not in ("cos-log", "log"):
        raise CodecError(f"mapping must be 'cos-log' or 'log'; got {mapping!r}")
    if not 0.0 <= c_floor <= 1.0:
        raise CodecError(f"c_floor must lie in [0, 1]; got {c_floor!r}")
    mat, e, mask, keep = _log_matrix(table, split, eps, mapping, float(c_floor))
    with single_threaded():
        u, s, vt, energy = truncated_svd(mat)
    n_keep = int(keep.sum())
    # tail[k]: RMS bound at rank k, from the discarded energy plus the Gram route's rounding.
    discarded = np.maximum(energy - np.concatenate([[0.0], np.cumsum(s ** 2)]), 0.0)
    tail = np.sqrt((discarded + GRAM_ROUNDING * energy) / n_keep)
    if rank is None:
        ok = np.nonzero(tail <= tol)[0] if tol is not None else np.array([8])
        rank = max(int(ok[0]), 1) if ok.size else s.size
    if not 1 <= rank <= s.size:
        raise CodecError(f"rank must lie in [1, {s.size}]; got {rank!r}")
    root = np.sqrt(s[:rank])
    g = (u[:, :rank] * root).astype(np.float32)
    h = (vt[:rank].T * root).astype(np.float32)
    shape = table.param.shape
    row_norm = float(np.sqrt((g.astype(np.float64) ** 2).sum(axis=1)).max())
    col_norm = float(np.sqrt((h.astype(np.float64) ** 2).sum(axis=1)).max())
    bound = float(tail[rank]) + 3.0 * FLOAT32_EPS * row_norm * col_norm * math.sqrt(rank)
    params = {"rank": int(rank), "split": int(split), "eps": float(eps), "mapping": mapping, "c_floor": float(c_floor),
              "rms_log_bound": bound}
    enc = LowRankTable(table.param, table.channels, table.method, params)
    enc._g = g.reshape(shape[:split] + (rank,))
    enc._h = h.reshape(shape[split:] + (table.channels, rank)).swapaxes(-1, -2).copy()
    enc._eps, enc._mask = e, mask
    return enc
