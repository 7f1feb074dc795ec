"""Explicit microsurfaces: periodic Gaussian heightfields and a ray tracer over them.

A heightfield z[i, j] on a periodic grid of unit cells is split into two planar triangles
per cell, (00, 10, 11) and (00, 11, 01).  Rays of a parallel beam start uniformly over the
plane z = max z (uniform in the beam's cross-section, as the domain is periodic), walk the
cells along their horizontal projection (J. Amanatides and A. Woo, "A Fast Voxel Traversal
Algorithm for Ray Tracing", Eurographics 1987), reflect specularly off each facet they
hit with the facet's Fresnel factor, and are recorded with their throughput when they
leave upward past the top.  Every interreflection between facets is followed: this is the
ground truth that single-scattering microfacet models approximate, and that E. Heitz et al.,
"Multiple-Scattering Microfacet BSDFs with the Smith Model", ACM TOG 35(4), 2016, model
statistically.

The heights are white noise filtered with a Gaussian spectrum, exp(-k² ℓ²/8) in amplitude
(autocorrelation exp(-r²/ℓ²) for correlation length ℓ in cells, the Gaussian surface of
P. Beckmann and A. Spizzichino, *The Scattering of Electromagnetic Waves from Rough
Surfaces*, 1963), then scaled so that the facets' slopes have the requested RMS per axis, σ.  Such a
surface has Gaussian slopes: Beckmann's distribution with α = √2 σ.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sim.errors import ParameterError
from sim.fresnel import fresnel_scalar
from sim.numerics import JIT, njit, prange

#: Largest number of facet hits followed per ray; a ray still inside after them is lost.
MAX_BOUNCES = 64
#: Largest number of cells a ray may cross between two hits (grazing rays cross many).
MAX_CELLS = 1 << 20
#: Geometric tolerance (in cell units) of the triangle tests and of the restart offset.
EPS = 1e-9
#: Rays start this far above the highest point (well clear of EPS, and low enough that a
#: grazing ray does not cross many cells before it reaches the peaks).
START_ABOVE = 1e-6


def gaussian_heightfield(size: int, rms_slope: float, correlation: float, seed: int) -> NDArray[np.float64]:
    """A periodic Gaussian heightfield (size, size) with facet slopes of RMS ``rms_slope``.

    Parameters
    ----------
    size : int
        Cells per side, in [8, 4096].
    rms_slope : float
        RMS of the facets' slope along each axis (σ), in [0, 10]; 0 gives a flat surface.
    correlation : float
        Correlation length ℓ in cells, in [1, size / 4].
    seed : int
        Seed of the white noise.
    """
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or not 8 <= size <= 4096:
        raise ParameterError(f"size must be an integer in [8, 4096]; got {size!r}")
    if isinstance(rms_slope, bool) or not (isinstance(rms_slope, (int, float)) and 0.0 <= rms_slope <= 10.0):
        raise ParameterError(f"rms_slope must lie in [0, 10]; got {rms_slope!r}")
    if isinstance(correlation, bool) or not (isinstance(correlation, (int, float)) and 1.0 <= correlation <= size / 4):
        raise ParameterError(f"correlation must lie in [1, {size / 4:g}] cells (size / 4); got {correlation!r}")
    noise = np.random.default_rng(seed).standard_normal((size, size))
    k = 2.0 * np.pi * np.fft.fftfreq(size)
    k2 = k[:, None] ** 2 + k[None, :] ** 2
    heights = np.fft.ifft2(np.fft.fft2(noise) * np.exp(-k2 * correlation**2 / 8.0)).real
    heights -= heights.mean()
    slope = math.sqrt(0.5 * np.mean((np.roll(heights, -1, 0) - heights) ** 2 + (np.roll(heights, -1, 1) - heights) ** 2))
    return heights * (rms_slope / slope) if rms_slope > 0.0 else np.zeros_like(heights)


@njit(inline="always", **JIT)
def _facet_hit(z, n, ix, iy, px, py, pz, dx, dy, dz, t_lo, t_hi):
    """Nearest hit in [t_lo, t_hi] of the ray with cell (ix, iy)'s two triangles.

    Returns (t, nx, ny, nz) with the unit facet normal, or t = inf for no hit.
    """
    i, j = ix % n, iy % n
    i1, j1 = (i + 1) % n, (j + 1) % n
    h00, h10, h01, h11 = z[i, j], z[i1, j], z[i, j1], z[i1, j1]
    u0, v0 = px - ix, py - iy
    best, bx, by = math.inf, 0.0, 0.0
    for tri in range(2):
        b, c = (h10 - h00, h11 - h10) if tri == 0 else (h11 - h01, h01 - h00)
        den = dz - b * dx - c * dy
        if den == 0.0:
            continue
        t = (h00 + b * u0 + c * v0 - pz) / den
        if t <= EPS or t < t_lo - EPS or t > t_hi + EPS or t >= best:
            continue
        u, v = u0 + t * dx, v0 + t * dy
        inside = -EPS <= u <= 1.0 + EPS and -EPS <= v <= 1.0 + EPS
        if inside and ((u >= v - EPS) if tri == 0 else (v >= u - EPS)):
            best, bx, by = t, b, c
    inv = 1.0 / math.sqrt(bx * bx + by * by + 1.0)
    return best, -bx * inv, -by * inv, inv


@njit(**JIT)
def _next_hit(z, zmax, zmin, px, py, pz, dx, dy, dz):
    """Walk the cells from (px, py, pz) along d; (status, t, normal).

    status 1: a facet is hit at t; 0: the ray leaves upward past the top; -1: it is lost
    (below the surface or past :data:`MAX_CELLS`).
    """
    n = z.shape[0]
    ix, iy = int(math.floor(px)), int(math.floor(py))
    step_x, step_y = (1 if dx > 0.0 else -1), (1 if dy > 0.0 else -1)
    t_x = ((ix + (1 if dx > 0.0 else 0)) - px) / dx if dx != 0.0 else math.inf
    t_y = ((iy + (1 if dy > 0.0 else 0)) - py) / dy if dy != 0.0 else math.inf
    dt_x = abs(1.0 / dx) if dx != 0.0 else math.inf
    dt_y = abs(1.0 / dy) if dy != 0.0 else math.inf
    t_in = 0.0
    for _ in range(MAX_CELLS):
        z_in = pz + dz * t_in
        if dz >= 0.0 and z_in > zmax:
            return 0, 0.0, 0.0, 0.0, 0.0
        if dz < 0.0 and z_in < zmin - 1.0:
            return -1, 0.0, 0.0, 0.0, 0.0
        t_out = min(t_x, t_y)
        t, nx, ny, nz = _facet_hit(z, n, ix, iy, px, py, pz, dx, dy, dz, t_in, t_out)
        if t < math.inf:
            return 1, t, nx, ny, nz
        if t_out == math.inf:  # a vertical ray that missed its cell
            return (0 if dz > 0.0 else -1), 0.0, 0.0, 0.0, 0.0
        if t_x < t_y:
            ix += step_x
            t_in, t_x = t_x, t_x + dt_x
        else:
            iy += step_y
            t_in, t_y = t_y, t_y + dt_y
    return -1, 0.0, 0.0, 0.0, 0.0


@njit(parallel=True, **JIT)
def trace_beam(z, wi, starts, kind, constants, out_dirs, out_weights):
    """Trace one ray per start (M, 2) of a beam from direction ``wi`` (toward the light).

    Writes each ray's exit direction into ``out_dirs`` (M, 3) and its throughput, the
    product of the Fresnel factors of its hits per channel, into ``out_weights`` (M, C);
    lost rays get weight 0.  Returns the number of lost rays.
    """
    zmax, zmin = z.max(), z.min()
    channels = out_weights.shape[1]
    lost = np.zeros(starts.shape[0], dtype=np.int64)
    for r in prange(starts.shape[0]):
        px, py, pz = starts[r, 0], starts[r, 1], zmax + START_ABOVE
        dx, dy, dz = -wi[0], -wi[1], -wi[2]
        for c in range(channels):
            out_weights[r, c] = 1.0
        escaped = False
        for _ in range(MAX_BOUNCES):
            status, t, nx, ny, nz = _next_hit(z, zmax, zmin, px, py, pz, dx, dy, dz)
            if status == 0:
                escaped = True
                break
            cos_h = -(dx * nx + dy * ny + dz * nz)
            if status < 0 or cos_h <= 0.0:  # lost, or reached a facet from behind (a crack)
                break
            for c in range(channels):
                out_weights[r, c] *= fresnel_scalar(kind, cos_h, constants[0, c], constants[1, c], constants[2, c])
            px, py, pz = px + t * dx + EPS * nx, py + t * dy + EPS * ny, pz + t * dz + EPS * nz
            dx, dy, dz = dx + 2.0 * cos_h * nx, dy + 2.0 * cos_h * ny, dz + 2.0 * cos_h * nz
        out_dirs[r, 0], out_dirs[r, 1], out_dirs[r, 2] = dx, dy, dz
        if not escaped:
            lost[r] = 1
            for c in range(channels):
                out_weights[r, c] = 0.0
    return lost.sum()


#: The kernel is cut where it falls below e^-12 (6e-6) of its peak: 1 - cos(angle) > CUT / κ.
CUT = 12.0


def bin_directions(dirs: NDArray, weights: NDArray, kappa: float) -> tuple[NDArray, NDArray, NDArray, int]:
    """Sort exit directions into a grid over their (x, y) for :func:`kernel_estimate`.

    Two directions within the kernel's cut (1 - u·v < CUT/κ) are less than
    r = sqrt(2 CUT/κ) apart in (x, y), so cells of side >= r put every contributing
    direction of a query in its own cell or the 8 around it.  Returns (dirs, weights,
    starts, G): directions and weights sorted by cell, the first row of each of the G x G
    cells (and one past the last), and G.
    """
    grid = max(1, int(2.0 / math.sqrt(2.0 * CUT / kappa)))
    cell = np.clip(((dirs[:, :2] + 1.0) * (grid / 2.0)).astype(np.int64), 0, grid - 1)
    flat = cell[:, 0] * grid + cell[:, 1]
    order = np.argsort(flat, kind="stable")
    starts = np.searchsorted(flat[order], np.arange(grid * grid + 1))
    return np.ascontiguousarray(dirs[order]), np.ascontiguousarray(weights[order]), starts, grid


@njit(parallel=True, **JIT)
def kernel_estimate(dirs, weights, starts, grid, rays, wo, kappa, out, out_sq):
    """f_r at each row of ``wo`` (R, 3) from the exit directions and weights of one beam.

    f_r cos θo is the exit flux per solid angle, estimated with the von Mises-Fisher kernel
    K(x) = κ e^{κ (x - 1)} / (2π (1 - e^{-2κ})) of the cosine x between wo and each exit
    direction; the kernel integrates to 1 over the sphere, so the albedo of the estimate is
    at most the fraction of flux that left.  ``dirs``, ``weights``, ``starts`` and ``grid``
    come from :func:`bin_directions`; ``rays`` is the number of rays traced (lost ones
    included).  ``out_sq`` (R, C) receives the sum of the squared terms, on the same scale:
    the estimate's variance over independent rays, so sqrt(out_sq)/out is its relative
    standard error.
    """
    norm = kappa / (2.0 * math.pi * -math.expm1(-2.0 * kappa)) / rays
    cut = 1.0 - CUT / kappa
    channels = out.shape[1]
    for r in prange(wo.shape[0]):
        for c in range(channels):
            out[r, c] = 0.0
            out_sq[r, c] = 0.0
        if wo[r, 2] <= 0.0:
            continue
        gx = min(max(int((wo[r, 0] + 1.0) * (grid / 2.0)), 0), grid - 1)
        gy = min(max(int((wo[r, 1] + 1.0) * (grid / 2.0)), 0), grid - 1)
        for cx in range(max(gx - 1, 0), min(gx + 2, grid)):
            for cy in range(max(gy - 1, 0), min(gy + 2, grid)):
                b = cx * grid + cy
                for k in range(starts[b], starts[b + 1]):
                    x = wo[r, 0] * dirs[k, 0] + wo[r, 1] * dirs[k, 1] + wo[r, 2] * dirs[k, 2]
                    if x > cut:
                        value = math.exp(kappa * (x - 1.0))
                        for c in range(channels):
                            term = weights[k, c] * value
                            out[r, c] += term
                            out_sq[r, c] += term * term
        scale = norm / wo[r, 2]
        for c in range(channels):
            out[r, c] *= scale
            out_sq[r, c] *= scale * scale
