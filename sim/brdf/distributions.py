"""Microfacet normal distributions and their masking functions.

Three distributions, isotropic or anisotropic (roughness along x and y):

* ``GGX`` / Trowbridge-Reitz: D = 1 / (π αx αy (hx²/αx² + hy²/αy² + hz²)²),
  Walter et al. 2007 Eq. (33), anisotropic form Heitz 2014 Eq. (85);
  Λ = (sqrt(1 + a) - 1)/2 with a = (αx² wx² + αy² wy²)/wz² (Heitz 2014 Eq. 86).
* ``Beckmann``: D = exp(-(hx²/αx² + hy²/αy²)/hz²) / (π αx αy hz⁴), Walter 2007 Eq. (25);
  Λ = (erf(ν) - 1)/2 + exp(-ν²)/(2ν√π), ν = wz / sqrt(αx² wx² + αy² wy²) (Eq. 27 via
  Heitz 2014 Eq. 83).
* ``Blinn`` cosine power: D = sqrt((ex+2)(ey+2))/(2π) hz^(ex cos²φh + ey sin²φh)
  (Blinn 1977; anisotropic exponent of Ashikhmin & Shirley 2000 Eq. 4).  Its Smith masking
  uses the Beckmann Λ with α = sqrt(2/(e+2)) (Walter 2007, Sec. 5.2).

Masking modes: ``MASK_SEPARABLE`` G = G1(wi) G1(wo); ``MASK_CORRELATED`` G = 1/(1 + Λ(wi) +
Λ(wo)) (Heitz 2014 Eq. 99); ``MASK_VGROOVE`` G = min(1, 2 hz oz/(o·h), 2 hz iz/(i·h))
(Torrance & Sparrow 1967, Cook & Torrance 1982 Eq. 5).

Numerical form: the kernels return ``G / (iz oz)`` directly, written with
L(w) = wz Λ(w) = A / (2 (sqrt(wz² + A) + wz)) for GGX (A = αx² wx² + αy² wy²), which has no
cancellation at small slopes and stays finite at grazing angles where Λ → ∞ and wz → 0.

References
----------
B. Walter, S. Marschner, H. Li, K. Torrance, "Microfacet Models for Refraction through Rough
Surfaces", EGSR 2007.  E. Heitz, "Understanding the Masking-Shadowing Function in
Microfacet-Based BRDFs", JCGT 3(2), 2014.
"""

from __future__ import annotations

import math

from sim.numerics import JIT, njit, pow_cos

GGX, BECKMANN, BLINN = 0, 1, 2
MASK_SEPARABLE, MASK_CORRELATED, MASK_VGROOVE = 0, 1, 2

DISTRIBUTION_CODES = {"ggx": GGX, "beckmann": BECKMANN, "blinn": BLINN}
MASKING_CODES = {"smith-separable": MASK_SEPARABLE, "smith-correlated": MASK_CORRELATED, "v-groove": MASK_VGROOVE}

_INV_PI = 1.0 / math.pi
_INV_SQRT_PI = 1.0 / math.sqrt(math.pi)


@njit(inline="always", **JIT)
def distribution_d(kind: int, hx: float, hy: float, hz: float, px: float, py: float) -> float:
    """D(h) for a unit half vector; ``px, py`` are αx, αy (GGX, Beckmann) or ex, ey (Blinn)."""
    if hz <= 0.0:
        return 0.0
    if kind == GGX:
        t = hx * hx / (px * px) + hy * hy / (py * py) + hz * hz
        return _INV_PI / (px * py * t * t)
    if kind == BECKMANN:
        e = (hx * hx / (px * px) + hy * hy / (py * py)) / (hz * hz)
        return math.exp(-e - 4.0 * math.log(hz)) * _INV_PI / (px * py)
    s = hx * hx + hy * hy
    norm = math.sqrt((px + 2.0) * (py + 2.0)) * 0.5 * _INV_PI
    if s <= 0.0:
        return norm
    exponent = (px * hx * hx + py * hy * hy) / s
    return norm * pow_cos(s / (1.0 + hz), exponent)


