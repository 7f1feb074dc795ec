"""Error metrics between BRDFs, plain functions on sampled values or on images.

Value metrics take ``f_ref`` and ``f_test`` of shape (M, C) (1/sr) sampled at the same
direction pairs; :func:`sample_pairs` draws those pairs uniformly in solid angle over the
θ < 80° caps (the restriction of Ngan et al. 2005, Sec. 4, which leaves out the grazing
angles where measured data are least reliable).  :func:`compare` evaluates two BRDFs and
returns every metric in one dict (what a study records).

* :func:`cosine_weighted_rel_rmse`: E = ‖(f̂ - f) cosθi‖₂ / ‖f cosθi‖₂ over the pairs, the
  relative form of the cosine-weighted L2 metric of Ngan et al. 2005 (Sec. 4, Eq. 1).
  On pairs uniform over the two whole hemispheres (:func:`hemisphere_pairs`) it is the
  relative RMSE of f·cosθi.
* :func:`error_concentration`: how many pairs carry 90 % of the squared error.  When a
  handful do (a spike, e.g. the RGL ``cg_sunflower_rgb``), a uniform-pair figure depends on
  whether the draw hit them; :func:`lobe_rel_rmse` then estimates the same quantity with
  pairs importance-sampled around the specular direction (a defensive mixture: Hesterberg
  1995; GGX half-vector sampling, Walter et al. 2007, Eqs. 35-36), stable across seeds.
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
T. Hesterberg, "Weighted Average Importance Sampling and Defensive Mixture
Distributions", Technometrics 37(2), 1995.
B. Walter, S. Marschner, H. Li, K. Torrance, "Microfacet Models for Refraction through
Rough Surfaces", EGSR 2007.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.brdf.base import BRDF
from tables.table import directional_albedo

THETA_MAX = math.radians(80.0)
HALF_PI = 0.5 * math.pi
#: Below this share of pairs carrying 90 % of the squared error, a uniform-pair figure is
#: called concentrated (unreliable across draws): read ``lobe_rel_rmse`` instead.
CONCENTRATED_SHARE = 0.01


def sample_pairs(n: int = 1 << 16, seed: int = 0, theta_max: float = THETA_MAX) -> tuple[NDArray, NDArray]:
    """``n`` direction pairs, each direction uniform in solid angle over θ < ``theta_max``: (n, 3) x 2."""
    rng = np.random.default_rng(seed)

    def cap(k: int) -> NDArray:
        z = rng.uniform(math.cos(theta_max), 1.0, k)
        phi = rng.uniform(0.0, 2.0 * math.pi, k)
        s = np.sqrt(np.maximum(1.0 - z * z, 0.0))
        return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=-1)

    return cap(n), cap(n)


def hemisphere_pairs(n: int = 1 << 16, seed: int = 0) -> tuple[NDArray, NDArray]:
    """``n`` pairs, each direction uniform in solid angle over its whole hemisphere: (n, 3) x 2."""
    return sample_pairs(n, seed, theta_max=HALF_PI)


def error_concentration(f_ref: ArrayLike, f_test: ArrayLike, cos_i: ArrayLike, share: float = 0.9) -> int:
    """Fewest pairs whose cosine-weighted squared errors sum to ``share`` of the total.

    ``f_ref``, ``f_test``: (M, C); ``cos_i``: (M,).  0 when the error is 0.
    """
    f, g = np.asarray(f_ref, dtype=np.float64), np.asarray(f_test, dtype=np.float64)
    w = np.asarray(cos_i, dtype=np.float64).reshape(-1, *([1] * (f.ndim - 1)))
    sq = ((w * (g - f)) ** 2).reshape(f.shape[0], -1).sum(axis=1)
    total = float(sq.sum())
    if total <= 0.0:
        return 0
    ordered = np.cumsum(np.sort(sq)[::-1])
    return int(np.searchsorted(ordered, share * total) + 1)


#: Lobe widths (GGX α) of the importance-sampling mixture, and the uniform share kept.
LOBE_ALPHAS = (0.01, 0.05, 0.2)
UNIFORM_SHARE = 0.25


def _ggx_pdf_h(cos_h: NDArray, alpha: float) -> NDArray:
    """GGX D(h) cosθh (the density of h in solid angle; Walter et al. 2007, Eq. 33)."""
    c2 = np.clip(cos_h, 1e-12, 1.0) ** 2
    a2 = alpha * alpha
    return a2 * cos_h / (math.pi * (c2 * (a2 - 1.0) + 1.0) ** 2)


def lobe_pairs(n: int = 1 << 16, seed: int = 0, alphas: Sequence[float] = LOBE_ALPHAS,
               uniform_share: float = UNIFORM_SHARE) -> tuple[NDArray, NDArray, NDArray]:
    """Pairs for importance-sampled error estimates: wi uniform on the hemisphere, wo from a
    defensive mixture (uniform with probability ``uniform_share``, else reflected about a
    GGX half vector of one of ``alphas``).

    Returns
    -------
    wi, wo : (n, 3)
        wo may lie below the horizon (every BRDF is 0 there; its weight is 0).
    weight : (n,)
        Uniform-hemisphere density over the mixture density of wo, so that
        ``mean(weight * h(wi, wo))`` estimates the uniform-pair mean of any ``h``
        (``mean(weight)`` estimates 1).
    """
    rng = np.random.default_rng(seed)
    wi, uniform_wo = hemisphere_pairs(n, int(rng.integers(1 << 31)))
    xi, phi = rng.random(n), rng.uniform(0.0, 2.0 * math.pi, n)
    alpha = np.asarray(alphas, dtype=np.float64)[rng.integers(len(alphas), size=n)]
    tan2 = alpha * alpha * xi / np.maximum(1.0 - xi, 1e-300)
    cos_h = 1.0 / np.sqrt(1.0 + tan2)
    sin_h = np.sqrt(np.maximum(1.0 - cos_h * cos_h, 0.0))
    h = np.stack([sin_h * np.cos(phi), sin_h * np.sin(phi), cos_h], axis=-1)
    lobe_wo = 2.0 * np.sum(wi * h, axis=-1, keepdims=True) * h - wi
    wo = np.where((rng.random(n) < uniform_share)[:, None], uniform_wo, lobe_wo)
    half = wi + wo
    half /= np.maximum(np.linalg.norm(half, axis=-1, keepdims=True), 1e-300)
    jac = 4.0 * np.maximum(np.abs(np.sum(wo * half, axis=-1)), 1e-12)
    lobes = sum(_ggx_pdf_h(np.abs(half[:, 2]), a) for a in alphas) / (len(alphas) * jac)
    density = uniform_share / (2.0 * math.pi) + (1.0 - uniform_share) * lobes
    return wi, wo, np.where(wo[:, 2] > 0.0, (1.0 / (2.0 * math.pi)) / density, 0.0)


def lobe_rel_rmse(ref: BRDF, test: BRDF, n: int = 1 << 16, seed: int = 0) -> float:
    """Relative RMSE of f·cosθi over the two hemispheres, estimated with :func:`lobe_pairs`.

    The ratio sqrt(Σ w (f̂ - f)² cos²θi / Σ w f² cos²θi) (dimensionless) estimates the same
    quantity as :func:`cosine_weighted_rel_rmse` on :func:`hemisphere_pairs`, with far less
    variance where the error sits in a narrow lobe.
    """
    wi, wo, weight = lobe_pairs(n, seed)
    f, g = ref.eval(wi, wo), test.eval(wi, wo)
    w = (weight * wi[:, 2] ** 2)[:, None]
    den = float(np.sum(w * f * f))
    num = float(np.sum(w * (g - f) ** 2))
    return math.sqrt(num / den) if den > 0.0 else (0.0 if num == 0.0 else math.inf)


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

    ``ref`` is the truth: the sample itself (its model, or the measured file's reader),
    never a table resampled from it.

    Returns
    -------
    dict
        ``cos_rel_rmse`` (θ < 80° caps), ``log_rmse``, ``max_rel_error``; over the whole
        hemispheres ``hemi_rel_rmse`` (uniform pairs), ``pairs_90`` (share of those pairs
        carrying 90 % of its squared error), ``concentrated`` (1.0 when that share is under
        :data:`CONCENTRATED_SHARE`: the uniform figure is unreliable) and ``lobe_rel_rmse``
        (:func:`lobe_rel_rmse`, stable across seeds); with ``albedo`` ``albedo_error``, and
        with ``images`` the point-light ``image_rmse`` and ``psnr_db`` of :func:`image_error`.
    """
    wi, wo = sample_pairs(n, seed)
    f, g = ref.eval(wi, wo), test.eval(wi, wo)
    out = {"cos_rel_rmse": cosine_weighted_rel_rmse(f, g, wi[:, 2]), "log_rmse": log_rmse(f, g),
           "max_rel_error": max_relative_error(f, g)}
    wi, wo = hemisphere_pairs(n, seed + 1)
    f, g = ref.eval(wi, wo), test.eval(wi, wo)
    share = error_concentration(f, g, wi[:, 2]) / n
    out.update({"hemi_rel_rmse": cosine_weighted_rel_rmse(f, g, wi[:, 2]), "pairs_90": share,
                "concentrated": float(0.0 < share < CONCENTRATED_SHARE),
                "lobe_rel_rmse": lobe_rel_rmse(ref, test, n, seed + 2)})
    if albedo:
        out["albedo_error"] = albedo_error(ref, test)
    if images:
        out.update(image_error(ref, test))
    return out
