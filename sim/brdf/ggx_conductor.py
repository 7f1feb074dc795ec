"""Fused kernel for the most common measured-metal model: GGX + Smith + exact conductor, RGB.

:class:`sim.brdf.Microfacet` hands its rows to this kernel when the distribution is GGX
with Smith masking (height-correlated or separable), the Fresnel term is an exact conductor
with three channels, and n, k lie in [:data:`NK_MIN`, :data:`NK_MAX`].  It computes the
same f_r as the general two-pass kernel, written so that one row costs eight square roots
and two divisions, and the loop vectorizes (AVX-512 on the benchmark machine):

* Half vector without normalization.  With H = wi + wo and unit wi, wo,
  cos θd = wi·H/|H| = |H|/2, so cos²θd = |H|²/4 needs no root, and the GGX term
  D = 1/(π αx αy t²), t = hx²/αx² + hy²/αy² + hz² (Walter et al. 2007 Eq. 33; Heitz 2014
  Eq. 85), is |H|⁴ / (π αx αy T²) with T = Hx²/αx² + Hy²/αy² + Hz².
* Smith masking with r(w) = sqrt(wz² + αx² wx² + αy² wy²), so that Λ(w) = (r/wz - 1)/2
  (Heitz 2014 Eq. 86).  Height-correlated G₂ = 1/(1 + Λi + Λo) (Heitz 2014 Eq. 99) gives
  G₂ / (4 iz oz) = 1 / (2 (oz ri + iz ro)); separable G₁G₁ gives 1 / ((iz + ri)(oz + ro)).
  Every term is positive, so there is no cancellation at small slopes or at grazing angles.
* Conductor Fresnel (Born & Wolf Sec. 14.2; Glassner Eqs. 14.44-14.46, the algebra of
  :func:`sim.fresnel.conductor_scalar`): with t1 = n² - k² - sin²θ, s = sqrt(t1² + 4n²k²)
  and β² = (s + |t1|)/2, the pair (a, b) with a² - b² = t1, ab = nk is (β, nk/β) for
  t1 >= 0 and (nk/β, β) for t1 < 0; the form that avoids cancellation at large k.  Writing
  a = P/β, b = Q/β with (P, Q) = (β², nk) or (nk, β²) and multiplying through by β² (and
  R_p's terms by cos²θ) removes every division and the root of cos θ:
  R_s = ((P - cβ)² + Q²) / ((P + cβ)² + Q²),
  R_p/R_s = ((P c² - sin²θ cβ)² + Q² c⁴) / ((P c² + sin²θ cβ)² + Q² c⁴), with
  cβ = sqrt(c² β²) a single root.  The three channels' denominators share one division.

Rows whose half vector is tiny or whose directions lie within 1e-100 of the horizon
(:func:`deep_grazing`: |wi + wo|² < :data:`HH_MIN` or min(iz, oz) < :data:`Z_MIN`, both only
reachable within about 1e-15 rad of the horizon) are left to the general kernel, which
normalizes first.  On every other row, with n, k in [:data:`NK_MIN`, :data:`NK_MAX`] and
α in [1e-7, 10], each intermediate stays within 1e-263 .. 1e264 (no underflow or
overflow), so no clamps are needed.  F <= 1 holds by construction (R_s and R_p/R_s are
ratios of a sum to a larger sum).  The kernel also checks that every row is a finite unit
vector (the test of :func:`sim.numerics.first_invalid_direction`), so the inputs are read
once.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from sim.numerics import JIT, UNIT_TOLERANCE, first_invalid_direction, njit, prange

#: The kernel's test of a row: | |w|² - 1 | <= UNIT_LIMIT.
UNIT_LIMIT = 2.0 * UNIT_TOLERANCE
#: Rows per chunk of the deep-grazing fallback.
FALLBACK_ROWS = 1 << 16

#: Range of n and k for which the fused kernel's shared denominator can neither underflow
#: nor overflow in float64 (every tabulated metal lies well inside).
NK_MIN, NK_MAX = 1e-3, 1e6
#: Rows with |wi + wo|² below this (cos θd < 1e-15) go to the general kernel.
HH_MIN = 4e-30
#: Rows with a direction closer than this to the horizon (cos θ) go to the general kernel.
Z_MIN = 1e-100
#: Rows per parallel block.
BLOCK = 8192

_INV_PI = 1.0 / math.pi


@njit(inline="always", **JIT)
def _conductor_ratio(c2, s2, two_c2, e1, e2, two_nk):
    """(numerator, denominator) of 2F, the unpolarized conductor reflectance times 2.

    Everything is scaled by 2 (P = 2β² or 2nk, 2cβ = sqrt(2c² · 2β²)), which leaves both
    ratios unchanged and saves a multiplication (module docstring).
    """
    t1 = e1 - s2
    s = math.sqrt(t1 * t1 + e2)
    two_beta2 = s + abs(t1)
    c_beta = math.sqrt(two_c2 * two_beta2)
    positive = t1 >= 0.0
    p = two_beta2 if positive else two_nk
    q = two_nk if positive else two_beta2
    qq = q * q
    num_s = (p - c_beta) * (p - c_beta) + qq
    den_s = (p + c_beta) * (p + c_beta) + qq
    u = p * c2
    v = s2 * c_beta
    w = qq * (c2 * c2)
    num_p = (u - v) * (u - v) + w
    den_p = (u + v) * (u + v) + w
    return num_s * (den_p + num_p), den_s * den_p  # F = ratio / 2: the 1/2 is in the scale


@njit(inline="always", **JIT)
def _row_is_bad(x, y, z, limit):
    n2 = x * x + y * y + z * z
    return not (abs(n2 - 1.0) <= limit)  # also true for NaN and Inf


@njit(fastmath={"contract"}, **JIT)
def _block(a, b, o, ax, ay, correlated, k, limit):
    """Flat (3 m,) blocks a = wi, b = wo into o; returns the number of flagged rows.

    Indices start at 0 so numba can drop its negative-index wraparound and the loop
    vectorizes (with a loop starting at an arbitrary row it does not).
    """
    ax2, ay2 = ax * ax, ay * ay
    inv_ax2, inv_ay2 = 1.0 / ax2, 1.0 / ay2
    e10, e11, e12, e20, e21, e22, nk0, nk1, nk2, s0, s1, s2_ = k  # nk here is 2 n k
    flagged = 0
    for r in range(o.shape[0] // 3):
        ix, iy, iz = a[3 * r], a[3 * r + 1], a[3 * r + 2]
        ox, oy, oz = b[3 * r], b[3 * r + 1], b[3 * r + 2]
        hx, hy, hz = ix + ox, iy + oy, iz + oz
        hh = hx * hx + hy * hy + hz * hz
        lowest = min(iz, oz)
        bad = _row_is_bad(ix, iy, iz, limit) | _row_is_bad(ox, oy, oz, limit)
        flagged += bad | ((lowest > 0.0) & ((hh < HH_MIN) | (lowest < Z_MIN)))
        c2 = min(max(0.25 * hh, 0.25 * HH_MIN), 1.0)  # the floor only matters below the horizon
        s2 = 1.0 - c2
        t = hx * hx * inv_ax2 + hy * hy * inv_ay2 + hz * hz
        ri = math.sqrt(iz * iz + (ax2 * ix * ix + ay2 * iy * iy))
        ro = math.sqrt(oz * oz + (ax2 * ox * ox + ay2 * oy * oy))
        mask = (oz * ri + iz * ro) if correlated else (iz + ri) * (oz + ro)  # correlated: x 2 in the scale
        g = hh * hh / (t * t * mask) if lowest > 0.0 else 0.0
        two_c2 = 2.0 * c2
        n0, d0 = _conductor_ratio(c2, s2, two_c2, e10, e20, nk0)
        n1, d1 = _conductor_ratio(c2, s2, two_c2, e11, e21, nk1)
        n2, d2 = _conductor_ratio(c2, s2, two_c2, e12, e22, nk2)
        d01 = d0 * d1
        inv = 1.0 / (d01 * d2)
        o[3 * r] = s0 * g * (n0 * (d1 * d2) * inv)
        o[3 * r + 1] = s1 * g * (n1 * (d0 * d2) * inv)
        o[3 * r + 2] = s2_ * g * (n2 * d01 * inv)
    return flagged


@njit(parallel=True, **JIT)
def ggx_conductor_rows(wi, wo, ax, ay, correlated, constants, limit, out):
    """f_r of GGX + Smith + conductor for (M, 3) rows into ``out`` (M, 3); returns flagged rows.

    Parameters
    ----------
    wi, wo : ndarray, shape (M, 3), C-contiguous float64
    ax, ay : float
        GGX roughness αx, αy.
    correlated : bool
        Height-correlated Smith masking when True, separable when False.
    constants : tuple of 12 floats
        From :func:`kernel_constants`.
    limit : float
        A row is bad when ``| |w|² - 1 | > limit`` or non-finite (:data:`UNIT_LIMIT`).
    out : ndarray, shape (M, 3), C-contiguous float64

    Returns
    -------
    int
        Rows where wi or wo is not a finite unit vector or that :func:`deep_grazing`
        selects; 0 means ``out`` is final.  One count keeps the hot loop to one reduction:
        the caller tells the two cases apart (:func:`evaluate`).
    """
    rows = wi.shape[0]
    a, b, o = wi.reshape(-1), wo.reshape(-1), out.reshape(-1)
    flagged = 0
    for block in prange((rows + BLOCK - 1) // BLOCK):
        lo, hi = 3 * block * BLOCK, 3 * min((block + 1) * BLOCK, rows)
        flagged += _block(a[lo:hi], b[lo:hi], o[lo:hi], ax, ay, correlated, constants, limit)
    return flagged


def evaluate(wi: np.ndarray, wo: np.ndarray, ax: float, ay: float, correlated: bool, constants: tuple,
             out: np.ndarray, general_rows: Callable[[np.ndarray, np.ndarray, np.ndarray], None]) -> int:
    """Fill ``out`` (M, 3) for rows ``wi``, ``wo`` (M, 3); returns the number of bad rows.

    Runs :func:`ggx_conductor_rows`; when it flags rows, either some direction is bad
    (counted with :func:`sim.numerics.first_invalid_direction`, and the caller raises) or the
    flagged rows are deep-grazing ones, which ``general_rows(wi, wo, out)`` evaluates in
    chunks of :data:`FALLBACK_ROWS` so the extra memory stays bounded.
    """
    if not out.flags.c_contiguous:
        scratch = np.empty(out.shape)
        bad = evaluate(wi, wo, ax, ay, correlated, constants, scratch, general_rows)
        out[...] = scratch
        return bad
    wi, wo = np.ascontiguousarray(wi), np.ascontiguousarray(wo)
    if not ggx_conductor_rows(wi, wo, ax, ay, correlated, constants, UNIT_LIMIT, out):
        return 0
    bad = int(first_invalid_direction(wi, UNIT_TOLERANCE) >= 0) + int(first_invalid_direction(wo, UNIT_TOLERANCE) >= 0)
    if bad:
        return bad
    for start in range(0, wi.shape[0], FALLBACK_ROWS):
        stop = start + FALLBACK_ROWS
        rows = start + np.flatnonzero(deep_grazing(wi[start:stop], wo[start:stop]))
        part = np.empty((rows.size, out.shape[1]))
        general_rows(wi[rows], wo[rows], part)
        out[rows] = part
    return 0


def deep_grazing(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """Mask (M,) of the rows the fused kernel leaves to the general one (module docstring).

    The same floating-point expressions as the kernel, so the two agree row for row.
    """
    h = wi + wo
    hh = h[:, 0] * h[:, 0] + h[:, 1] * h[:, 1] + h[:, 2] * h[:, 2]
    lowest = np.minimum(wi[:, 2], wo[:, 2])
    return (lowest > 0.0) & ((hh < HH_MIN) | (lowest < Z_MIN))


def kernel_constants(fresnel_constants: np.ndarray, scale: np.ndarray, ax: float, ay: float, correlated: bool) -> tuple:
    """Pack (e1, e2, 2 nk) per channel (from ``Fresnel.kernel_constants(3)``) and the scale.

    The scale folds in the 1/(π αx αy) of D, the 1/2 of F = (R_s + R_p)/2 and, for
    height-correlated masking, the 1/2 of 1/(2 (oz ri + iz ro)), so the kernel multiplies
    once per channel.
    """
    norm = _INV_PI / (ax * ay) * 0.5 * (0.5 if correlated else 1.0)
    e1, e2, nk = (tuple(float(v) for v in row) for row in fresnel_constants)
    return e1 + e2 + tuple(2.0 * v for v in nk) + tuple(float(s) * norm for s in scale)


def applies(kind_is_ggx_smith: bool, fresnel_is_conductor: bool, n: np.ndarray, k: np.ndarray, channels: int) -> bool:
    """True when the fused kernel serves the model (GGX + Smith, conductor, 3 channels, n, k in range)."""
    if not (kind_is_ggx_smith and fresnel_is_conductor and channels == 3):
        return False
    n_k = np.concatenate([np.broadcast_to(n, (3,)), np.broadcast_to(k, (3,))])
    return bool(np.all((n_k >= NK_MIN) & (n_k <= NK_MAX)))
