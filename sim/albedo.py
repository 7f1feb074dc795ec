"""Directional albedo of any BRDF by deterministic quadrature in half-vector space.

The directional albedo (directional-hemispherical reflectance, Nicodemus et al. 1977, Eq. 37)

    ρ(wi) = ∫_{H+} f_r(wi, wo) cosθo dωo          (dimensionless, per channel)

is computed by deterministic quadrature in half-vector space, which stays accurate for lobes
of any width (roughness α down to 1e-7, cosine powers up to 1e9, anisotropy ratios 1e-3 and
beyond):

* wo = reflect(wi, h) = 2 (wi·h) h - wi and dωo = 4 (wo·h) dωh (Walter et al. 2007, Eq. 14),
  with h = (sinθ cosφ, sinθ sinφ, cosθ) and dωh = sinθ dθ dφ.
* For one azimuth φ of h, wo_z = A sin 2θ + B cos 2θ with A = sinθi cos(φ - φi) and
  B = cosθi, so wo is above the horizon exactly for θ ∈ [0, θmax(φ)],
  θmax = (atan2(A, B) + π/2) / 2.  The substitution θ = θmax(φ) t, t ∈ [0, 1], makes the
  horizon a domain boundary rather than a discontinuity of the integrand.
* In t: composite Gauss-Legendre on panels graded geometrically toward t = 0 (the specular
  peak h = n; widths from ~1e-9 to 1), toward t = 1 (the horizon boundary layer of the
  masking term), and toward the off-specular peaks the model is known to have (Lafortune
  lobes with Cz ≠ -Cxy).
* In φ: globally adaptive Gauss-Kronrod (7, 15) panels, split in four where the error estimate is
  largest, started from a uniform partition with extra breakpoints graded toward φi ± π/2 at
  grazing incidence (where θmax(φ) changes over a width ~cotθi).  Integrated over θ, a lobe
  that is narrow along one tangent axis is a Lorentzian in φ of width ~ the anisotropy
  ratio, which the adaptive subdivision resolves; for the microfacet and Ashikhmin-Shirley
  lobes with known widths (ax, ay) the azimuth is first mapped by tanφ = (ay/ax) tanβ, which
  makes that Lorentzian flat in β (the elliptic stretch of slope space, Heitz 2014 Sec. 5).

A :class:`~sim.brdf.mix.Mix` is integrated component by component (the albedo is linear);
a delta model (``is_delta``) returns its reflectance ``brdf.reflectance(wi)`` (Fresnel).

References
----------
F. E. Nicodemus et al., "Geometrical Considerations and Nomenclature for Reflectance",
NBS Monograph 160, 1977.  B. Walter et al., "Microfacet Models for Refraction through Rough
Surfaces", EGSR 2007.  R. Piessens et al., *QUADPACK*, Springer 1983 (Gauss-Kronrod 7-15).
R. R. Lewis, "Making Shaders More Physically Plausible", Computer Graphics Forum 13(2), 1994
(albedo of the normalized Phong lobe).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.brdf.base import BRDF, as_directions, eval_pairs
from sim.brdf.lafortune import Lafortune
from sim.brdf.mix import Mix
from sim.errors import ParameterError

Array = NDArray[np.float64]

# Gauss-Kronrod (7, 15) on [-1, 1] (QUADPACK qk15): Kronrod nodes, Kronrod and Gauss weights.
_XK = np.array([
    0.991455371120812639206854697526329, 0.949107912342758524526189684047851,
    0.864864423359769072789712788640926, 0.741531185599394439863864773280788,
    0.586087235467691130294144845693013, 0.405845151377397166906606412076961,
    0.207784955007898467600689403773245, 0.0,
])
_WK = np.array([
    0.022935322010529224963732008058970, 0.063092092629978553290700663189204,
    0.104790010322250183839876322541518, 0.140653259715525918745189590510238,
    0.169004726639267902826583426598550, 0.190350578064785409913256402421014,
    0.204432940075298892414161999234649, 0.209482141084727828012999174891714,
])
_WG = np.array([0.129484966168869693270611432679082, 0.279705391489276667901467771423780,
                0.381830050505118944950369775488975, 0.417959183673469387755102040816327])
GK_NODES = np.concatenate([-_XK[:-1], _XK[::-1]])  # ascending, 15 nodes
GK_WEIGHTS = np.concatenate([_WK[:-1], _WK[::-1]])
G_WEIGHTS = np.zeros(15)
G_WEIGHTS[1::2] = np.concatenate([_WG[:-1], _WG[::-1]])

#: Gauss-Legendre order of each θ panel.
GL_ORDER = 10
_GL_X, _GL_W = np.polynomial.legendre.leggauss(GL_ORDER)
#: Breakpoints in t = θ/θmax: graded toward 0 (ratio 3, down to 1e-9) and toward 1 (ratio 4,
#: down to 1.5e-5 from the horizon, the boundary layer of the masking term at grazing incidence).
_T_BREAKS = np.unique(np.concatenate([[0.0, 1.0], 3.0 ** -np.arange(1, 20), 1.0 - 4.0 ** -np.arange(1, 9)]))
#: Number of sub-panels a φ panel is split into when its error estimate is too large.
SPLIT = 4
#: Refinement rounds at most (each refines every panel above its share of the tolerance).
MAX_ROUNDS = 40
#: Offsets (in t) of the panels graded toward an off-specular peak, both sides.
_PEAK_OFFSETS = 3.0 ** -np.arange(1, 16)


def _peak_half_vectors(brdf: BRDF, wi: Array) -> list[tuple[float, float]]:
    """(θ, φ) of half vectors where ``brdf`` has a known off-specular peak for incidence ``wi``.

    The generalized cosine lobe of Lafortune et al. (1997), Eq. 3, peaks at
    wo ∝ (Cxy ix, Cxy iy, Cz iz); every other model peaks at h = n (covered by the grading
    toward θ = 0) or is smooth.
    """
    peaks: list[tuple[float, float]] = []
    if isinstance(brdf, Lafortune):
        for a, b in zip(brdf._cxy, brdf._cz):
            wo = np.array([a * wi[0], a * wi[1], b * wi[2]])
            norm = math.sqrt(float(wo @ wo))
            if norm == 0.0 or wo[2] <= 0.0:
                continue
            h = wi + wo / norm
            hn = math.sqrt(float(h @ h))
            if hn > 1e-12:
                h = h / hn
                peaks.append((math.atan2(math.hypot(h[0], h[1]), h[2]), math.atan2(h[1], h[0])))
    return peaks


def _panel_nodes(t_b: Array) -> tuple[Array, Array]:
    """Gauss-Legendre nodes and weights on the panels between sorted breakpoints (last axis)."""
    lo, hi = t_b[..., :-1, None], t_b[..., 1:, None]
    half = 0.5 * (hi - lo)
    shape = t_b.shape[:-1] + (-1,)
    return (lo + half * (1.0 + _GL_X)).reshape(shape), (half * _GL_W).reshape(shape)


_T_NODES, _T_WEIGHTS = _panel_nodes(_T_BREAKS)


def _evaluate(brdf: BRDF, wi: Array, wo: Array) -> Array:
    """f(wi, wo) for one incidence and directions wo (..., 3) built unit-length by construction."""
    rows = wo.reshape(-1, 3)
    if type(brdf).eval is not BRDF.eval:  # a model with its own eval: use the public, checked path
        return brdf.eval(wi, wo)
    out = eval_pairs(brdf._eval_rows, np.ascontiguousarray(np.broadcast_to(wi, rows.shape)), rows, brdf.channels)
    return out.reshape(wo.shape[:-1] + (brdf.channels,))


def _lobe_stretch(brdf: BRDF) -> tuple[float, float] | None:
    """Lobe widths (ax, ay) along the tangent axes of an anisotropic h-space lobe, or None.

    Microfacet distributions give αx, αy (Blinn and Ashikhmin-Shirley exponents e the
    equivalent sqrt(2/(e+2)), Walter 2007 Sec. 5.2).  Used to integrate in β with
    tanφ = (ay/ax) tanβ, which turns the Lorentzian-in-φ of a narrow lobe into a flat function.
    """
    from sim.brdf.ashikhmin import AshikhminShirley
    from sim.brdf.microfacet import BLINN, Microfacet

    if isinstance(brdf, Microfacet):
        d = brdf.distribution
        px, py, blinn = d.px, d.py, d.kind == BLINN
    elif isinstance(brdf, AshikhminShirley):
        px, py, blinn = brdf.nu, brdf.nv, True
    else:
        return None
    if blinn:
        px, py = math.sqrt(2.0 / (px + 2.0)), math.sqrt(2.0 / (py + 2.0))
    return None if px == py else (px, py)


def _theta_integral(brdf: BRDF, wi: Array, phi: Array, peaks: list[tuple[float, float]]) -> Array:
    """∫_0^θmax(φ) f(wi, wo) wo_z 4 (wi·h) sinθ dθ for each azimuth φ of h: (N,) -> (N, C)."""
    sin_i, cos_i = math.hypot(wi[0], wi[1]), float(wi[2])
    phi_i = math.atan2(wi[1], wi[0])
    a = sin_i * np.cos(phi - phi_i)
    theta_max = 0.5 * (np.arctan2(a, cos_i) + 0.5 * math.pi)
    if peaks:
        breaks = [np.broadcast_to(_T_BREAKS, (phi.size, _T_BREAKS.size))]
        for theta_p, phi_p in peaks:
            # Closest point to the peak on the meridian φ: tanθ* = tanθp cos(φ - φp).
            theta_star = np.arctan(math.tan(theta_p) * np.maximum(np.cos(phi - phi_p), 0.0))
            tp = np.clip(theta_star / theta_max, 0.0, 1.0)[:, None]
            breaks.append(np.clip(np.concatenate([tp - _PEAK_OFFSETS, tp, tp + _PEAK_OFFSETS], axis=1), 0.0, 1.0))
        t, wt = _panel_nodes(np.sort(np.concatenate(breaks, axis=1), axis=1))
    else:
        t, wt = _T_NODES[None, :], _T_WEIGHTS[None, :]
    theta = t * theta_max[:, None]
    s, c = np.sin(theta), np.cos(theta)
    i_dot_h = a[:, None] * s + cos_i * c
    wo = np.empty(theta.shape + (3,))
    wo[..., 0] = 2.0 * i_dot_h * s * np.cos(phi)[:, None] - wi[0]
    wo[..., 1] = 2.0 * i_dot_h * s * np.sin(phi)[:, None] - wi[1]
    wo_z = np.maximum(2.0 * i_dot_h * c - cos_i, 0.0)
    wo[..., 2] = wo_z
    f = _evaluate(brdf, wi, wo)
    weight = (wt * theta_max[:, None]) * wo_z * 4.0 * i_dot_h * s
    return np.einsum("nt,ntc->nc", weight, f)


def _initial_phi_breaks(wi: Array, peaks: list[tuple[float, float]], panels: int) -> Array:
    phi_i = math.atan2(wi[1], wi[0])
    pts = [phi_i + 2.0 * math.pi * np.arange(panels + 1) / panels]
    if wi[2] < 0.2:  # θmax(φ) switches over a width ~ cotθi around φi ± π/2
        steps = float(wi[2]) / max(math.hypot(wi[0], wi[1]), 1e-300) * 3.0 ** np.arange(0, 40)
        steps = steps[steps < 0.4]
        for centre in (phi_i + 0.5 * math.pi, phi_i + 1.5 * math.pi):
            pts.append(centre + np.concatenate([-steps, [0.0], steps]))
    for _, phi_p in peaks:
        pts.append(phi_i + np.mod(np.array([phi_p]) - phi_i, 2.0 * math.pi))
    return np.unique(np.concatenate(pts))


def _albedo_one(brdf: BRDF, wi: Array, rtol: float, max_panels: int) -> Array:
    """Albedo of a non-delta, non-mix model for one unit incidence above the horizon: (C,)."""
    peaks = _peak_half_vectors(brdf, wi)
    b = _initial_phi_breaks(wi, peaks, 16)
    stretch = _lobe_stretch(brdf)
    if stretch is not None:  # breakpoints in β, tanβ = (ax/ay) tanφ, over one period
        ax, ay = stretch
        b = np.arctan2(ax * np.sin(b), ay * np.cos(b))
        b = np.unique(np.concatenate([b[0] + np.mod(b - b[0], 2.0 * math.pi), [b[0] + 2.0 * math.pi]]))
    lo, hi = b[:-1], b[1:]
    done = np.zeros(brdf.channels)
    for _ in range(MAX_ROUNDS):
        mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        nodes = (mid[:, None] + half[:, None] * GK_NODES).reshape(-1)
        if stretch is None:
            values = _theta_integral(brdf, wi, nodes, peaks)
        else:
            c2, s2 = np.cos(nodes) ** 2, np.sin(nodes) ** 2
            phi = np.arctan2(ay * np.sin(nodes), ax * np.cos(nodes))
            values = _theta_integral(brdf, wi, phi, peaks) * (ax * ay / (ax * ax * c2 + ay * ay * s2))[:, None]
        values = values.reshape(lo.size, 15, -1)
        kron = half[:, None] * np.einsum("k,pkc->pc", GK_WEIGHTS, values)
        gauss = half[:, None] * np.einsum("k,pkc->pc", G_WEIGHTS, values)
        err = np.abs(kron - gauss)
        total = done + kron.sum(axis=0)
        scale = np.maximum(np.abs(total), 1e-14)
        norm_err = (err / scale).max(axis=1)
        refine = norm_err > 0.5 * rtol / lo.size
        # Stop when converged (NaN stops too), or before exceeding the panel budget: at the
        # quadrature's noise floor (~1e-9 relative) more panels would not help.
        if not (norm_err.sum() > rtol) or SPLIT * int(refine.sum()) > max_panels or not refine.any():
            return np.maximum(total, 0.0) if np.all(np.isfinite(total)) else total
        done = done + kron[~refine].sum(axis=0)
        lo_r, hi_r = lo[refine], hi[refine]
        cuts = lo_r[:, None] + (hi_r - lo_r)[:, None] * np.linspace(0.0, 1.0, SPLIT + 1)
        lo, hi = cuts[:, :-1].ravel(), cuts[:, 1:].ravel()
    return np.maximum(done + kron[refine].sum(axis=0), 0.0)


def albedo(brdf: BRDF, wi: ArrayLike, rtol: float = 1e-7, max_panels: int = 1024) -> Array:
    """Directional albedo ρ(wi) = ∫ f_r(wi, wo) cosθo dωo of a BRDF (dimensionless).

    Parameters
    ----------
    brdf : BRDF
        Any model of :mod:`sim.brdf`.  Delta models return ``brdf.reflectance(wi)``.
    wi : array_like, shape (..., 3)
        Unit incidence directions (toward the light, local frame).
    rtol : float
        Target relative error of the adaptive azimuthal integration (default 1e-7); the
        polar rule is fixed and accurate to ~1e-8 for lobes of any width.
    max_panels : int
        Cap on the azimuthal panels evaluated in one refinement round (each costs 15 x ~300
        evaluations); when reached, the current estimate is returned.

    Returns
    -------
    ndarray, shape ``wi.shape[:-1] + (brdf.channels,)``
        The albedo per channel; 0 for incidences at or below the horizon.

    Raises
    ------
    DirectionError
        Bad directions (see :func:`sim.brdf.base.as_directions`).
    ParameterError
        ``rtol`` not in (0, 0.1] or ``max_panels`` < 16.
    """
    if not (0.0 < rtol <= 0.1):
        raise ParameterError(f"rtol must lie in (0, 0.1]; got {rtol!r}")
    if max_panels < 16:
        raise ParameterError(f"max_panels must be >= 16; got {max_panels!r}")
    w = as_directions(wi, "wi")
    if brdf.is_delta:
        return np.asarray(brdf.reflectance(w), dtype=np.float64)
    if isinstance(brdf, Mix):
        out = np.zeros(w.shape[:-1] + (brdf.channels,))
        for weight, comp in zip(brdf.weights, brdf.components):
            if weight > 0.0:
                out = out + weight * albedo(comp, w, rtol, max_panels)
        return out
    flat = w.reshape(-1, 3)
    out = np.zeros((flat.shape[0], brdf.channels))
    for j, v in enumerate(flat):
        if v[2] > 0.0:
            out[j] = _albedo_one(brdf, v / math.sqrt(float(v @ v)), rtol, max_panels)
    return out.reshape(w.shape[:-1] + (brdf.channels,))
