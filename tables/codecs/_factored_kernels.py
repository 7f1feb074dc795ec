"""Numba kernels of the factored microfacet codec (:mod:`tables.codecs.factored`), and the
geometry of its factor axes (angles of a pair, nodes, warps, fit samples).

Every factor is a 1-D table on an angle θ ∈ [0, π/2] (θh, θd, θi or θo), with nodes
uniform in the warped coordinate u = (θ / (π/2))^p and linear interpolation in u; p = 1/2 is
the square-root warp of the MERL layout (Matusik et al. 2003) and of Bagher et al. 2016
(Sec. 4), a smaller p crowds more nodes into a sharp lobe.

Angles of a pair are taken with ``atan2`` of a sine-like and a cosine-like length, so they
keep full relative precision at 0 and π/2:

* θi, θo: atan2(|w_xy|, w_z);
* θh: the same on the unnormalized s = wi + wo (the half vector is s / |s|);
* θd: the angle between wi and h is half the angle between wi and wo, so
  θd = atan2(|wi - wo|, |wi + wo|) (both lengths are 2 sin θd and 2 cos θd).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sim.geometry import from_half_diff
from sim.numerics import JIT, njit, prange
from tables.metrics import THETA_MAX, sample_pairs

HALF_PI = 0.5 * math.pi
#: Floor of cosθi and cosθo in the 1/(4 cosθi cosθo) of the specular term: keeps f finite
#: for directions within 1e-7 rad of the horizon (where every factor table is extrapolated).
COS_FLOOR = 1e-7
#: Largest value eval returns (float64's largest finite number): never Inf.
F_MAX = float(np.finfo(np.float64).max)


@njit(inline="always", **JIT)
def pair_angles(ix, iy, iz, ox, oy, oz):
    """(θh, θd, θi, θo, sin²ψ) of one direction pair (angles in radians; module docstring).

    ψ is the azimuth of wi about h measured from the plane of n and h (folded to [0, π/2]:
    φd up to the signs of its sine and cosine): cos ψ = (wi·b) / sinθd with b the unit
    vector of that plane normal to h, wi·b = (cosθi - cosθh cosθd) / sinθh.  sin²ψ = 0 where
    ψ is undefined (θh = 0 or θd = 0).
    """
    sx, sy, sz = ix + ox, iy + oy, iz + oz
    dx, dy, dz = ix - ox, iy - oy, iz - oz
    rho = math.sqrt(sx * sx + sy * sy)
    s_len = math.sqrt(sx * sx + sy * sy + sz * sz)
    d_len = math.sqrt(dx * dx + dy * dy + dz * dz)
    theta_h = math.atan2(rho, sz)
    theta_d = math.atan2(d_len, s_len)
    theta_i = math.atan2(math.sqrt(ix * ix + iy * iy), iz)
    theta_o = math.atan2(math.sqrt(ox * ox + oy * oy), oz)
    sin2_psi = 0.0
    if rho > 1e-12 * s_len and d_len > 1e-12:
        sin_h, cos_h, cos_d, sin_d = rho / s_len, sz / s_len, 0.5 * s_len, 0.5 * d_len
        cos_psi = (iz - cos_h * cos_d) / (sin_h * sin_d)
        sin2_psi = 1.0 - min(cos_psi * cos_psi, 1.0)
    return theta_h, theta_d, theta_i, theta_o, sin2_psi


@njit(inline="always", **JIT)
def stretched(theta_h, sin2_psi, stretch):
    """θh of an elliptical lobe: θh sqrt(cos²ψ + sin²ψ / s²); s > 1 widens the lobe across
    the plane of n and h by s (s = 1: the isotropic D(θh) of Bagher et al. 2016)."""
    return theta_h * math.sqrt(1.0 - sin2_psi * (1.0 - 1.0 / (stretch * stretch)))


@njit(inline="always", **JIT)
def hat(theta, p, n):
    """Node index k and weight t of θ on n nodes uniform in u = (θ/(π/2))^p.

    The factor's value is ``(1 - t) v[k] + t v[k + 1]``; θ outside [0, π/2] takes the edge
    node (the factor is constant past its ends).  Needs n >= 2.
    """
    x = min(max(theta / HALF_PI, 0.0), 1.0)
    if p == 1.0:  # the common warps without exp/log
        u = x
    elif p == 0.5:
        u = math.sqrt(x)
    else:
        u = math.exp(p * math.log(x)) if x > 0.0 else 0.0
    pos = u * (n - 1)
    k = min(int(pos), n - 2)
    return k, pos - k


@njit(parallel=True, **JIT)
def angles_rows(wi, wo, out):
    """out[r] = (θh, θd, θi, θo, sin²ψ) of rows (M, 3), (M, 3) -> (M, 5)."""
    for r in prange(wi.shape[0]):
        th, td, ti, to, s2 = pair_angles(wi[r, 0], wi[r, 1], wi[r, 2], wo[r, 0], wo[r, 1], wo[r, 2])
        out[r, 0] = th
        out[r, 1] = td
        out[r, 2] = ti
        out[r, 3] = to
        out[r, 4] = s2


@njit(inline="always", **JIT)
def _lerp(table, lobe, c, k, t):
    return (1.0 - t) * table[lobe, c, k] + t * table[lobe, c, k + 1]


@njit(parallel=True, **JIT)
def factored_rows(wi, wo, rho_d, d, f, g, gp, warp, out):
    """f_r of the factored model at rows (M, 3), (M, 3) into out (M, C), 1/sr.

    f_c = ρd_c/π + Σ_l D_lc(θh') F_lc(θd) G_l(θi) G'_l(θo) / (4 cosθi cosθo)
    (Bagher et al. 2016, Eq. 1, with a G' of its own for the detector side and θh' the
    :func:`stretched` θh of lobe l).

    Parameters
    ----------
    rho_d : (C,)
        Diffuse albedo per channel.
    d, f, g, gp : (L, C or 1, n) float64
        Factor tables per lobe (a channel axis of length 1 is shared by every channel).
    warp : (L, 5)
        Warp exponent p of the D, F, G and G' axes of each lobe, and its stretch s.
    """
    lobes, channels = d.shape[0], out.shape[1]
    nd, nf, ng, ngp = d.shape[2], f.shape[2], g.shape[2], gp.shape[2]
    inv_pi = 1.0 / math.pi
    for r in prange(wi.shape[0]):
        ix, iy, iz, ox, oy, oz = wi[r, 0], wi[r, 1], wi[r, 2], wo[r, 0], wo[r, 1], wo[r, 2]
        if not (iz > 0.0 and oz > 0.0):
            for c in range(channels):
                out[r, c] = 0.0
            continue
        th, td, ti, to, s2 = pair_angles(ix, iy, iz, ox, oy, oz)
        geo = 0.25 / (max(iz, COS_FLOOR) * max(oz, COS_FLOOR))
        for c in range(channels):
            out[r, c] = rho_d[c] * inv_pi
        for lobe in range(lobes):
            kd, tdw = hat(stretched(th, s2, warp[lobe, 4]), warp[lobe, 0], nd)
            kf, tfw = hat(td, warp[lobe, 1], nf)
            kg, tgw = hat(ti, warp[lobe, 2], ng)
            kp, tpw = hat(to, warp[lobe, 3], ngp)
            for c in range(channels):
                cd = c if d.shape[1] > 1 else 0
                cf = c if f.shape[1] > 1 else 0
                cg = c if g.shape[1] > 1 else 0
                cp = c if gp.shape[1] > 1 else 0
                # (G G') as one product, so swapping wi and wo with G' = G is bit-exact
                v = (_lerp(d, lobe, cd, kd, tdw) * _lerp(f, lobe, cf, kf, tfw)) * (
                    _lerp(g, lobe, cg, kg, tgw) * _lerp(gp, lobe, cp, kp, tpw))
                out[r, c] += v * geo
        for c in range(channels):
            out[r, c] = min(out[r, c], F_MAX)


@njit(**JIT)
def hat_rows(theta, p, n, k_out, t_out):
    """:func:`hat` over an array: θ (M,) -> node indices k_out (M,) int64 and weights t_out (M,)."""
    for r in range(theta.shape[0]):
        k, t = hat(theta[r], p, n)
        k_out[r] = k
        t_out[r] = t


# ------------------------------------------------- numpy views of the factor axes
def angles_of(wi: NDArray, wo: NDArray) -> NDArray[np.float64]:
    """(θh, θd, θi, θo, sin²ψ) of direction rows (M, 3), (M, 3) -> (M, 5), radians."""
    out = np.empty((wi.shape[0], 5))
    angles_rows(np.ascontiguousarray(wi, dtype=np.float64), np.ascontiguousarray(wo, dtype=np.float64), out)
    return out


def hats(theta: NDArray, p: float, n: int) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Node index and weight of every θ on n nodes with warp exponent p (see ``hat``)."""
    k, t = np.empty(theta.shape[0], dtype=np.int64), np.empty(theta.shape[0])
    hat_rows(np.ascontiguousarray(theta), float(p), int(n), k, t)
    return k, t


def node_angles(n: int, p: float) -> NDArray[np.float64]:
    """Physical angles (rad) of n nodes uniform in u = (θ/(π/2))^p: θ_k = (π/2) (k/(n-1))^(1/p)."""
    return HALF_PI * np.linspace(0.0, 1.0, n) ** (1.0 / p)


def half_width(d_row: NDArray, p: float) -> float:
    """θ (rad) where a D table (n,) on warp p first falls to half its largest value."""
    theta = node_angles(d_row.size, p)
    fine = np.linspace(0.0, HALF_PI, 2048)
    k, t = hats(fine, p, d_row.size)
    d = (1.0 - t) * d_row[k] + t * d_row[k + 1]
    top = int(np.argmax(d))
    below = np.nonzero(d[top:] <= 0.5 * d[top])[0]
    return float(fine[top + below[0]]) if below.size else float(theta[-1])


def lobe_warp(width: float) -> float:
    """Warp exponent putting a quarter of the θh nodes within two half-widths of the peak:
    (2 θ½ / (π/2))^p = 1/4, clipped to [0.2, 1] (p = 1/2 for θ½ = 0.05 rad); rounded to a
    float16 value, so that it is stored exactly at either precision."""
    x = min(max(2.0 * width / HALF_PI, 1e-6), 0.99)
    return float(np.float16(np.clip(math.log(0.25) / math.log(x), 0.2, 1.0)))


def _half_diff_density(theta_h: NDArray, theta_d: NDArray) -> NDArray[np.float64]:
    """Solid-angle density (1/sr²) of pairs with √(θh/(π/2)), φh, θd, φd uniform.

    In the coordinates the density is 1/(π u) · 2/π · 1/(2π)² (u = √(θh/(π/2))), and
    dωi dωo = 4 cosθd sinθh sinθd dθh dφh dθd dφd (Rusinkiewicz 1998's change of variables).
    """
    u = np.sqrt(np.maximum(theta_h, 0.0) / (0.5 * math.pi))
    coord = 2.0 / (math.pi ** 2 * 4.0 * math.pi ** 2 * np.maximum(u, 1e-300))
    jac = 4.0 * np.cos(theta_d) * np.sin(theta_h) * np.sin(theta_d)
    return coord / np.maximum(jac, 1e-300)


def fit_samples(n: int, seed: int = 0, theta_max: float = THETA_MAX) -> tuple[NDArray, NDArray, NDArray]:
    """Direction pairs for a fit, and the importance weight of each for the metric's measure.

    Half the pairs are uniform in solid angle over the θ < ``theta_max`` caps (density
    p_a = 1/A², A the cap's solid angle: the measure of :func:`tables.metrics.sample_pairs`);
    half have √(θh/(π/2)), φh, θd, φd uniform (:func:`_half_diff_density`, truncated to the
    caps), so a sharp specular lobe is sampled densely.  Each pair's weight is p_a over the
    mixture density, so weighted sums over the pairs estimate integrals over the caps.

    Returns
    -------
    wi, wo : (m, 3) unit directions, m <= n (pairs of the second kind outside the caps dropped)
    weight : (m,) importance weights, dimensionless
    """
    half = max(n // 2, 1)
    wi_a, wo_a = sample_pairs(half, seed, theta_max)
    rng = np.random.default_rng(seed + 7919)
    th = 0.5 * math.pi * rng.uniform(0.0, 1.0, half) ** 2
    wi_b, wo_b = from_half_diff(th, rng.uniform(0.0, 2 * math.pi, half), rng.uniform(0.0, 0.5 * math.pi, half),
                                rng.uniform(0.0, 2 * math.pi, half))
    cos_max = math.cos(theta_max)
    keep = (wi_b[:, 2] > cos_max) & (wo_b[:, 2] > cos_max)
    accept = max(float(keep.mean()), 1.0 / half)
    wi, wo = np.concatenate([wi_a, wi_b[keep]]), np.concatenate([wo_a, wo_b[keep]])
    ang = angles_of(wi, wo)
    p_a = 1.0 / (2.0 * math.pi * (1.0 - cos_max)) ** 2
    n_a, n_b = wi_a.shape[0], int(keep.sum())
    mixture = (n_a * p_a + n_b * _half_diff_density(ang[:, 0], ang[:, 1]) / accept) / (n_a + n_b)
    return wi, wo, p_a / mixture