@njit(inline="always", **JIT)
def smith_l(kind: int, wx: float, wy: float, wz: float, px: float, py: float) -> float:
    """L(w) = wz Λ(w), finite at grazing angles; 0 at the normal."""
    if kind == BLINN:
        px = math.sqrt(2.0 / (px + 2.0))
        py = math.sqrt(2.0 / (py + 2.0))
        kind = BECKMANN
    a = px * px * wx * wx + py * py * wy * wy
    if a <= 0.0:
        return 0.0
    if kind == GGX:
        return a / (2.0 * (math.sqrt(wz * wz + a) + wz))
    root_a = math.sqrt(a)
    nu = wz / root_a
    return 0.5 * (root_a * _INV_SQRT_PI * math.exp(-nu * nu) - wz * math.erfc(nu))


@njit(inline="always", **JIT)
def smith_lambda(kind: int, wx: float, wy: float, wz: float, px: float, py: float) -> float:
    """Smith Λ(w) for a direction above the horizon (inf at wz = 0)."""
    if wz <= 0.0:
        return math.inf
    return smith_l(kind, wx, wy, wz, px, py) / wz


@njit(inline="always", **JIT)
def ggx_visible_normal(vx: float, vy: float, vz: float, ax: float, ay: float, u1: float, u2: float) -> tuple:
    """The GGX normal that the point (u1, u2) of the unit square maps to among the visible
    normals of the direction v (vz > 0): E. Heitz, "Sampling the GGX Distribution of Visible
    Normals", JCGT 7(4), 2018, Listing 1 (uniform (u1, u2) give the VNDF D_v(h))."""
    hx, hy, hz = ax * vx, ay * vy, vz
    n = math.sqrt(hx * hx + hy * hy + hz * hz)
    hx, hy, hz = hx / n, hy / n, hz / n
    lensq = hx * hx + hy * hy
    if lensq > 0.0:
        inv = 1.0 / math.sqrt(lensq)
        t1x, t1y = -hy * inv, hx * inv
    else:
        t1x, t1y = 1.0, 0.0
    t2x, t2y, t2z = -hz * t1y, hz * t1x, hx * t1y - hy * t1x
    r, phi = math.sqrt(u1), 2.0 * math.pi * u2
    p1, p2 = r * math.cos(phi), r * math.sin(phi)
    s = 0.5 * (1.0 + hz)
    p2 = (1.0 - s) * math.sqrt(max(0.0, 1.0 - p1 * p1)) + s * p2
    p3 = math.sqrt(max(0.0, 1.0 - p1 * p1 - p2 * p2))
    nx = ax * (p1 * t1x + p2 * t2x + p3 * hx)
    ny = ay * (p1 * t1y + p2 * t2y + p3 * hy)
    nz = max(p2 * t2z + p3 * hz, 1e-300)
    n = math.sqrt(nx * nx + ny * ny + nz * nz)
    return nx / n, ny / n, nz / n


@njit(inline="always", **JIT)
def masking_over_cosines(
    mask: int, kind: int,
    ix: float, iy: float, iz: float, ox: float, oy: float, oz: float,
    hz: float, cos_d: float, px: float, py: float,
) -> float:
    """G(wi, wo) / (iz oz) for directions above the horizon, without overflow or 0/0."""
    if mask == MASK_VGROOVE:
        g_over = 1.0 / (iz * oz)
        g_over = min(g_over, 2.0 * hz / (cos_d * iz))
        return min(g_over, 2.0 * hz / (cos_d * oz))
    li = smith_l(kind, ix, iy, iz, px, py)
    lo = smith_l(kind, ox, oy, oz, px, py)
    if mask == MASK_CORRELATED:
        den = iz * oz + (oz * li + iz * lo)
    else:
        den = (iz + li) * (oz + lo)
    return 1.0 / den if den > 0.0 else 0.0
