"""Error metrics between BRDFs, plain functions on sampled values or on images.

Value metrics take ``f_ref`` and ``f_test`` of shape (M, C) (1/sr) sampled at the same
direction pairs; :func:`sample_pairs` draws those pairs uniformly in solid angle over the
θ < 80° caps (the restriction of Ngan et al. 2005, Sec. 4, which leaves out the grazing
angles where measured data are least reliable).  :func:`compare` evaluates two BRDFs and
returns every metric in one dict (what a study records).

* :func:`cosine_weighted_rel_rmse`: E = ‖(f̂ - f) cosθi‖₂ / ‖f cosθi‖₂ over the pairs, the
  relative form of the cosine-weighted L2 metric of Ngan et al. 2005 (Sec. 4, Eq. 1).
* :func:`log_rmse`: sqrt(mean (ln(f̂ + ε) - ln(f + ε))²), nats.
* :func:`max_relative_error`: max |f̂ - f| / max(f, floor).
* :func:`albedo_error`: max over incidences of |ρ̂(wi) - ρ(wi)| (directional albedo,
  Nicodemus et al. 1977, Eq. 37; the same fixed quadrature for both, from
  :func:`tables.table.directional_albedo`).
* :func:`image_rmse`, :func:`psnr`: linear-RGB image error; PSNR = 20 log10(peak / RMSE) dB
  with peak the reference maximum; :func:`image_error` renders two BRDFs and compares.

References
----------
A. Ngan, F. Durand, W. Matusik, "Experimental Analysis of BRDF Models", EGSR 2005.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.brdf.base import BRDF
from tables.table import directional_albedo

THETA_MAX = math.radians(80.0)


def sample_pairs(n: int = 1 << 16, seed: int = 0, theta_max: float = THETA_MAX) -> tuple[NDArray, NDArray]:
    """``n`` direction pairs, each direction uniform in solid angle over θ < ``theta_max``: (n, 3) x 2."""
    rng = np.random.default_rng(seed)

    def cap(k: int) -> NDArray:
        z = rng.uniform(math.cos(theta_max), 1.0, k)
        phi = rng.uniform(0.0, 2.0 * math.pi, k)
        s = np.sqrt(np.maximum(1.0 - z * z, 0.0))
        return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=-1)

    return cap(n), cap(n)


def cosine_weighted_rel_rmse(f_ref: ArrayLike, f_test: ArrayLike, cos_i: ArrayLike) -> float:
    """‖(f̂ - f) cosθi‖ / ‖f cosθi‖ over all pairs and channels (dimensionless); 0/0 -> 0."""
    f, g = np.asarray(f_ref, dtype=np.float64), np.asarray(f_test, dtype=np.float64)
    w = np.asarray(cos_i, dtype=np.float64).reshape(-1, *([1] * (f.ndim - 1)))
    den = float(np.sqrt(np.sum((w * f) ** 2)))
    num = float(np.sqrt(np.sum((w * (g - f)) ** 2)))
    return num / den if den > 0.0 else (0.0 if num == 0.0 else math.inf)


def log_rmse(f_ref: ArrayLike, f_test: ArrayLike, eps: float = 1e-3) -> float:
    """sqrt(mean (ln(f̂ + ε) - ln(f + ε))²) in nats; negative values are clamped to 0 first."""
    f = np.maximum(np.asarray(f_ref, dtype=np.float64), 0.0)
    g = np.maximum(np.asarray(f_test, dtype=np.float64), 0.0)
    return float(np.sqrt(np.mean((np.log(g + eps) - np.log(f + eps)) ** 2)))


def max_relative_error(f_ref: ArrayLike, f_test: ArrayLike, floor: float = 1e-3) -> float:
    """max |f̂ - f| / max(f, floor) (dimensionless); ``floor`` in 1/sr keeps zeros finite."""
    f, g = np.asarray(f_ref, dtype=np.float64), np.asarray(f_test, dtype=np.float64)
    return float(np.max(np.abs(g - f) / np.maximum(np.abs(f), floor))) if f.size else 0.0


def incidence_directions(theta_deg: Sequence[float] = (0.0, 20.0, 40.0, 60.0, 75.0)) -> NDArray[np.float64]:
    """Unit incidences at the given polar angles (degrees), φ = 0: (K, 3)."""
    t = np.radians(np.asarray(theta_deg, dtype=np.float64))
    return np.stack([np.sin(t), np.zeros_like(t), np.cos(t)], axis=-1)


def albedo_error(ref: BRDF, test: BRDF, theta_deg: Sequence[float] = (0.0, 20.0, 40.0, 60.0, 75.0),
                 n_theta: int = 48, n_phi: int = 96) -> float:
    """max |ρ̂(wi) - ρ(wi)| over incidences and channels (dimensionless albedo units)."""
    wi = incidence_directions(theta_deg)
    a = directional_albedo(ref, wi, n_theta, n_phi)
    b = directional_albedo(test, wi, n_theta, n_phi)
    return float(np.max(np.abs(b - a)))


def image_rmse(reference: ArrayLike, image: ArrayLike) -> float:
    """RMS difference of two linear-RGB images of the same shape (radiance units)."""
    a, b = np.asarray(reference, dtype=np.float64), np.asarray(image, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"images differ in shape: {a.shape} vs {b.shape}")
    return float(np.sqrt(np.mean((b - a) ** 2)))


def psnr(reference: ArrayLike, image: ArrayLike, peak: float | None = None) -> float:
    """Peak signal-to-noise ratio in dB, 20 log10(peak / RMSE); inf for identical images."""
    ref = np.asarray(reference, dtype=np.float64)
    peak = float(ref.max()) if peak is None else float(peak)
    err = image_rmse(ref, image)
    return math.inf if err == 0.0 else 20.0 * math.log10(peak / err)


def image_error(ref: BRDF, test: BRDF, size: int = 64, environment: bool = False) -> dict[str, float]:
    """RMSE and PSNR (dB) of ``test``'s sphere image against ``ref``'s, linear RGB.

    Both are rendered by :mod:`tables.render` under the default point light (or the default
    environment with ``environment=True``) at ``size`` x ``size`` pixels.
    """
    from tables.render import render_environment, render_point_light

    render = render_environment if environment else render_point_light
    a, b = render(ref, size=size), render(test, size=size)
    return {"image_rmse": image_rmse(a, b), "psnr_db": psnr(a, b)}


def compare(ref: BRDF, test: BRDF, n: int = 1 << 16, seed: int = 0, albedo: bool = True,
            images: bool = False) -> dict[str, float]:
    """Every value metric of ``test`` against ``ref`` on :func:`sample_pairs` (n pairs, seed).

    Returns
    -------
    dict
        ``cos_rel_rmse``, ``log_rmse``, ``max_rel_error``, with ``albedo`` ``albedo_error``,
        and with ``images`` the point-light ``image_rmse`` and ``psnr_db`` of :func:`image_error`.
    """
    wi, wo = sample_pairs(n, seed)
    f, g = ref.eval(wi, wo), test.eval(wi, wo)
    out = {"cos_rel_rmse": cosine_weighted_rel_rmse(f, g, wi[:, 2]), "log_rmse": log_rmse(f, g),
           "max_rel_error": max_relative_error(f, g)}
    if albedo:
        out["albedo_error"] = albedo_error(ref, test)
    if images:
        out.update(image_error(ref, test))
    return out
