"""The directional albedo of a rough dielectric coat's top interface, tabulated.

A coat's interface reflects E(ωi) = ∫ f_coat(ωi, ωo) cos θo dωo of the light, each facet with
its own Fresnel factor (facets past their critical angle reflect totally when η < 1).
What the coat lets through to the base is at most 1 - E(ωi); :class:`sim.brdf.layered.Layered`
uses exactly T(ω) = 1 - E(ω), so that coat and base together never return more than came
in, for every η (both sides of 1) and every roughness.

E is the expectation over the visible normals of ωi (GGX, E. Heitz, "Sampling the GGX
Distribution of Visible Normals", JCGT 7(4), 2018, Sec. 4 / Listing 1) of the reflection's
weight F(ωi·h) G2(ωi, ωo) / G1(ωi), ωo = reflect(ωi, h), 0 below the horizon (E. Heitz,
"Understanding the Masking-Shadowing Function in Microfacet-Based BRDFs", JCGT 3(2), 2014,
Eq. 18, with the height-correlated G2 of Eq. 99).  It is evaluated on a fixed stratified
grid of visible normals (midpoint rule over the unit disk, :data:`SAMPLES` points), which is
deterministic and exact in the smooth limit (the visible normals collapse onto the normal).

The table spans cos θ in [0, 1] (uniform, plus nodes clustered at the critical angle of a
coat thinner than the outside) and, for an anisotropic coat, the azimuth over [0, π/2] (GGX
is symmetric about both tangent axes); it holds E over the smooth Fresnel reflectance F,
which is 1 in the smooth limit and smooth elsewhere.  Tables are cached per (η, αx, αy).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import NDArray

from sim.brdf.distributions import GGX, ggx_visible_normal, smith_lambda
from sim.fresnel import dielectric_scalar
from sim.numerics import JIT, njit, prange

#: Visible-normal samples per node (a SIDE × SIDE stratified grid over the unit square; a
#: second grid of SIDE/2 per side bounds its error).
SIDE = 192
SAMPLES = SIDE * SIDE
#: cos θ nodes of the table (dense toward the horizon), and extra ones around a critical angle.
COS_NODES, CRITICAL_NODES = 65, 24
#: Azimuth nodes over [0, π/2] for an anisotropic coat.
PHI_NODES = 5


@njit(parallel=True, **JIT)
def _albedo_rows(wi, ax, ay, eta, side, out):
    """Midpoint-rule E over a side × side grid of the unit square mapped to visible normals
    (:func:`sim.brdf.distributions.ggx_visible_normal`), for each row of ``wi`` (N, 3)."""
    for n in prange(wi.shape[0]):
        ix, iy, iz = wi[n, 0], wi[n, 1], wi[n, 2]
        lam_i = smith_lambda(GGX, ix, iy, iz, ax, ay)
        total = 0.0
        for a in range(side):
            for b in range(side):
                hx, hy, hz = ggx_visible_normal(ix, iy, iz, ax, ay, (a + 0.5) / side, (b + 0.5) / side)
                c = ix * hx + iy * hy + iz * hz
                oz = 2.0 * c * hz - iz
                if oz <= 0.0 or c <= 0.0:
                    continue
                lam_o = smith_lambda(GGX, 2.0 * c * hx - ix, 2.0 * c * hy - iy, oz, ax, ay)
                rs, rp = dielectric_scalar(min(c, 1.0), eta)
                total += 0.5 * (rs + rp) * (1.0 + lam_i) / (1.0 + lam_i + lam_o)
        out[n] = total / (side * side)


def interface_albedo(wi: NDArray, ax: float, ay: float, eta: float) -> tuple[NDArray, NDArray]:
    """E(ωi) of a GGX interface (height-correlated Smith) of relative index ``eta``, for
    ``wi`` (N, 3) above the horizon.

    Returns
    -------
    albedo, error : ndarray, shape (N,)
        E (dimensionless, in [0, 1]) on the :data:`SIDE` grid, and its error bound: the
        difference from the grid of half the side.
    """
    wi = np.ascontiguousarray(wi, dtype=np.float64)
    fine, coarse = np.empty(wi.shape[0]), np.empty(wi.shape[0])
    _albedo_rows(wi, float(ax), float(ay), float(eta), SIDE, fine)
    _albedo_rows(wi, float(ax), float(ay), float(eta), SIDE // 2, coarse)
    return np.clip(fine, 0.0, 1.0), np.abs(fine - coarse)


def cos_nodes(eta: float) -> NDArray[np.float64]:
    """The table's cos θ nodes: dense toward the horizon (cos θ = u², u uniform), and
    clustered at the critical angle if η < 1."""
    nodes = np.linspace(0.0, 1.0, COS_NODES) ** 2
    if eta < 1.0:
        c = math.sqrt(1.0 - eta * eta)
        nodes = np.concatenate([nodes, np.clip(c + np.linspace(-0.03, 0.03, CRITICAL_NODES), 0.0, 1.0)])
    return np.unique(nodes)


@functools.lru_cache(maxsize=256)
def ratio_table(eta: float, ax: float, ay: float) -> tuple[NDArray, NDArray, NDArray]:
    """(cos nodes (M,), φ nodes (P,), q (M, P)): the interface's albedo over its smooth
    Fresnel reflectance, q = E / F(cos θ), for a GGX interface of relative index ``eta``.

    E is the quadrature's value plus its error bound (capped at 1), so that 1 - q F never
    lets through more than the interface does.  Tabulating the ratio makes the smooth limit
    exact (q = 1) and leaves a smooth function to interpolate.  Isotropic interfaces have
    one azimuth node (P = 1).  The node at cos θ = 0 is evaluated just above the horizon.
    """
    from sim.fresnel import Fresnel

    mu = cos_nodes(eta)
    phi = np.zeros(1) if ax == ay else np.linspace(0.0, 0.5 * math.pi, PHI_NODES)
    mu_q = np.maximum(mu, 1e-6)
    sin = np.sqrt(1.0 - mu_q * mu_q)
    wi = np.stack([sin[:, None] * np.cos(phi), sin[:, None] * np.sin(phi), mu_q[:, None] + 0.0 * phi], -1)
    e, err = interface_albedo(wi.reshape(-1, 3), ax, ay, eta)
    e = np.minimum(e + err, 1.0).reshape(mu.size, phi.size)
    f = Fresnel.dielectric_eta(eta).evaluate(mu_q)[:, 0:1]
    return mu, phi, np.where(f > 0.0, e / np.where(f > 0.0, f, 1.0), 1.0)


def transmittance(w: NDArray, fresnel: NDArray, eta: float, ax: float, ay: float) -> NDArray[np.float64]:
    """T(ω) = 1 - E(ω) = 1 - q(ω) F(cos θ) for directions ``w`` (N, 3) above the horizon,
    given their smooth Fresnel reflectance ``fresnel`` (N,); q interpolated linearly in
    cos θ (and in the azimuth folded into [0, π/2] for an anisotropic interface)."""
    mu_nodes, phi_nodes, q = ratio_table(float(eta), float(ax), float(ay))
    mu = np.clip(w[:, 2], 0.0, 1.0)
    cols = np.stack([np.interp(mu, mu_nodes, q[:, k]) for k in range(phi_nodes.size)], axis=-1)
    if phi_nodes.size == 1:
        ratio = cols[:, 0]
    else:
        phi = np.abs(np.arctan2(w[:, 1], w[:, 0]))
        phi = np.where(phi > 0.5 * math.pi, math.pi - phi, phi)
        step = phi_nodes[1] - phi_nodes[0]
        j = np.minimum((phi / step).astype(np.int64), phi_nodes.size - 2)
        t = phi / step - j
        rows = np.arange(mu.size)
        ratio = (1.0 - t) * cols[rows, j] + t * cols[rows, j + 1]
    return np.clip(1.0 - ratio * fresnel, 0.0, 1.0)


__all__ = ["interface_albedo", "ratio_table", "transmittance", "cos_nodes", "SIDE"]
