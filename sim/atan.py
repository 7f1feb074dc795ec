"""A branch-free ``atan2`` that numba vectorizes, within 2 ulp of libm's.

numba calls libm's ``atan2`` once per element (about 21 ns on this machine), and it
vectorizes libm calls only with Intel's SVML, which is not installed here.  The direction ->
angle transforms of the tables (:func:`sim.geometry.to_half_diff`, three ``atan2`` a pair)
were bound by it.  :func:`atan2_poly` is arithmetic and selects only, so a loop calling it
vectorizes (8 lanes with AVX-512).

Method (the classical reduction, e.g. Cody & Waite, "Software Manual for the Elementary
Functions", 1980, Ch. 11): with a = min(|x|, |y|) / max(|x|, |y|) in [0, 1],

* atan(a) = π/4 + atan((a - 1)/(a + 1)) for a > tan(π/8), so |t| <= tan(π/8) = √2 - 1
  (t formed from min and max directly, one rounding less);
* atan(t) = t + t z P(z), z = t², P a degree-10 polynomial fitted in 60-digit arithmetic by
  ``docs/derivations/atan_poly.py`` (its own error 0.06 x 2^-53 relative);
* then π/2 - atan(a) where |y| > |x|, π - that where x < 0, and the sign of y.

Accuracy: measured against ``math.atan2`` on 10^7 pairs over 40 decades of magnitude, at
most 2 ulp apart (``tests/sim/test_sim_atan.py``), so a floor at a bin edge may differ from
libm's by one bin for inputs within 2 ulp of the edge (a set of measure zero).
Differences from libm: -0.0 counts as +0.0 in either argument (atan2(0, -0.0) = 0, not π;
atan2(-0.0, 1) = +0.0); NaN or an infinite input gives NaN.
"""

from __future__ import annotations

import math

from sim.numerics import JIT, njit

#: P(z), lowest order first (docs/derivations/atan_poly.py, degree 10, 200 Chebyshev nodes).
_P = (
    -0.3333333333333333,
    0.19999999999995652,
    -0.1428571428469138,
    0.11111111017100327,
    -0.0909090464769568,
    0.07692184699371778,
    -0.06664531369805009,
    0.05858311810501153,
    -0.05086254885823143,
    0.039253696320618564,
    -0.01920252926841228,
)
P0, P1, P2, P3, P4, P5, P6, P7, P8, P9, P10 = _P
TAN_PI_8 = math.sqrt(2.0) - 1.0
QUARTER_PI = math.pi / 4.0
HALF_PI = math.pi / 2.0


@njit(inline="always", **JIT)
def atan_ratio(lo: float, hi: float) -> float:
    """atan(lo / hi) for 0 <= lo <= hi, hi > 0 (radians), branch-free.

    Above tan(π/8) the reduced argument is formed as (lo - hi)/(lo + hi) from the inputs,
    not from the rounded ratio: one rounding less (measured: 3 ulp at most the other way).
    """
    big = lo > TAN_PI_8 * hi
    t = (lo - hi) / (lo + hi) if big else lo / hi
    z = t * t
    p = P10
    p = p * z + P9
    p = p * z + P8
    p = p * z + P7
    p = p * z + P6
    p = p * z + P5
    p = p * z + P4
    p = p * z + P3
    p = p * z + P2
    p = p * z + P1
    p = p * z + P0
    r = t + t * z * p
    return r + QUARTER_PI if big else r


@njit(inline="always", **JIT)
def atan2_poly(y: float, x: float) -> float:
    """The angle of (x, y) in (-π, π] (radians), as ``math.atan2`` to 2 ulp; see the module."""
    ax, ay = abs(x), abs(y)
    hi = ay if ay > ax else ax
    lo = ax if ay > ax else ay
    r = atan_ratio(lo, hi if hi > 0.0 else 1.0)
    r = HALF_PI - r if ay > ax else r
    r = math.pi - r if x < 0.0 else r
    r = -r if y < 0.0 else r
    return r + (x - x) + (y - y)  # NaN for a NaN or infinite input
