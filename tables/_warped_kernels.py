"""Numerics of the adaptive (VNDF-warped) parameterization: building what the reader evaluates.

Dupuy & Jakob 2018, "An Adaptive Parameterization for Efficient Material Acquisition and
Rendering", ACM TOG 37(6).  Coordinates are those of :mod:`tables.formats.rgl`: a direction
of polar angle θ and azimuth φ has unit coordinates u = (sqrt(θ/(π/2)), (φ + π)/(2π)), so the
solid angle is dω = 2π² u_x sin θ du_x du_y (the Jacobian of the map, which the format's
sampling density also divides by).

* :func:`warp_sample` is the forward map of the piecewise-bilinear 2-D warp, unit square ->
  domain, whose inverse is :func:`tables.formats._rgl_kernels.warp_invert` (Sec. 5);
* :func:`node_rows` gives, for every unit-square node of every incident slice, the incident
  direction, the outgoing direction wo = 2 (wi·h) h - wi of the sampled half vector h, and
  the factor D(h) / (4 σ(wi)) the format multiplies stored values by (Sec. 6);
* :func:`ndf_quadrature` and :func:`projected_area` integrate a tabulated NDF:
  ∫ D(h) cos θh dωh (which must be 1) and σ(w) = ∫ D(h) max(0, h·w) dωh (Sec. 4);
  :func:`sigma_table` and :func:`vndf_table` tabulate σ and the visible NDF;
* :func:`check_ndf` refuses an NDF a warp cannot be built from, :func:`model_ndf` samples a
  microfacet model's D, :func:`recover_ndf` recovers D from retro-reflection (Sec. 4).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.brdf.base import BRDF
from sim.brdf.microfacet import Distribution
from sim.numerics import JIT, njit, prange
from tables.errors import TableError
from tables.formats._rgl_kernels import blend, warp_eval

HALF_PI = 0.5 * math.pi
#: |∫ D(h) cos θh dωh - 1| allowed for a tabulated NDF a warp is built from.
NDF_TOLERANCE = 1e-3
#: Polar angle at which a node on the horizon (θ = π/2) is measured: f_r is 0 on the horizon
#: itself by convention, so the slice (or NDF node) takes its limit from above.
GRAZING = 0.5 * math.pi - 1e-6


@njit(inline="always", **JIT)
def _linear_density_root(a, b, t):
    """f ∈ [0, 1] with f (a + f (b - a) / 2) = t: the CDF of a density linear from a to b.

    Written 2t / (a + sqrt(a² + 2 (b - a) t)), the root of the quadratic without the
    cancellation of (-a + sqrt(...)) / (b - a) when a ≈ b.
    """
    den = a + math.sqrt(max(a * a + 2.0 * (b - a) * t, 0.0))
    f = 2.0 * t / den if den > 0.0 else 0.0
    return min(max(f, 0.0), 1.0)


@njit(inline="always", **JIT)
def _row_search(marg, base, sp, st, wp, wt, height, y):
    """Largest row i in [0, height-2] whose blended marginal CDF is <= y."""
    a, b = 0, height - 1
    while b - a > 1:
        m = (a + b) >> 1
        if blend(marg, base, sp, st, wp, wt, m) <= y:
            a = m
        else:
            b = m
    return a


@njit(inline="always", **JIT)
def _column_search(cond, base, sp, st, wp, wt, row, width, fy, x):
    """Largest column i in [0, width-2] whose conditional CDF (rows row, row+1 at fy) is <= x."""
    a, b = 0, width - 1
    while b - a > 1:
        m = (a + b) >> 1
        c = (1.0 - fy) * blend(cond, base, sp, st, wp, wt, row + m) + fy * blend(cond, base, sp, st, wp, wt, row + width + m)
        if c <= x:
            a = m
        else:
            b = m
    return a


@njit(inline="always", **JIT)
def warp_sample(data, marg, cond, base, sp, st, wp, wt, height, width, sx, sy):
    """Domain point (x, y) ∈ [0, 1]² that the bilinear warp sends the unit-square point (sx, sy) to.

    The marginal CDF in y is inverted first, then the conditional CDF in x on the row blend
    at the found y; each cell's density is linear along the searched axis, so each step is
    the root of a quadratic (Dupuy & Jakob 2018, Sec. 5).  ``warp_invert(warp_sample(s)) = s``.
    """
    iy = _row_search(marg, base, sp, st, wp, wt, height, sy)
    r0 = blend(cond, base, sp, st, wp, wt, iy * width + width - 1)
    r1 = blend(cond, base, sp, st, wp, wt, (iy + 1) * width + width - 1)
    fy = _linear_density_root(r0, r1, sy - blend(marg, base, sp, st, wp, wt, iy))
    target = sx * ((1.0 - fy) * r0 + fy * r1)
    row = iy * width
    ix = _column_search(cond, base, sp, st, wp, wt, row, width, fy, target)
    i = row + ix
    below = (1.0 - fy) * blend(cond, base, sp, st, wp, wt, i) + fy * blend(cond, base, sp, st, wp, wt, i + width)
    c0 = (1.0 - fy) * blend(data, base, sp, st, wp, wt, i) + fy * blend(data, base, sp, st, wp, wt, i + width)
    c1 = (1.0 - fy) * blend(data, base, sp, st, wp, wt, i + 1) + fy * blend(data, base, sp, st, wp, wt, i + width + 1)
    fx = _linear_density_root(c0, c1, target - below)
    return (ix + fx) / (width - 1), (iy + fy) / (height - 1)


@njit(parallel=True, **JIT)
def node_rows(theta_nodes, phi_nodes, isotropic, ndf, nh, nw, sigma, gh, gw, vndf, marg, cond, vh, vw,
              sh, sw, wi, wo, factor):
    """Directions and Jacobian factor at the sh x sw unit-square nodes of every incident slice.

    ``theta_nodes`` (T,) and ``phi_nodes`` (P,) are the incident angles at which the slices
    are measured (radians); ``wi``, ``wo`` (P·T·sh·sw, 3) and ``factor`` (P·T·sh·sw,) are
    written in C order of (phi, theta, y, x), node (x, y) = (j/(sw-1), k/(sh-1)).
    ``factor`` = D(h)/(4 σ(wi)) from the tabulated grids, as the format evaluates it.
    """
    n_t = theta_nodes.shape[0]
    for s in prange(phi_nodes.shape[0] * n_t):
        p, t = s // n_t, s % n_t
        ti, pi_ = theta_nodes[t], phi_nodes[p]
        ix, iy, iz = math.sin(ti) * math.cos(pi_), math.sin(ti) * math.sin(pi_), math.cos(ti)
        ui_x = math.sqrt(ti / HALF_PI)
        ui_y = (pi_ + math.pi) / (2.0 * math.pi)
        g = warp_eval(sigma, 0, 0, 0, 0.0, 0.0, gh, gw, ui_x, ui_y)
        for k in range(sh):
            for j in range(sw):
                r = (s * sh + k) * sw + j
                ux, uy = warp_sample(vndf, marg, cond, s, 0, 0, 0.0, 0.0, vh, vw, j / (sw - 1.0), k / (sh - 1.0))
                tm = ux * ux * HALF_PI
                pm = (2.0 * uy - 1.0) * math.pi + (pi_ if isotropic else 0.0)
                hx, hy, hz = math.sin(tm) * math.cos(pm), math.sin(tm) * math.sin(pm), math.cos(tm)
                c = 2.0 * (ix * hx + iy * hy + iz * hz)
                wi[r, 0], wi[r, 1], wi[r, 2] = ix, iy, iz
                wo[r, 0], wo[r, 1], wo[r, 2] = c * hx - ix, c * hy - iy, c * hz - iz
                d = warp_eval(ndf, 0, 0, 0, 0.0, 0.0, nh, nw, ux, uy)
                factor[r] = d / (4.0 * g) if g > 0.0 else 0.0


@njit(parallel=True, **JIT)
def grid_values(arr, height, width, u, out):
    """Bilinear values of an unconditioned (1, height·width) grid at unit points u (M, 2)."""
    for r in prange(u.shape[0]):
        out[r] = warp_eval(arr, 0, 0, 0, 0.0, 0.0, height, width, u[r, 0], u[r, 1])


@njit(parallel=True, **JIT)
def projected_area(h, a, w, out):
    """σ(w_k) = Σ_q a_q max(0, h_q·w_k): the quadrature of ∫ D(h) max(0, h·w) dωh (Sec. 4)."""
    for k in prange(w.shape[0]):
        wx, wy, wz = w[k, 0], w[k, 1], w[k, 2]
        acc = 0.0
        for q in range(h.shape[0]):
            acc += a[q] * max(h[q, 0] * wx + h[q, 1] * wy + h[q, 2] * wz, 0.0)
        out[k] = acc


def unit_to_direction(u: NDArray, phi_offset: NDArray | float = 0.0) -> NDArray[np.float64]:
    """Directions at unit coordinates: ``(..., 2) -> (..., 3)``, θ = u_x² π/2, φ = (2 u_y - 1) π + offset."""
    theta = np.square(u[..., 0]) * HALF_PI
    phi = (2.0 * u[..., 1] - 1.0) * math.pi + phi_offset
    s = np.sin(theta)
    return np.stack([s * np.cos(phi), s * np.sin(phi), np.cos(theta)], axis=-1)


def node_units(height: int, width: int) -> NDArray[np.float64]:
    """Unit coordinates of the nodes of a height x width grid, ``(height, width, 2)`` (x along width)."""
    uy, ux = np.meshgrid(np.linspace(0.0, 1.0, height), np.linspace(0.0, 1.0, width), indexing="ij")
    return np.stack([ux, uy], axis=-1)


def ndf_quadrature(ndf: NDArray, points_per_cell: int = 4, n_phi: int = 256) -> tuple[NDArray, NDArray]:
    """Quadrature of a tabulated NDF (H, W): half vectors h_q (Q, 3) and weights a_q (Q,) in 1/sr · sr.

    ∫ g(h) D(h) dωh ≈ Σ_q a_q g(h_q), with D bilinear in u as the format evaluates it:
    Gauss-Legendre with ``points_per_cell`` points in each of the W - 1 cells of u_x (D is
    linear there, the Jacobian u_x sin θ smooth), and the midpoint rule with at least
    ``n_phi`` points (and 4 per cell) over u_y, whose integrands are periodic.
    """
    height, width = ndf.shape
    x, wx = np.polynomial.legendre.leggauss(points_per_cell)
    cells = np.arange(width - 1)[:, None]
    ux = ((cells + 0.5 * (x + 1.0)) / (width - 1)).ravel()
    wux = np.broadcast_to(0.5 * wx / (width - 1), (width - 1, points_per_cell)).ravel()
    m = max(n_phi, 4 * (height - 1))
    uy = (np.arange(m) + 0.5) / m
    u = np.stack(np.meshgrid(ux, uy, indexing="ij"), axis=-1).reshape(-1, 2)
    d = np.empty(u.shape[0])
    grid_values(np.ascontiguousarray(ndf, dtype=np.float64).reshape(1, -1), height, width, u, d)
    jac = 2.0 * math.pi ** 2 * u[:, 0] * np.sin(np.square(u[:, 0]) * HALF_PI)
    a = d * jac * np.repeat(wux, m) / m
    return unit_to_direction(u), a


def sigma_table(ndf: NDArray, shape: tuple[int, int]) -> NDArray[np.float64]:
    """σ(w) = ∫ D(h) max(0, h·w) dωh at the nodes of a ``shape`` grid of incident unit coordinates."""
    h, a = ndf_quadrature(ndf)
    w = unit_to_direction(node_units(*shape)).reshape(-1, 3)
    out = np.empty(w.shape[0])
    projected_area(np.ascontiguousarray(h), a, np.ascontiguousarray(w), out)
    return out.reshape(shape)


def vndf_table(ndf: NDArray, sigma: NDArray, theta_i: NDArray, phi_i: NDArray, isotropic: bool,
               shape: tuple[int, int]) -> NDArray[np.float64]:
    """The visible-NDF density over unit coordinates of h, per incident slice: (P, T) + ``shape``.

    D_wi(h) = D(h) max(0, h·wi) / σ(wi) (Heitz 2014, used by Dupuy & Jakob 2018 Sec. 5) times
    the Jacobian 2π² u_x sin θh of the unit map, so that each slice integrates to 1 over the
    square.  For isotropic slices u_y is the azimuth of h relative to φi.
    """
    u = node_units(*shape)
    d = np.empty(u.shape[0] * u.shape[1])
    flat_ndf = np.ascontiguousarray(ndf, dtype=np.float64).reshape(1, -1)
    grid_values(flat_ndf, ndf.shape[0], ndf.shape[1], u.reshape(-1, 2), d)
    jac = 2.0 * math.pi ** 2 * u[..., 0] * np.sin(np.square(u[..., 0]) * HALF_PI)
    out = np.empty((phi_i.size, theta_i.size) + tuple(shape))
    ui = np.stack(np.broadcast_arrays(np.sqrt(theta_i / HALF_PI)[None, :], ((phi_i + math.pi) / (2 * math.pi))[:, None]), -1)
    g = np.empty(ui.shape[0] * ui.shape[1])
    grid_values(np.ascontiguousarray(sigma, dtype=np.float64).reshape(1, -1), sigma.shape[0], sigma.shape[1],
                np.ascontiguousarray(ui.reshape(-1, 2)), g)
    for p, phi in enumerate(phi_i):
        h = unit_to_direction(u, phi if isotropic else 0.0)
        for t, theta in enumerate(theta_i):
            wi = np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)])
            out[p, t] = d.reshape(shape) * np.maximum(h @ wi, 0.0) * jac / g[p * theta_i.size + t]
    return out


def check_ndf(ndf: ArrayLike, isotropic: bool = True) -> NDArray[np.float64]:
    """Validate a tabulated NDF for building a warp; returns it as float64 (H, W).

    Parameters
    ----------
    ndf : array_like, shape (H, W)
        D in 1/sr at unit coordinates (u_x = j/(W-1) along θh, u_y = k/(H-1) along φh).
    isotropic : bool
        The warp will be isotropic (one φi): D must then not depend on φh.

    Raises
    ------
    TableError
        D is not finite, is zero or negative at a node (the warp's density D/(4σ) would
        vanish there and the stored values divide by it), depends on φh for an isotropic
        warp, or ∫ D(h) cos θh dωh differs from 1 by more than :data:`NDF_TOLERANCE`.
    """
    d = np.asarray(ndf, dtype=np.float64)
    if d.ndim != 2 or min(d.shape) < 2:
        raise TableError(f"NDF must be a 2-D grid (n_phi_h, n_theta_h) with >= 2 nodes per axis; got shape {d.shape}")
    if not np.all(np.isfinite(d)):
        raise TableError("NDF contains non-finite values")
    if np.any(d <= 0.0):
        k, j = (int(i) for i in np.argwhere(d <= 0.0)[0])
        theta = math.degrees((j / (d.shape[1] - 1)) ** 2 * 0.5 * math.pi)
        raise TableError(f"NDF is {d[k, j]:g} (not > 0) at node [{k}, {j}] (θh = {theta:.3f}°): "
                         "the warp's density D/(4σ) would vanish there")
    if isotropic and np.max(np.abs(d - d[:1])) > 1e-9 * np.max(d):
        raise TableError("NDF depends on φh but the warp is isotropic (one φi node)")
    h, a = ndf_quadrature(d)
    total = float(a @ h[:, 2])
    if abs(total - 1.0) > NDF_TOLERANCE:
        raise TableError(f"NDF integrates to ∫ D cos θh dω = {total:.6f}, not 1 within {NDF_TOLERANCE:g}")
    return np.ascontiguousarray(d)


def model_ndf(distribution: Distribution, shape: tuple[int, int]) -> NDArray[np.float64]:
    """A microfacet distribution's D (1/sr) at the nodes of a (n_phi_h, n_theta_h) unit grid.

    The node values are scaled so that their bilinear interpolant integrates to 1 (sampled
    at 128 nodes, GGX α = 0.05 integrates to 1.0015): the scale cancels in D/(4σ) and in
    the normalized VNDF, so it changes no evaluation, and the table's NDF stays normalized.
    """
    return normalized_ndf(distribution.D(unit_to_direction(node_units(*shape))))


def normalized_ndf(d: NDArray) -> NDArray[np.float64]:
    """d / ∫ d cos θh dω (the quadrature of :func:`tables._warped_kernels.ndf_quadrature`)."""
    h, a = ndf_quadrature(d)
    return d / float(a @ h[:, 2])


def retro_nodes(shape: tuple[int, int]) -> NDArray[np.float64]:
    """Directions ``(H·W, 3)`` of the nodes of an NDF grid, nodes on the horizon at :data:`GRAZING`."""
    u = node_units(*shape)
    theta = np.minimum(np.square(u[..., 0]) * 0.5 * math.pi, GRAZING)
    return unit_to_direction(np.stack([np.sqrt(theta / (0.5 * math.pi)), u[..., 1]], -1)).reshape(-1, 3)


def power_iteration(g: NDArray, shape: tuple[int, int], tolerance: float = 1e-7,
                    iterations: int = 200) -> tuple[NDArray[np.float64], int, float]:
    """The NDF D ∝ g σ[D] by power iteration (Dupuy et al. 2015, Sec. 3; Dupuy & Jakob 2018, Sec. 4).

    Parameters
    ----------
    g : ndarray, shape (H·W,)
        Retro-reflection times cos θ, f(w, w) cos θ (1/sr), at the :func:`retro_nodes`.
    shape : (int, int)
        The NDF grid (H, W).
    tolerance : float
        Stop when max |D_k+1 - D_k| <= tolerance · max D_k+1.
    iterations : int
        Most iterations.

    Returns
    -------
    d : ndarray, shape ``shape``, 1/sr
        Normalized so that ∫ D cos θh dω = 1.
    used : int
        Iterations done.
    residual : float
        The last max |D_k+1 - D_k| / max D_k+1 (<= tolerance when converged).
    """
    w = retro_nodes(shape)
    d, sigma = normalized_ndf(g.reshape(shape)), np.empty(w.shape[0])
    residual, used = math.inf, 0
    for used in range(1, iterations + 1):
        h, a = ndf_quadrature(d)
        projected_area(h, a, w, sigma)
        new = normalized_ndf((g * sigma).reshape(shape))
        residual = float(np.max(np.abs(new - d)) / np.max(new))
        d = new
        if residual <= tolerance:
            break
    return d, used, residual


def recover_ndf(brdf: BRDF, shape: tuple[int, int], tolerance: float = 1e-7, iterations: int = 200) -> NDArray[np.float64]:
    """The NDF of a BRDF from its retro-reflection, by power iteration (Dupuy & Jakob 2018, Sec. 4).

    For a microfacet BRDF seen in retro-reflection (wi = wo = w, so h = w and shadowing is
    masking), f(w, w) = F D(w) G1(w) / (4 cos²θ) with G1(w) = cos θ / σ(w) (Heitz 2014, Eq. 7),
    so D(w) ∝ f(w, w) cos θ σ(w): D is the eigenvector of a positive linear operator (σ is
    linear in D), found by iterating D ← f cos θ σ[D] and normalizing ∫ D cos θh dω = 1
    (:func:`power_iteration`).  Retro-reflection is taken at the nodes of the NDF grid (nodes
    on the horizon at :data:`GRAZING`); the channels are averaged (D is shared by all of them).

    Returns
    -------
    ndarray, shape ``shape``, 1/sr
    """
    w = retro_nodes(shape)
    g = brdf.eval(w, w).mean(axis=-1) * w[:, 2]
    if not np.all(np.isfinite(g)) or not np.any(g > 0.0):
        raise TableError(f"retro-reflection of {brdf!r} is not finite and positive: cannot recover an NDF")
    return power_iteration(g, shape, tolerance, iterations)[0]
