"""The microfacet NDF from near-retro-reflection readings (Dupuy et al. 2015; Dupuy & Jakob 2018, Sec. 4).

A gonio-reflectometer cannot put its light and detector in the same place: its arms leave a
blind cone around retro-reflection.  The readings are therefore taken at a small
*offset* γ: for each node direction w of the NDF grid, the light and the detector stand
symmetrically about w, ``wi, wo = cos(γ/2) w ± sin(γ/2) t`` with t the horizontal tangent
perpendicular to w, so that the half vector is exactly h = w (θd = γ/2) and θi = θo =
acos(cos(γ/2) cos θ) <= θ.

For a microfacet BRDF f = F D(h) G2(wi, wo) / (4 cos θi cos θo).  Taking G2 ≈ G1(w) =
cos θ / σ(w) (Heitz 2014, Eq. 7, exact at γ = 0) gives D(w) ∝ g(w) σ(w) with

    g(w) = f(wi, wo) cos θi cos θo / cos θ        (1/sr; f(w, w) cos θ at γ = 0),

and σ(w) = ∫ D(h) max(0, h·w) dωh is linear in D: D is the positive eigenvector found by the
power iteration :func:`tables._warped_kernels.power_iteration`.  What the offset leaves is
its *bias*: F(θd = γ/2) instead of F(0) (a constant factor for a conductor at small γ, which
the normalization removes) and G2(wi, wo) instead of G1(w), which matters near grazing.
:func:`offset_bias` measures it on any sample's own ``eval`` (noise-free, offset against
exact retro-reflection); :func:`ndf_error` compares a recovered NDF with a microfacet
model's own D (never a resampled table).

References
----------
J. Dupuy, E. Heitz, J.-C. Iehl, P. Poulin, V. Ostromoukhov, "Extracting Microfacet-based BRDF
Parameters from Arbitrary Materials with Power Iterations", Computer Graphics Forum 34(4), 2015.
J. Dupuy, W. Jakob, "An Adaptive Parameterization for Efficient Material Acquisition and
Rendering", ACM TOG 37(6), 2018, Sec. 4.
E. Heitz, "Understanding the Masking-Shadowing Function in Microfacet-Based BRDFs", JCGT 3(2), 2014.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.brdf.base import BRDF
from sim.brdf.microfacet import Distribution
from tables import _warped_kernels as wk
from tables.errors import TableError

__all__ = ["RetroNDF", "NDFError", "unique_nodes", "split_directions", "retro_g", "ndf_from_retro",
           "ndf_error", "sigma_error", "lobe_peak", "offset_bias"]

#: Retro values below this fraction of the largest are treated as unusable (noise or dark).
G_FLOOR = 1e-9


class NDFError(TableError):
    """An NDF cannot be recovered from the retro-reflection data (no positive data, no convergence)."""


@dataclass(frozen=True)
class RetroNDF:
    """A recovered NDF and how it was obtained.

    Attributes
    ----------
    ndf : ndarray, shape (H, W)
        D in 1/sr on the unit coordinates of h (``tables.warped``), ∫ D cos θh dω = 1.
    sigma : ndarray, shape (H, W)
        σ(w) = ∫ D(h) max(0, h·w) dωh (dimensionless) at the same nodes.
    g : ndarray, shape (H, W)
        The retro-reflection data g (1/sr) the iteration used, filled nodes included.
    measured, filled : ndarray of bool, shape (H, W)
        Nodes with a usable reading; nodes filled from their neighbours (blind or unusable).
    offset : float
        Light-detector separation γ of the readings (rad).
    iterations : int
    residual : float
        Last relative change of the iteration.
    converged : bool
    """

    ndf: NDArray[np.float64]
    sigma: NDArray[np.float64]
    g: NDArray[np.float64]
    measured: NDArray[np.bool_]
    filled: NDArray[np.bool_]
    offset: float
    iterations: int
    residual: float
    converged: bool


def unique_nodes(shape: tuple[int, int]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The NDF nodes that are distinct directions, and where every node's value comes from.

    Rows are φh from -π to π (rows 0 and H-1 coincide; with H = 2 the grid is isotropic and
    both rows are one), column 0 is the pole.  Returns ``keep`` (K,) flat indices of the
    distinct nodes and ``source`` (H·W,) the position in ``keep`` of each node's direction.
    """
    h, w = shape
    rows = 1 if h == 2 else h - 1
    k = np.arange(h)[:, None] % rows if h > 2 else np.zeros((h, 1), np.intp)
    flat = (k * w + np.arange(w)[None, :]).reshape(-1)
    flat = np.where(np.arange(w)[None, :].repeat(h, 0).reshape(-1) == 0, 0, flat)  # the pole: one node
    keep = np.unique(flat)
    return keep, np.searchsorted(keep, flat)


