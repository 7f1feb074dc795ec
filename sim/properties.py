"""Pointwise and integral checks of BRDFs: reciprocity, energy conservation, positivity.

The directional albedo itself (the quadrature these checks use) lives in :mod:`sim.albedo`
and is re-exported here as :func:`albedo`.

References
----------
F. E. Nicodemus et al., "Geometrical Considerations and Nomenclature for Reflectance",
NBS Monograph 160, 1977 (reciprocity, Eq. 40; directional albedo, Eq. 37).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.albedo import albedo
from sim.brdf.base import BRDF
from sim.errors import ParameterError

Array = NDArray[np.float64]


class EnergyCheck(NamedTuple):
    """Result of :func:`energy_check`: the largest albedo and where it occurs."""

    max_albedo: float  #: largest directional albedo over incidences and channels
    theta_i: float  #: incidence polar angle of the maximum (rad)
    phi_i: float  #: incidence azimuth of the maximum (rad)
    channel: int  #: channel of the maximum


def reciprocity_error(brdf: BRDF, wi: ArrayLike, wo: ArrayLike) -> float:
    """Largest relative asymmetry max |f(wi, wo) - f(wo, wi)| / max(|f(wi, wo)|, |f(wo, wi)|).

    Helmholtz reciprocity (Nicodemus et al. 1977, Eq. 40) requires 0.  Pairs where both
    values are 0 count as 0.

    Parameters
    ----------
    brdf : BRDF
    wi, wo : array_like, shape (..., 3)
        Unit directions; leading axes broadcast.

    Returns
    -------
    float
        Dimensionless relative error (NaN if the model returned NaN).
    """
    forward = brdf.eval(wi, wo)
    backward = brdf.eval(wo, wi)
    scale = np.maximum(np.abs(forward), np.abs(backward))
    diff = np.abs(forward - backward)
    rel = np.where(scale > 0.0, diff / np.where(scale > 0.0, scale, 1.0), diff)
    return float(np.max(rel)) if rel.size else 0.0


def incidence_grid(n_incidences: int, azimuths: ArrayLike = (0.0,)) -> tuple[Array, Array, Array]:
    """Incidence directions for :func:`energy_check`: θ from 0 to 89.9° (Gauss-Lobatto-like
    clustering toward grazing) times ``azimuths`` (rad).  Returns ``(wi (N, 3), θ (N,), φ (N,))``.
    """
    if n_incidences < 2:
        raise ParameterError(f"n_incidences must be >= 2; got {n_incidences!r}")
    u = np.sin(0.5 * math.pi * np.linspace(0.0, 1.0, n_incidences))  # denser near grazing
    theta = np.radians(89.9) * u
    t, p = (a.ravel() for a in np.meshgrid(theta, np.asarray(azimuths, dtype=np.float64), indexing="ij"))
    wi = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1)
    return wi, t, p


def energy_check(brdf: BRDF, n_incidences: int = 12, azimuths: ArrayLike = (0.0, math.pi / 4, math.pi / 2),
                 rtol: float = 1e-6) -> EnergyCheck:
    """Largest directional albedo of ``brdf`` over a grid of incidences (energy conservation).

    A model conserves energy when the result is <= 1 (up to the quadrature error, ~1e-7).

    Parameters
    ----------
    brdf : BRDF
    n_incidences : int
        Number of polar angles in [0, 89.9°] (see :func:`incidence_grid`).
    azimuths : array_like
        Incidence azimuths (rad) combined with every polar angle (anisotropic models).
    rtol : float
        Passed to :func:`albedo`.

    Returns
    -------
    EnergyCheck
        ``(max_albedo, theta_i, phi_i, channel)``.
    """
    wi, theta, phi = incidence_grid(n_incidences, azimuths)
    rho = albedo(brdf, wi, rtol=rtol)
    j, c = np.unravel_index(int(np.argmax(rho)), rho.shape)
    return EnergyCheck(float(rho[j, c]), float(theta[j]), float(phi[j]), int(c))


def random_directions(n: int, seed: int = 0, hemisphere: bool = True) -> Array:
    """``n`` uniformly distributed unit directions (upper hemisphere by default), shape (n, 3)."""
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=-1, keepdims=True)
    if hemisphere:
        v[:, 2] = np.abs(v[:, 2])
    return v


def positivity(brdf: BRDF, wi: ArrayLike | None = None, wo: ArrayLike | None = None,
               n: int = 4096, seed: int = 0) -> float:
    """Smallest value of f_r (1/sr) over direction pairs; >= 0 for a physical model.

    Parameters
    ----------
    brdf : BRDF
    wi, wo : array_like, shape (..., 3), optional
        Pairs to test (leading axes broadcast).  By default ``n`` random pairs over the full
        sphere (so below-horizon pairs, which must give exactly 0, are included) plus the
        special pairs wi = wo, wi = -wo, h = n and grazing directions.
    n : int
        Number of random pairs when ``wi``/``wo`` are not given.
    seed : int
        Random seed.

    Returns
    -------
    float
        min f_r; NaN if any value is NaN and -inf if any is infinite, so ``positivity(b) >= 0``
        also asserts finiteness.
    """
    if wi is None or wo is None:
        a = random_directions(n, seed, hemisphere=False)
        b = random_directions(n, seed + 1, hemisphere=False)
        up = random_directions(64, seed + 2)
        graze = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [math.sin(1.5707946), 0.0, math.cos(1.5707946)]])
        mirror = up * np.array([-1.0, -1.0, 1.0])
        wi = np.concatenate([a, up, up, up, graze, graze[::-1], [[0.0, 0.0, 1.0]]])
        wo = np.concatenate([b, up, -up, mirror, graze, -graze * np.array([1.0, 1.0, -1.0]), [[0.0, 0.0, 1.0]]])
    f = brdf.eval(wi, wo)
    if np.any(np.isnan(f)):
        return math.nan
    if np.any(np.isinf(f)):
        return -math.inf
    return float(np.min(f)) if f.size else 0.0
