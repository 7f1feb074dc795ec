"""Scattered readings to a :class:`tables.Table`.

Rules, in order:

1. **Symmetrize.** With ``reciprocal=True`` every sample is also used with wi and wo swapped
   (Helmholtz reciprocity).  With ``isotropic=True`` distances ignore the azimuth of the half
   vector φh, so a sample supports every rotation of its configuration about the normal.
2. **Exact on the grid.** A sample whose grid coordinates lie within ``exact_tol`` node
   spacings of a node (on every axis) is assigned to that cell; several such samples are
   averaged with weights 1/σ².  These cells are exact.
3. **Elsewhere, kernel regression in half/difference space.** Each sample and each node is
   embedded as (θh, d) (isotropic) or (h, d) (anisotropic), where h is the half vector and d
   the difference vector of Rusinkiewicz (1998).  Chordal distances between unit vectors
   approximate angles, so the embedding is free of the φ seams and pole singularities.  A
   node takes the Nadaraya-Watson estimate with Gaussian kernel k = exp(-r²/2b²), cut off at
   3b, and weights w = k/σ² per channel (Nadaraya 1964; Watson 1964).  Its uncertainty is
   sqrt(Σ w² σ²)/Σ w.
4. **No support → masked.** A node with no sample within 3b, or with kernel mass Σk below
   ``min_support``, is masked; so is a node whose direction pair lies below the horizon.

The table stores float32 unless ``dtype=np.float64`` is asked for (:mod:`tables.precision`).

The default bandwidth b is the larger of the grid's finest angular spacing and twice the
median nearest-neighbour distance between the samples in the embedding.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from sim.geometry import half_vector, to_half_diff, spherical_to_cartesian
from tables.errors import GridError
from tables.param import Parameterization
from tables.precision import DEFAULT_DTYPE, value_dtype
from tables.samples import ScatteredSamples
from tables.store import FLAG_BLIND, FLAG_CALIBRATION, FLAG_DARK, FLAG_SATURATED
from tables.table import Table

#: Neighbours considered per node.
NEIGHBOURS = 48
#: Nodes processed per block (bounds memory to ~ block·NEIGHBOURS·C floats).
NODE_BLOCK = 1 << 15
EXCLUDE = FLAG_SATURATED | FLAG_BLIND | FLAG_DARK | FLAG_CALIBRATION


def embed(wi: NDArray, wo: NDArray, isotropic: bool) -> NDArray[np.float64]:
    """Half/difference embedding of direction pairs: (M,3),(M,3) -> (M,4) or (M,6).

    Isotropic: (θh, d_x, d_y, d_z); anisotropic: (h_x, h_y, h_z, d_x, d_y, d_z), with d the
    Rusinkiewicz difference vector expressed in the half-vector frame.
    """
    th, _, td, pd = to_half_diff(wi, wo)
    d = spherical_to_cartesian(td, pd)
    if isotropic:
        return np.column_stack([th, d])
    return np.column_stack([half_vector(wi, wo), d])


def samples_from_readings(rows: NDArray, channels_unc_floor: float = 1e-12, exclude: int = EXCLUDE,
                          pose: str = "actual") -> ScatteredSamples:
    """Scattered samples from log rows (:func:`tables.store.reading_dtype`).

    Uses the ``actual`` pose (θi, φi, θo, φo) by default and drops rows with any of the
    ``exclude`` flag bits (saturated, blind, dark, calibration).
    """
    keep = (rows["flags"] & exclude) == 0
    r = rows[keep]
    p = r[pose]
    unc = np.maximum(r["uncertainty"], channels_unc_floor)
    return ScatteredSamples.from_angles(p[:, 0], p[:, 1], p[:, 2], p[:, 3], r["value"], unc,
                                        metadata={"source": "campaign log", "rows": int(rows.shape[0])})


def _symmetrized(s: ScatteredSamples, reciprocal: bool):
    unc = s.uncertainty if s.uncertainty is not None else np.ones_like(s.values)
    if not reciprocal:
        return s.wi, s.wo, s.values, unc
    return (np.concatenate([s.wi, s.wo]), np.concatenate([s.wo, s.wi]),
            np.concatenate([s.values, s.values]), np.concatenate([unc, unc]))


def _exact_cells(param: Parameterization, wi, wo, tol: float):
    """Flat cell index of samples within tol spacings of a node on every axis (-1 otherwise)."""
    coords = param.coords(wi, wo)
    flat = np.zeros(coords.shape[0], dtype=np.int64)
    ok = np.ones(coords.shape[0], dtype=bool)
    for d, a in enumerate(param.axes):
        x = coords[:, d]
        spacing = np.min(np.diff(a.nodes)) if a.size > 1 else (a.period or 1.0)
        if a.period:
            x = a.nodes[0] + np.mod(x - a.nodes[0], a.period)
        i = np.clip(np.searchsorted(a.nodes, x), 0, a.size - 1)
        cand = np.stack([np.maximum(i - 1, 0), i, np.zeros_like(i)])
        dist = np.abs(a.nodes[cand] - x)
        if a.period:
            dist = np.minimum(dist, a.period - dist)
        best = np.argmin(dist, axis=0)
        ok &= dist[best, np.arange(x.size)] <= tol * spacing
        flat = flat * a.size + cand[best, np.arange(x.size)]
    return np.where(ok, flat, -1)


def _default_bandwidth(param: Parameterization, points: NDArray) -> float:
    steps = []
    for a in param.axes:
        phys = a.to_physical(a.nodes)
        if a.size > 1:
            steps.append(float(np.min(np.diff(phys))))
    grid_step = min(steps) if steps else math.pi / 180
    tree = cKDTree(points)
    dist, _ = tree.query(points, k=2)
    nn = float(np.median(dist[:, 1]))
    return max(grid_step, 2.0 * nn)


def grid(samples: ScatteredSamples, param: Parameterization, *, reciprocal: bool = True,
         isotropic: bool = True, bandwidth: float | None = None, min_support: float = 1e-3,
         exact_tol: float = 1e-6, method: str = "linear", name: str = "gridded",
         dtype: Any = DEFAULT_DTYPE) -> Table:
    """Grid scattered samples onto ``param``; see the module docstring for the rules.

    Parameters
    ----------
    samples : ScatteredSamples
    param : Parameterization
    reciprocal, isotropic : bool
        Symmetries the material is known to have.
    bandwidth : float, optional
        Kernel width b (radians in the embedding); default as in the module docstring.
    min_support : float
        Minimum kernel mass Σk for a node to be valid.
    exact_tol : float
        On-grid tolerance, in node spacings.
    dtype : {float32, float64}
        Storage precision of the values and uncertainties (:mod:`tables.precision`); the
        estimate is computed in float64 and rounded once.

    Returns
    -------
    Table
        With ``uncertainty`` set and provenance recording the rules used.

    Raises
    ------
    GridError
        No samples, or a bandwidth that is not a positive finite angle.
    PrecisionError
        ``dtype`` is not float32 or float64.
    """
    dtype = value_dtype(dtype)
    if samples.count == 0:
        raise GridError("no samples to grid")
    wi, wo, vals, unc = _symmetrized(samples, reciprocal)
    points = embed(wi, wo, isotropic)
    b = float(bandwidth) if bandwidth is not None else _default_bandwidth(param, points)
    if not (b > 0 and math.isfinite(b)):
        raise GridError(f"bandwidth must be a positive finite angle; got {bandwidth!r}")
    shape, channels = param.shape, samples.channels
    n_cells = int(np.prod(shape))
    node_wi, node_wo = param.directions(param.node_coords().reshape(-1, param.ndim))
    up = (node_wi[:, 2] > 0) & (node_wo[:, 2] > 0)
    out = np.zeros((n_cells, channels))
    out_unc = np.zeros((n_cells, channels))
    valid = np.zeros(n_cells, dtype=bool)
    _kernel_fill(cKDTree(points), embed(node_wi[up], node_wo[up], isotropic), np.nonzero(up)[0],
                 vals, unc, b, min_support, out, out_unc, valid)
    if param.reciprocal and reciprocal:  # the fold already maps a swapped pair onto its own cell
        n = samples.count
        wi, wo, vals, unc = wi[:n], wo[:n], vals[:n], unc[:n]
    _exact_fill(param, wi, wo, vals, unc, exact_tol, out, out_unc, valid)
    valid &= up
    prov = {"gridding": {"reciprocal": reciprocal, "isotropic": isotropic, "bandwidth_rad": b,
                         "min_support": min_support, "samples": samples.count},
            "source": samples.metadata.get("source", "")}
    table_unc = out_unc if samples.uncertainty is not None else None
    return Table(param, out.reshape(shape + (channels,)), valid.reshape(shape), method=method,
                 wavelengths_nm=samples.wavelengths_nm, provenance=prov, name=name, dtype=dtype,
                 uncertainty=None if table_unc is None else table_unc.reshape(shape + (channels,)))


def _kernel_fill(tree, nodes, cells, vals, unc, b, min_support, out, out_unc, valid) -> None:
    """Nadaraya-Watson estimate at embedded nodes (rule 3), block by block."""
    k = min(NEIGHBOURS, tree.n)
    inv_var = 1.0 / np.square(unc)
    for start in range(0, nodes.shape[0], NODE_BLOCK):
        sl = slice(start, start + NODE_BLOCK)
        dist, idx = tree.query(nodes[sl], k=k, distance_upper_bound=3.0 * b)
        dist, idx = dist.reshape(-1, k), idx.reshape(-1, k)
        hit = np.isfinite(dist)
        idx = np.where(hit, idx, 0)
        kern = np.where(hit, np.exp(-0.5 * np.square(np.where(hit, dist, 0.0) / b)), 0.0)
        w = kern[..., None] * inv_var[idx]  # (n, k, C)
        wsum = w.sum(axis=1)
        ok = (kern.sum(axis=1) >= min_support) & np.all(wsum > 0, axis=1)
        safe = np.where(wsum > 0, wsum, 1.0)
        est = np.einsum("nkc,nkc->nc", w, vals[idx]) / safe
        err = np.sqrt(np.einsum("nkc,nkc->nc", w * w, np.square(unc[idx]))) / safe
        c = cells[sl]
        out[c] = np.where(ok[:, None], est, 0.0)
        out_unc[c] = np.where(ok[:, None], err, 0.0)
        valid[c] = ok


def _exact_fill(param, wi, wo, vals, unc, tol, out, out_unc, valid) -> None:
    """Inverse-variance mean of the samples lying on nodes (rule 2) overrides rule 3."""
    cells = _exact_cells(param, wi, wo, tol)
    on = cells >= 0
    if not np.any(on):
        return
    c = cells[on]
    w = 1.0 / np.square(unc[on])
    n = out.shape[0]
    wsum = np.zeros((n, vals.shape[1]))
    acc = np.zeros_like(wsum)
    np.add.at(wsum, c, w)
    np.add.at(acc, c, w * vals[on])
    hit = np.unique(c)
    out[hit] = acc[hit] / wsum[hit]
    out_unc[hit] = 1.0 / np.sqrt(wsum[hit])
    valid[hit] = True
