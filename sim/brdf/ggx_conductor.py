"""Fused kernel for the most common measured-metal model: GGX + Smith + exact conductor, RGB.

:class:`sim.brdf.Microfacet` hands its rows to this kernel when the distribution is GGX
with Smith masking (height-correlated or separable), the Fresnel term is an exact conductor
with three channels, and n, k lie in [1e-3, 1e6] (:data:`FLOAT64`).  It computes the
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
  cβ = sqrt(c² β²) a single root.  Since P² + Q² = β² s, with y = P cβ and
  m = β² (s c² + sin⁴θ) these collect to R_s = N / (N + 4y), N = (P - cβ)² + Q², and
  (R_s + R_p) / 2 = R_s m / (m + 2y sin²θ): every term a sum of positive ones, and 19
  operations a channel besides the two roots.  The three channels' denominators share
  one division.

Rows whose half vector is tiny or whose directions lie within 1e-100 of the horizon
(:func:`deep_grazing`: |wi + wo|² < 4e-30 or min(iz, oz) < 1e-100, both only reachable
within about 1e-15 rad of the horizon) are left to the general kernel, which normalizes
first. On every other row, with n, k in [1e-3, 1e6] and α in [1e-7, 10], each intermediate
stays within 1e-263 .. 1e264 (no underflow or overflow; the Fresnel products stay within
1e-51 .. 1e149, D G spans the rest), so no clamps are needed
(``test_joint_extremes_of_the_fused_range``). F <= 1 holds by construction (R_s and m / (m
+ 2y sin²θ) are ratios of a sum to a larger sum). The kernel also checks that every row is
a finite unit vector (the test of :func:`sim.numerics.first_invalid_direction`), so the
inputs are read once.

Opt-in float32 (``BRDF.eval(..., dtype=np.float32)``): the same source compiled with
float32 arithmetic (:data:`FLOAT32`), which on AVX-512 runs 16 lanes and about 1.7x the
rows per second.  Its ranges are narrower so that nothing leaves float32's range
(n, k in [0.03, 300]; rows within 1e-10 of the horizon or with cos θd < 1e-5 go to the
float64 general kernel), each channel takes its own division, and the result is within
2e-6 relative of float64 on the same (float32) directions (``tests/sim/test_sim_ggx_fused.py``
checks 1e-5 over random parameters).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from sim.numerics import JIT, UNIT_TOLERANCE, first_invalid_direction, njit, prange, threads_for, variant

#: The kernel's test of a row: | |w|² - 1 | <= UNIT_LIMIT.
UNIT_LIMIT = 2.0 * UNIT_TOLERANCE
#: Rows per flag count: the kernel counts flagged rows per span, so the caller rescans only
#: the spans that have any.
SPAN = 1024
#: Spans per parallel block.
SPANS_PER_BLOCK = 8

_INV_PI = 1.0 / math.pi


@njit(inline="always", **JIT)
def _conductor_ratio(c2, s2, s4, two_c2, four, e1, e2, two_nk):
    """(numerator, denominator) of F, the unpolarized conductor reflectance.

    The module docstring's forms with P, Q and cβ scaled by 2 (B = 2β², P = B or 2nk,
    C = 2cβ = sqrt(2c² · B)), which turns y into 4y and m into 2m and leaves both ratios
    unchanged: R_s = N / (N + 4y) and (R_s + R_p) / (2 R_s) = m / (m + y sin²θ).  Free of
    literals, so it keeps the precision of its arguments.
    """
    t1 = e1 - s2
    s = math.sqrt(t1 * t1 + e2)
    two_beta2 = s + abs(t1)
    c_beta = math.sqrt(two_c2 * two_beta2)
    positive = t1 >= 0.0
    p = two_beta2 if positive else two_nk
    q = two_nk if positive else two_beta2
    y = p * c_beta
    d = p - c_beta
    num_s = d * d + q * q
    m = two_beta2 * (s * c2 + s4)
    return num_s * m, (num_s + four * y) * (m + y * s2)


def _make_kernels(name: str, float_type: type, hh_min: float, z_min: float, shared_division: bool):
    """Compile the block loop and its parallel driver for one floating-point type.

    Every literal is a closure constant of ``float_type`` so that float32 arithmetic is not
    promoted to float64.  ``shared_division`` (a compile-time constant) selects the float64
    layout: one division for D G and one for the three Fresnel channels.  Without it
    (float32, whose range is smaller) D G takes two divisions and each channel one, so that
    no intermediate leaves float32's range.
    """
    zero, one, two, four, quarter = (float_type(v) for v in (0.0, 1.0, 2.0, 4.0, 0.25))
    hh_min, z_min, c2_floor = float_type(hh_min), float_type(z_min), float_type(hh_min / 4.0)

    def block(a, b, o, ax, ay, correlated, k, limit):
        ax2, ay2 = ax * ax, ay * ay
        inv_ax2, inv_ay2 = one / ax2, one / ay2
        e10, e11, e12, e20, e21, e22, nk0, nk1, nk2, s0, s1, s2_ = k  # nk here is 2 n k
        flagged = 0
        for r in range(o.shape[0] // 3):  # from 0, so numba drops negative-index wraparound
            ix, iy, iz = a[3 * r], a[3 * r + 1], a[3 * r + 2]
            ox, oy, oz = b[3 * r], b[3 * r + 1], b[3 * r + 2]
            ni, no = ix * ix + iy * iy + iz * iz, ox * ox + oy * oy + oz * oz
            hx, hy, hz = ix + ox, iy + oy, iz + oz
            hh = hx * hx + hy * hy + hz * hz
            lowest = min(iz, oz)
            bad = (not (abs(ni - one) <= limit)) | (not (abs(no - one) <= limit))  # NaN too
            flagged += bad | ((lowest > zero) & ((hh < hh_min) | (lowest < z_min)))
            c2 = min(max(quarter * hh, c2_floor), one)  # the floor only matters below the horizon
            s2 = one - c2
            t = hx * hx * inv_ax2 + hy * hy * inv_ay2 + hz * hz
            ri = math.sqrt(iz * iz + (ax2 * ix * ix + ay2 * iy * iy))
            ro = math.sqrt(oz * oz + (ax2 * ox * ox + ay2 * oy * oy))
            mask = (oz * ri + iz * ro) if correlated else (iz + ri) * (oz + ro)  # correlated: x 2 in the scale
            if shared_division:
                g = hh * hh / (t * t * mask) if lowest > zero else zero
            else:  # hh / t lies in [min(1, α²), max(1, α²)], so float32 holds every factor
                ratio = hh / t
                g = ratio * ratio / mask if lowest > zero else zero
            two_c2, s4 = two * c2, s2 * s2
            n0, d0 = _conductor_ratio(c2, s2, s4, two_c2, four, e10, e20, nk0)
            n1, d1 = _conductor_ratio(c2, s2, s4, two_c2, four, e11, e21, nk1)
            n2, d2 = _conductor_ratio(c2, s2, s4, two_c2, four, e12, e22, nk2)
            if shared_division:
                d01 = d0 * d1
                inv = one / (d01 * d2)
                f0, f1, f2 = n0 * (d1 * d2) * inv, n1 * (d0 * d2) * inv, n2 * d01 * inv
            else:
                f0, f1, f2 = n0 / d0, n1 / d1, n2 / d2
            o[3 * r] = s0 * g * f0
            o[3 * r + 1] = s1 * g * f1
            o[3 * r + 2] = s2_ * g * f2
        return flagged

    block.__qualname__ = block.__name__ = f"_block_{name}"  # distinct numba cache entries
    block_jit = njit(fastmath={"contract"}, **JIT)(block)

    rows_kernel = variant(_rows_template, f"_rows_{name}", block_kernel=block_jit)
    return njit(parallel=True, **JIT)(rows_kernel)


def _rows_template(wi, wo, ax, ay, correlated, constants, limit, out, flags):
    """The parallel driver over spans; ``block_kernel`` is a global of each variant."""
    rows = wi.shape[0]
    a, b, o = wi.reshape(-1), wo.reshape(-1), out.reshape(-1)
    spans = (rows + SPAN - 1) // SPAN
    flagged = 0
    for blk in prange((spans + SPANS_PER_BLOCK - 1) // SPANS_PER_BLOCK):
        for span in range(blk * SPANS_PER_BLOCK, min((blk + 1) * SPANS_PER_BLOCK, spans)):
            lo, hi = 3 * span * SPAN, 3 * min((span + 1) * SPAN, rows)
            flags[span] = block_kernel(a[lo:hi], b[lo:hi], o[lo:hi], ax, ay, correlated, constants,  # noqa: F821
                                       limit)
            flagged += flags[span]
    return flagged


@dataclass(frozen=True)
class Precision:
    """One compiled variant of the fused kernel and the ranges where it is exact.

    ``rows(wi, wo, ax, ay, correlated, constants, limit, out, flags)`` fills ``out`` (M, 3)
    from C-contiguous (M, 3) rows of ``dtype`` and returns the number of flagged rows: rows
    that are not finite unit vectors (within ``limit`` on | |w|² - 1 |) or that
    :func:`deep_grazing` selects; ``flags[s]`` (int64, one per :data:`SPAN` rows) gets the
    count of span s.  One count keeps the hot loop to one reduction.
    """

    dtype: type
    nk_min: float
    nk_max: float
    hh_min: float
    z_min: float
    rows: Callable


def _variant(name: str, dtype: type, nk: tuple[float, float], hh_min: float, z_min: float, shared: bool) -> Precision:
    return Precision(dtype, nk[0], nk[1], hh_min, z_min, _make_kernels(name, dtype, hh_min, z_min, shared))


#: float64: n, k in [1e-3, 1e6]; rows with |wi + wo|² < 4e-30 (cos θd < 1e-15) or a
#: direction within 1e-100 of the horizon go to the general kernel; one shared division.
FLOAT64 = _variant("float64", np.float64, (1e-3, 1e6), 4e-30, 1e-100, True)
#: float32: n, k in [0.03, 300]; cos θd < 1e-5 or within 1e-10 of the horizon go to the
#: general (float64) kernel; two divisions for D G and one per channel.
FLOAT32 = _variant("float32", np.float32, (0.03, 300.0), 4e-10, 1e-10, False)


def precision(dtype: type) -> Precision:
    """The variant for an output dtype (float64 or float32)."""
    return FLOAT32 if np.dtype(dtype) == np.float32 else FLOAT64


def evaluate(wi: np.ndarray, wo: np.ndarray, ax: float, ay: float, correlated: bool, constants: tuple,
             out: np.ndarray, general_rows: Callable[[np.ndarray, np.ndarray, np.ndarray], None]) -> int:
    """Fill ``out`` (M, 3) for rows ``wi``, ``wo`` (M, 3) of out's dtype; returns bad rows.

    Runs the variant for ``out.dtype``.  In each span of :data:`SPAN` rows that it flags,
    either some direction is bad (found with :func:`sim.numerics.first_invalid_direction`;
    the caller raises) or the flagged rows are deep-grazing ones, which
    ``general_rows(wi, wo, out)`` (float64) evaluates.
    """
    variant = precision(out.dtype)
    if not out.flags.c_contiguous:
        scratch = np.empty(out.shape, dtype=out.dtype)
        bad = evaluate(wi, wo, ax, ay, correlated, constants, scratch, general_rows)
        out[...] = scratch
        return bad
    wi = np.ascontiguousarray(wi, dtype=variant.dtype)
    wo = np.ascontiguousarray(wo, dtype=variant.dtype)
    typed = tuple(variant.dtype(v) for v in constants)
    flags = np.empty((wi.shape[0] + SPAN - 1) // SPAN, dtype=np.int64)
    if not variant.rows(wi, wo, variant.dtype(ax), variant.dtype(ay), correlated, typed,
                        variant.dtype(UNIT_LIMIT), out, flags):
        return 0
    with threads_for(0):  # spans are small: waking the thread pool per call costs more
        for span in np.flatnonzero(flags):
            part = slice(span * SPAN, (span + 1) * SPAN)
            if first_invalid_direction(wi[part], UNIT_TOLERANCE) >= 0 or first_invalid_direction(wo[part], UNIT_TOLERANCE) >= 0:
                return int(flags.sum())
            rows = span * SPAN + np.flatnonzero(deep_grazing(wi[part], wo[part], variant))
            values = np.empty((rows.size, out.shape[1]))
            general_rows(wi[rows].astype(np.float64), wo[rows].astype(np.float64), values)
            out[rows] = values
    return 0


def deep_grazing(wi: np.ndarray, wo: np.ndarray, variant: Precision = FLOAT64) -> np.ndarray:
    """Mask (M,) of the rows the fused kernel leaves to the general one (module docstring).

    The same floating-point expressions in the same precision as the kernel; a row on which
    the two disagree lies at a threshold, far inside the range where both are exact.
    """
    h = wi + wo
    hh = h[:, 0] * h[:, 0] + h[:, 1] * h[:, 1] + h[:, 2] * h[:, 2]
    lowest = np.minimum(wi[:, 2], wo[:, 2])
    return (lowest > 0.0) & ((hh < variant.dtype(variant.hh_min)) | (lowest < variant.dtype(variant.z_min)))


def kernel_constants(fresnel_constants: np.ndarray, scale: np.ndarray, ax: float, ay: float, correlated: bool) -> tuple:
    """Pack (e1, e2, 2 nk) per channel (from ``Fresnel.kernel_constants(3)``) and the scale.

    The scale folds in the 1/(π αx αy) of D and, for height-correlated masking, the 1/2
    of 1/(2 (oz ri + iz ro)), so the kernel multiplies once per channel.
    """
    norm = _INV_PI / (ax * ay) * (0.5 if correlated else 1.0)
    e1, e2, nk = (tuple(float(v) for v in row) for row in fresnel_constants)
    return e1 + e2 + tuple(2.0 * v for v in nk) + tuple(float(s) * norm for s in scale)


def applies(kind_is_ggx_smith: bool, fresnel_is_conductor: bool, n: np.ndarray, k: np.ndarray, channels: int,
            variant: Precision = FLOAT64) -> bool:
    """True when the fused kernel serves the model (GGX + Smith, conductor, 3 channels, n, k in range)."""
    if not (kind_is_ggx_smith and fresnel_is_conductor and channels == 3):
        return False
    n_k = np.concatenate([np.broadcast_to(n, (3,)), np.broadcast_to(k, (3,))])
    return bool(np.all((n_k >= variant.nk_min) & (n_k <= variant.nk_max)))