def split_directions(w: ArrayLike, offset: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Light and detector directions ``(N, 3)`` symmetric about ``w`` (N, 3), ``offset`` (rad) apart.

    ``wi, wo = cos(γ/2) w ± sin(γ/2) t``, t = (-sin φ, cos φ, 0) the horizontal tangent of w
    (t = y at the pole), so (wi + wo)/|wi + wo| = w and the angle between wi and wo is γ.
    """
    d = np.asarray(w, dtype=np.float64).reshape(-1, 3)
    phi = np.arctan2(d[:, 1], d[:, 0])
    pole = np.hypot(d[:, 0], d[:, 1]) < 1e-12
    t = np.stack([np.where(pole, 0.0, -np.sin(phi)), np.where(pole, 1.0, np.cos(phi)), np.zeros(len(d))], -1)
    c, s = math.cos(0.5 * offset), math.sin(0.5 * offset)
    return c * d + s * t, c * d - s * t


def retro_g(f: ArrayLike, wi: ArrayLike, wo: ArrayLike, w: ArrayLike) -> NDArray[np.float64]:
    """g = f cos θi cos θo / cos θ (1/sr) of readings f ``(N, C)`` (channels averaged): see the module docstring."""
    fr = np.asarray(f, dtype=np.float64)
    fr = fr.mean(axis=-1) if fr.ndim == 2 else fr
    cw = np.asarray(w)[:, 2]
    return fr * np.asarray(wi)[:, 2] * np.asarray(wo)[:, 2] / np.where(cw > 0.0, cw, np.inf)


def _fill_row(g: NDArray, ok: NDArray) -> NDArray:
    """Values at the nodes of one θ row where ``ok`` is False: log-linear in the node index
    between usable neighbours, and extrapolated log-linearly from the last two at the ends."""
    idx = np.flatnonzero(ok)
    x = np.arange(g.size, dtype=np.float64)
    lg = np.log(g[idx])
    out = np.exp(np.interp(x, idx, lg))
    for end, (a, b) in ((x > idx[-1], (idx[-2], idx[-1])), (x < idx[0], (idx[1], idx[0]))):
        slope = (np.log(g[b]) - np.log(g[a])) / (b - a)
        out[end] = np.exp(np.log(g[b]) + slope * (x[end] - b))
    return np.where(ok, g, out)


def ndf_from_retro(g: ArrayLike, usable: ArrayLike, shape: tuple[int, int], offset: float,
                   tolerance: float = 1e-7, iterations: int = 200) -> RetroNDF:
    """Recover D and σ from retro data g at every node of an NDF grid.

    Parameters
    ----------
    g : array_like, shape (H, W)
        :func:`retro_g` at the NDF nodes (1/sr); ignored where not ``usable``.
    usable : array_like of bool, shape (H, W)
        Nodes with a reading (not blind, finite and > :data:`G_FLOOR` of the largest).
        The others are filled along their θ row (:func:`_fill_row`); each row needs two.
    shape : (int, int)
    offset : float
        Separation γ of the readings (rad), recorded.
    tolerance, iterations
        Of :func:`tables._warped_kernels.power_iteration`.

    Raises
    ------
    NDFError
        Fewer than two usable nodes in a θ row (nothing to fill from).  Non-convergence is
        reported (``converged`` False), not raised: the caller decides.
    """
    data = np.asarray(g, dtype=np.float64).reshape(shape)
    ok = np.asarray(usable, dtype=bool).reshape(shape) & np.isfinite(data)
    peak = float(np.max(data[ok], initial=0.0))
    if not peak > 0.0:
        raise NDFError("no positive retro-reflection reading: cannot recover an NDF")
    ok &= data > G_FLOOR * peak
    filled = np.empty_like(data)
    for r in range(shape[0]):
        if np.count_nonzero(ok[r]) < 2:
            raise NDFError(f"NDF row {r} (φh = {math.degrees((2 * r / (shape[0] - 1) - 1) * math.pi):.1f}°) has "
                           f"{int(np.count_nonzero(ok[r]))} usable retro readings; at least 2 are needed")
        filled[r] = _fill_row(np.where(ok[r], data[r], 1.0), ok[r])
    filled = np.maximum(filled, G_FLOOR * peak)
    d, used, residual = wk.power_iteration(filled.reshape(-1), tuple(shape), tolerance, iterations)
    sigma = wk.sigma_table(d, tuple(shape))
    return RetroNDF(d, sigma, filled, ok, ~ok, float(offset), used, residual, residual <= tolerance)


def _solid_angle_nodes(shape: tuple[int, int], points: int = 4, n_phi: int = 128) -> tuple[NDArray, NDArray, NDArray]:
    """Quadrature directions h (Q, 3), their unit coordinates (Q, 2) and cos θh dω weights (Q,)."""
    h, a = wk.ndf_quadrature(np.ones(shape), points, n_phi)
    theta = np.arccos(np.clip(h[:, 2], -1.0, 1.0))
    u = np.stack([np.sqrt(theta / wk.HALF_PI), (np.arctan2(h[:, 1], h[:, 0]) + math.pi) / (2.0 * math.pi)], -1)
    return h, np.ascontiguousarray(u), a * h[:, 2]


def _interp(ndf: NDArray, u: NDArray) -> NDArray:
    out = np.empty(u.shape[0])
    wk.grid_values(np.ascontiguousarray(ndf, dtype=np.float64).reshape(1, -1), ndf.shape[0], ndf.shape[1], u, out)
    return out


def ndf_error(ndf: ArrayLike, distribution: Distribution) -> float:
    """Relative L2 error of a tabulated NDF against a model's own D, weighted by cos θh dω.

    sqrt(∫ (D̂ - D)² cos θh dω / ∫ D² cos θh dω), D̂ the bilinear interpolant of the table in
    unit coordinates (as the warp evaluates it), D = ``distribution.D`` at the quadrature's
    half vectors (Gauss-Legendre in u_x per cell, midpoint in φh).
    """
    d = np.asarray(ndf, dtype=np.float64)
    h, u, wgt = _solid_angle_nodes(d.shape)
    true = distribution.D(h)
    return float(np.sqrt(np.sum(wgt * (_interp(d, u) - true) ** 2) / np.sum(wgt * true ** 2)))


def sigma_error(sigma: ArrayLike, distribution: Distribution, theta_max: float = math.radians(80.0)) -> float:
    """Largest relative error of a σ table at its nodes with θ <= ``theta_max`` against the
    Smith σ(w) = cos θ (1 + Λ(w)) of the model (Heitz 2014, Eq. 7 and Sec. 5)."""
    s = np.asarray(sigma, dtype=np.float64)
    w = wk.unit_to_direction(wk.node_units(*s.shape))
    true = w[..., 2] * (1.0 + distribution.Lambda(w))
    keep = np.arccos(np.clip(w[..., 2], -1.0, 1.0)) <= theta_max
    return float(np.max(np.abs(s[keep] - true[keep]) / true[keep]))


def lobe_peak(ndf: ArrayLike) -> float:
    """π max D: 1/α² for GGX or Beckmann, 1 for the uniform NDF (α = 1); a measure of the lobe.

    A Lambertian sample's retro-reflection recovers π max D ≈ 1.9: no lobe to warp into.
    """
    return float(math.pi * np.max(np.asarray(ndf)))


def offset_bias(brdf: BRDF, shape: tuple[int, int], offset: float, tolerance: float = 1e-7,
                iterations: int = 200) -> tuple[RetroNDF, RetroNDF, float]:
    """The bias of the offset on a sample: its NDF from noise-free readings at ``offset`` and at 0.

    Both recoveries use the sample's own ``eval``.  Returns (at offset, at exact
    retro-reflection, the relative L2 difference of the two, weighted by cos θh dω).
    """
    w = wk.retro_nodes(shape)
    results = []
    for gamma in (offset, 0.0):
        wi, wo = split_directions(w, gamma)
        results.append(ndf_from_retro(retro_g(brdf.eval(wi, wo), wi, wo, w).reshape(shape),
                                      np.ones(shape, bool), shape, gamma, tolerance, iterations))
    h, u, wgt = _solid_angle_nodes(shape)
    a, b = _interp(results[0].ndf, u), _interp(results[1].ndf, u)
    return results[0], results[1], float(np.sqrt(np.sum(wgt * (a - b) ** 2) / np.sum(wgt * b ** 2)))
