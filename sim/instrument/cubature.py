"""Cone averages of a BRDF over the beam divergence and the detector aperture.

The instrument measures the average of f_r(wi', wo') over wi' in the beam cone (half-angle
δb around wi, uniform in solid angle) and wo' in the aperture cone (δd around wo).  The
average is computed adaptively, in vectorized passes over all readings, by a sequence of
rules; a reading stops at the first level that agrees with the previous one to
``rtol * max|Q| + atol`` (maximum over channels):

* level 1: two degree-3 rules of the additive ("cut-HDMR", Rabitz & Aliş, J. Math. Chem.
  25, 1999, Eq. 10) form Q = f(wi, wo) + Σ_cones [R_cone - f(wi, wo)], where R_cone is a cap
  rule in one cone with the other direction at its axis: R = mean of 4 points on the ring
  u = 1/2 (ψ = 0°, 90°, ...), and R' = 2 mean(ring u = 1/4, ψ = 45°, 135°, ...) - f(centre).
  Both integrate polynomials of degree 3 in the cone's tangent coordinates to O(δ⁴) (the
  ring radius makes the quadratic moment exact: ⟨u⟩ = 1/2 over the cap); they differ in
  their degree-4 errors, so |Q - Q'| estimates the error of Q (an embedded pair, in the
  spirit of Gauss-Kronrod).  Where the lobe is wide compared with the cones the reading
  stops here: 17 evaluations (9 with a collimated beam), the centre one included;
* level "uniform" (off the specular cone only): beam cap rule (2 x 6) x aperture cap rule
  (3 x 10), compared with Q;
* levels 2-4: a product of a beam-cap rule and a *graded* aperture rule in polar
  coordinates about the aperture point q closest to the mirror direction of each beam
  ray, with geometric radial panels (ratio 4, down to 1e-6 of the cap) of Gauss-Legendre
  nodes: the hp-graded mesh that resolves a point peak of any width (Schwab, *p- and
  hp-Finite Element Methods*, 1998, Sec. 4.5) -- here the specular peak of a sharp lobe.

Where the reflected beam cone overlaps the aperture, a lobe may be sharper than the cones
while looking flat at the level-1 points, so those readings always go on to level 2 or
beyond.  Lobes that are sharp away from the specular direction are resolved only as far
as the rules reach; a reading that does not converge by level 4 is marked unresolved.

The cap rules use u = (1 - cos ρ)/(1 - cos δ) ∈ [0, 1] (uniform in solid angle) and the
azimuth ψ; directions are built in the orthonormal basis of Frisvad (J. Graphics Tools 16,
2012) as revised by Duff et al. (JCGT 6(1), 2017, Listing 3).

Delta models (``is_delta``) are measured by the overlap of the reflected beam cone with
the aperture: the fraction of the beam flux entering the aperture is the area of the
intersection of two spherical caps over the beam cap's area (Tovchigrechko & Vakser,
Protein Science 10, 2001, Eq. 2), and the equivalent cone-averaged BRDF is
R κ / (cosθo Ω_d).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sim.numerics import JIT, njit, prange, threads_for

#: Radial panel edges of the graded aperture rule, as fractions of the ray's extent.
PANEL_EDGES = np.concatenate([[0.0], 4.0 ** -np.arange(10, -1, -1.0)])
#: (beam radial nodes, beam azimuths, aperture Gauss nodes per panel, aperture azimuths).
LEVELS = {2: (2, 6, 3, 8), 3: (2, 8, 5, 12), 4: (3, 8, 8, 16)}
#: (radial nodes, azimuths) of the uniform product level tried first off the specular cone.
UNIFORM_BEAM, UNIFORM_APERTURE = (2, 6), (3, 10)
#: Readings per vectorized pass of the refinement levels (bounds the memory).
CHUNK = 256


@njit(inline="always", **JIT)
def _basis(cx, cy, cz):
    """Components of t1, t2 with (t1, t2, c) orthonormal (Duff et al. 2017, Listing 3)."""
    sign = 1.0 if cz >= 0.0 else -1.0
    a = -1.0 / (sign + cz)
    b = cx * cy * a
    return 1.0 + sign * cx * cx * a, sign * b, -sign * cx, b, sign + cy * cy * a, -cy


@njit(parallel=True, **JIT)
def _cap_points(centers, half_angle, u, psi, out):
    """Directions ``out[m, k]`` at reference nodes (u_k, ψ_k) of the cap around centers[m]."""
    h = 2.0 * math.sin(0.5 * half_angle) ** 2  # 1 - cos δ
    for m in prange(centers.shape[0]):
        cx, cy, cz = centers[m, 0], centers[m, 1], centers[m, 2]
        ax, ay, az, bx, by, bz = _basis(cx, cy, cz)
        for k in range(u.shape[0]):
            one_minus = u[k] * h
            cos_r = 1.0 - one_minus
            sin_r = math.sqrt(max(one_minus * (2.0 - one_minus), 0.0))
            cp, sp = math.cos(psi[k]), math.sin(psi[k])
            out[m, k, 0] = cos_r * cx + sin_r * (cp * ax + sp * bx)
            out[m, k, 1] = cos_r * cy + sin_r * (cp * ay + sp * by)
            out[m, k, 2] = cos_r * cz + sin_r * (cp * az + sp * bz)


@njit(parallel=True, **JIT)
def _graded_points(rays, centers, half_angle, nodes, weights, n_psi, edges, out, w_out):
    """Graded polar rule of the aperture cap for each beam ray.

    ``rays[m]`` is a beam direction, ``centers[m]`` the aperture axis; the polar origin is
    the cap point q closest to the mirror direction of the ray.  ``out[m, p]`` receives the
    directions and ``w_out[m, p]`` the weights (they sum to about 1: the cap average).
    """
    hav_cap = math.sin(0.5 * half_angle) ** 2
    area = 4.0 * math.pi * math.sin(0.5 * half_angle) ** 2
    n_gl = nodes.shape[0]
    n_panel = edges.shape[0] - 1
    for m in prange(rays.shape[0]):
        cx, cy, cz = centers[m, 0], centers[m, 1], centers[m, 2]
        px, py, pz = -rays[m, 0], -rays[m, 1], rays[m, 2]
        dot = min(max(px * cx + py * cy + pz * cz, -1.0), 1.0)
        tx, ty, tz = px - dot * cx, py - dot * cy, pz - dot * cz
        tn = math.sqrt(tx * tx + ty * ty + tz * tz)
        dist = math.atan2(tn, dot)
        if dist > half_angle and tn > 0.0:
            dist = half_angle * (1.0 - 1e-12)
            c_r, s_r = math.cos(dist), math.sin(dist) / tn
            qx, qy, qz = c_r * cx + s_r * tx, c_r * cy + s_r * ty, c_r * cz + s_r * tz
        else:
            qx, qy, qz = px, py, pz
        # A cos ρ + B sin ρ = cos δ with A = cos d; in t = tan(ρ/2):
        # (A + cos δ) t² - 2 B t - (A - cos δ) = 0, with A ∓ cos δ from haversines.
        # From the stored vectors (not from ``dist``), so that the rule covers exactly the
        # cap even when q and c are closer than float64 resolves their angle.
        dx, dy, dz = cx - qx, cy - qy, cz - qz
        hav_q = 0.25 * (dx * dx + dy * dy + dz * dz)
        minus = 2.0 * (hav_cap - hav_q)
        plus = 2.0 - 2.0 * (hav_cap + hav_q)
        ax, ay, az, bx, by, bz = _basis(qx, qy, qz)
        p = 0
        for j in range(n_psi):
            cp, sp = math.cos(2.0 * math.pi * (j + 0.5) / n_psi), math.sin(2.0 * math.pi * (j + 0.5) / n_psi)
            ex, ey, ez = cp * ax + sp * bx, cp * ay + sp * by, cp * az + sp * bz
            b = ex * dx + ey * dy + ez * dz  # e·c, as e ⟂ q
            root = math.sqrt(max(b * b + plus * minus, 0.0))
            t = (b + root) / plus if b >= 0.0 else (minus / (root - b) if root - b > 0.0 else 0.0)
            reach = 2.0 * math.atan(max(t, 0.0))
            for i in range(n_panel):
                lo, hi = reach * edges[i], reach * edges[i + 1]
                for g in range(n_gl):
                    rho = lo + (hi - lo) * nodes[g]
                    sr, cr = math.sin(rho), math.cos(rho)
                    out[m, p, 0] = cr * qx + sr * ex
                    out[m, p, 1] = cr * qy + sr * ey
                    out[m, p, 2] = cr * qz + sr * ez
                    w_out[m, p] = weights[g] * (hi - lo) * sr * (2.0 * math.pi / n_psi) / area
                    p += 1


def gauss01(n: int) -> tuple[NDArray, NDArray]:
    """Gauss-Legendre nodes and weights on [0, 1]."""
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w


def cap_rule(n_radial: int, n_azimuth: int) -> tuple[NDArray, NDArray, NDArray]:
    """Reference nodes (u, ψ) and weights (sum 1) of the product cap rule."""
    x, w = gauss01(n_radial)
    psi = 2.0 * math.pi * (np.arange(n_azimuth) + 0.5) / n_azimuth
    u = np.repeat(x, n_azimuth)
    return u, np.tile(psi, n_radial), np.repeat(w, n_azimuth) / n_azimuth


def cap_points(centers: NDArray, half_angle: float, u: NDArray, psi: NDArray) -> NDArray:
    """Directions ``(M, K, 3)`` at cap reference nodes around ``centers`` ``(M, 3)``."""
    out = np.empty((centers.shape[0], u.shape[0], 3))
    with threads_for(out.shape[0]):
        _cap_points(np.ascontiguousarray(centers), float(half_angle), u, psi, out)
    return out


def _evaluate(sample, wi: NDArray, wo: NDArray) -> NDArray:
    """``sample.eval`` on matching ``(..., 3)`` arrays, as ``(..., C)`` float64."""
    shape = wi.shape[:-1]
    f = np.asarray(sample.eval(wi.reshape(-1, 3), wo.reshape(-1, 3)), dtype=np.float64)
    return f.reshape(shape + (f.shape[-1],))


def _cross_rule(sample, wi: NDArray, wo: NDArray, beam: float, aperture: float) -> tuple[NDArray, NDArray, int]:
    """The two level-1 estimates ``(N, C)`` (see the module docstring) and the points used."""
    rings = ((np.full(4, 0.5), 0.5 * math.pi * np.arange(4)), (np.full(4, 0.25), 0.5 * math.pi * (np.arange(4) + 0.5)))
    pairs_i, pairs_o = [wi[:, None]], [wo[:, None]]
    for half, centre, other, lst_c, lst_o in ((beam, wi, wo, pairs_i, pairs_o), (aperture, wo, wi, pairs_o, pairs_i)):
        if half > 0.0:
            for u, psi in rings:
                lst_c.append(cap_points(centre, half, u, psi))
                lst_o.append(np.broadcast_to(other[:, None], (other.shape[0], 4, 3)))
    f = _evaluate(sample, np.concatenate(pairs_i, axis=1), np.concatenate(pairs_o, axis=1))
    f0 = f[:, 0]
    q1, q1b = f0.copy(), f0.copy()
    for j in range((f.shape[1] - 1) // 8):
        q1 += f[:, 1 + 8 * j : 5 + 8 * j].mean(axis=1) - f0
        q1b += 2.0 * (f[:, 5 + 8 * j : 9 + 8 * j].mean(axis=1) - f0)
    return q1, q1b, f.shape[1]


def _graded_rule(sample, wi: NDArray, wo: NDArray, beam: float, aperture: float, level: int) -> tuple[NDArray, int]:
    """Level-2..4 estimate ``(N, C)`` and the points per reading."""
    nb_r, nb_psi, n_gl, n_psi = LEVELS[level]
    n = wi.shape[0]
    if beam > 0.0:
        u, psi, wb = cap_rule(nb_r, nb_psi)
        rays = cap_points(wi, beam, u, psi)
    else:
        rays, wb = wi[:, None], np.ones(1)
    kb = rays.shape[1]
    nodes, weights = gauss01(n_gl)
    npts = n_psi * (PANEL_EDGES.size - 1) * n_gl
    flat_rays = np.ascontiguousarray(rays.reshape(-1, 3))
    centers = np.ascontiguousarray(np.repeat(wo, kb, axis=0))
    dirs = np.empty((n * kb, npts, 3))
    w = np.empty((n * kb, npts))
    with threads_for(dirs.shape[0]):
        _graded_points(flat_rays, centers, float(aperture), nodes, weights, n_psi, PANEL_EDGES, dirs, w)
    f = _evaluate(sample, np.ascontiguousarray(np.broadcast_to(flat_rays[:, None], dirs.shape)), dirs)
    inner = (f * w[..., None]).sum(axis=1).reshape(n, kb, -1)
    return (inner * wb[None, :, None]).sum(axis=1), kb * npts


def _uniform_rule(sample, wi: NDArray, wo: NDArray, beam: float, aperture: float) -> tuple[NDArray, int]:
    """Product of cap rules: beam (2 x 6) x aperture (3 x 10), estimate ``(N, C)`` and points."""
    if beam > 0.0:
        u, psi, wb = cap_rule(*UNIFORM_BEAM)
        rays = cap_points(wi, beam, u, psi)
    else:
        rays, wb = wi[:, None], np.ones(1)
    u, psi, wd = cap_rule(*UNIFORM_APERTURE)
    dirs = cap_points(wo, aperture, u, psi)
    shape = (wi.shape[0], rays.shape[1], dirs.shape[1], 3)
    f = _evaluate(sample, np.ascontiguousarray(np.broadcast_to(rays[:, :, None], shape)),
                  np.ascontiguousarray(np.broadcast_to(dirs[:, None], shape)))
    inner = (f * wd[None, None, :, None]).sum(axis=2)
    return (inner * wb[None, :, None]).sum(axis=1), shape[1] * shape[2]


def _agree(a: NDArray, b: NDArray, rtol: float, atol: float) -> NDArray[np.bool_]:
    return np.max(np.abs(a - b), axis=-1) <= rtol * np.max(np.abs(a), axis=-1) + atol


def mirror_overlaps(wi: NDArray, wo: NDArray, beam: float, aperture: float) -> NDArray[np.bool_]:
    """True where the mirror image of the beam cone reaches into the aperture cone."""
    mirror = wi * np.array([-1.0, -1.0, 1.0])
    cross = np.linalg.norm(np.cross(mirror, wo), axis=-1)
    return np.arctan2(cross, np.einsum("ni,ni->n", mirror, wo)) <= beam + aperture


def cone_average(
    sample, wi: NDArray, wo: NDArray, beam: float, aperture: float, rtol: float, atol: float
) -> tuple[NDArray, NDArray, NDArray]:
    """Adaptive average of ``sample.eval`` over the beam and aperture cones.

    Parameters
    ----------
    sample : object with ``eval(wi, wo)``
    wi, wo : ndarray, shape (N, 3)
        Sample-frame cone axes (unit vectors).
    beam, aperture : float
        Half-angles δb >= 0 and δd >= 0 (rad).
    rtol, atol : float
        Accuracy target (relative; absolute in 1/sr).

    Returns
    -------
    average : ndarray, shape (N, C)
        Cone-averaged f_r (1/sr).
    points : ndarray of int, shape (N,)
        BRDF evaluations used per reading.
    unresolved : ndarray of bool, shape (N,)
        True where level 4 still disagreed with level 3.
    """
    n = wi.shape[0]
    if beam == 0.0 and aperture == 0.0:
        return _evaluate(sample, wi, wo), np.ones(n, dtype=np.int64), np.zeros(n, dtype=bool)
    best, other, k1 = _cross_rule(sample, wi, wo, beam, aperture)
    points = np.full(n, k1, dtype=np.int64)
    overlap = mirror_overlaps(wi, wo, beam, aperture)
    todo = ~_agree(best, other, rtol, atol) | overlap
    uniform = todo & ~overlap
    _refine(lambda a, b: _uniform_rule(sample, a, b, beam, aperture), wi, wo, uniform, best, points, todo, rtol, atol)
    for level in (2, 3, 4):
        _refine(lambda a, b: _graded_rule(sample, a, b, beam, aperture, level), wi, wo, todo.copy(), best, points,
                todo, rtol, atol)
    return best, points, todo


def _refine(rule, wi, wo, which, best, points, todo, rtol, atol) -> None:
    """Apply ``rule`` to the readings in ``which`` in chunks; update the estimates in place
    and clear ``todo`` where the new estimate agrees with the previous one."""
    idx_all = np.flatnonzero(which)
    for start in range(0, idx_all.size, CHUNK):
        idx = idx_all[start : start + CHUNK]
        q, k = rule(wi[idx], wo[idx])
        done = _agree(q, best[idx], rtol, atol)
        best[idx] = q
        points[idx] += k
        todo[idx[done]] = False


def cap_intersection(r1: float, r2: float, d: NDArray) -> NDArray[np.float64]:
    """Solid angle (sr) common to two caps of half-angles r1, r2 whose axes are d apart.

    Tovchigrechko & Vakser (2001), Eq. 2, with 1 - cos x = 2 sin²(x/2) in the numerators; for
    r1 + r2 < 1e-3 rad the planar lens area (relative error < 1e-6) replaces it, as the
    spherical excess π - t0 - t1 - t2 would cancel there.
    """
    d = np.asarray(d, dtype=np.float64)
    small = min(r1, r2)
    full = 4.0 * math.pi * math.sin(0.5 * small) ** 2
    out = np.where(d <= abs(r1 - r2), full, 0.0)
    part = (d > abs(r1 - r2)) & (d < r1 + r2)
    if not np.any(part):
        return out
    dd = d[part]
    if r1 + r2 < 1e-3:
        a1 = r1 * r1 * np.arccos(np.clip((dd * dd + r1 * r1 - r2 * r2) / (2 * dd * r1), -1, 1))
        a2 = r2 * r2 * np.arccos(np.clip((dd * dd + r2 * r2 - r1 * r1) / (2 * dd * r2), -1, 1))
        tri = 0.5 * np.sqrt(np.maximum((-dd + r1 + r2) * (dd + r1 - r2) * (dd - r1 + r2) * (dd + r1 + r2), 0.0))
        out[part] = a1 + a2 - tri
        return out
    # 1 - cos x = 2 hav(x) keeps the numerators free of cancellation.
    h1, h2, hd = math.sin(0.5 * r1) ** 2, math.sin(0.5 * r2) ** 2, np.sin(0.5 * dd) ** 2
    s1, s2, sd = math.sin(r1), math.sin(r2), np.sin(dd)
    t0 = np.arccos(np.clip(2.0 * (h1 + h2 - hd - 2.0 * h1 * h2) / (s1 * s2), -1, 1))
    t1 = np.arccos(np.clip(2.0 * (hd + h1 - h2 - 2.0 * hd * h1) / (sd * s1), -1, 1))
    t2 = np.arccos(np.clip(2.0 * (hd + h2 - h1 - 2.0 * hd * h2) / (sd * s2), -1, 1))
    out[part] = 2.0 * ((math.pi - t0 - t1 - t2) + 2.0 * h1 * t1 + 2.0 * h2 * t2)
    return out


def delta_average(sample, wi: NDArray, wo: NDArray, beam: float, aperture: float) -> NDArray:
    """Equivalent cone-averaged f_r ``(N, C)`` of a delta model: R κ / (cosθo Ω_d)."""
    refl = np.asarray(sample.reflectance(wi), dtype=np.float64)
    spec = np.asarray(sample.specular_direction(wi), dtype=np.float64)
    cross = np.linalg.norm(np.cross(spec, wo), axis=-1)
    d = np.arctan2(cross, np.einsum("ni,ni->n", spec, wo))
    omega_d = 4.0 * math.pi * math.sin(0.5 * aperture) ** 2
    if beam > 0.0:
        kappa = cap_intersection(beam, aperture, d) / (4.0 * math.pi * math.sin(0.5 * beam) ** 2)
    else:
        kappa = (d <= aperture).astype(np.float64)
    cos_o = np.maximum(wo[:, 2], 1e-300)
    return refl * (kappa / (cos_o * omega_d))[:, None] * (wo[:, 2] > 0.0)[:, None]
