"""sim.atan.atan2_poly: within 2 ulp of libm's atan2 everywhere, its special values, and the
half/difference kernels built on it bit-identical to the NumPy path."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.atan import atan2_poly
from sim.numerics import JIT, njit


@njit(**JIT)
def _many(y, x, out):
    for i in range(y.size):
        out[i] = atan2_poly(y[i], x[i])


def poly(y, x):
    y, x = np.broadcast_arrays(np.asarray(y, dtype=np.float64), np.asarray(x, dtype=np.float64))
    out = np.empty(y.size)
    _many(np.ascontiguousarray(y).ravel(), np.ascontiguousarray(x).ravel(), out)
    return out.reshape(y.shape)


def ulps(got, want):
    return np.abs(got - want) / np.spacing(np.abs(want))


def test_within_two_ulp_over_forty_decades_and_every_quadrant():
    rng = np.random.default_rng(7)
    n = 1_000_000
    mag = 10.0 ** rng.uniform(-20, 20, (2, n))
    y, x = mag * rng.choice([-1.0, 1.0], (2, n))
    y[: n // 4] = x[: n // 4] * rng.uniform(0.2, 5.0, n // 4)  # ratios near the reduction points
    assert ulps(poly(y, x), np.arctan2(y, x)).max() <= 2.0


def test_near_the_reduction_points():
    # a = tan(π/8) and a = 1 switch the reduction; within 2 ulp on both sides
    for a in (math.sqrt(2.0) - 1.0, 1.0):
        ratios = a * (1.0 + np.arange(-2000, 2001) * 2.0 ** -52)
        for x, y in ((1.0, ratios), (ratios, 1.0)):
            assert ulps(poly(y, x), np.arctan2(y, x)).max() <= 2.0


@settings(max_examples=300, deadline=None)
@given(st.floats(-1e300, 1e300, allow_nan=False), st.floats(-1e300, 1e300, allow_nan=False))
def test_within_two_ulp_for_any_finite_pair(y, x):
    want = math.atan2(y + 0.0, x + 0.0)
    got = float(poly(y, x))
    assert abs(got - want) <= 2.0 * np.spacing(abs(want)) or (want == 0.0 and got == 0.0)


def test_exact_values_and_signed_zeros():
    assert poly(0.0, 0.0) == 0.0 and poly(0.0, -0.0) == 0.0 and poly(-0.0, 1.0) == 0.0
    assert poly(0.0, -1.0) == math.pi
    assert poly(1.0, 0.0) == math.pi / 2 and poly(-1.0, 0.0) == -math.pi / 2
    assert abs(poly(1.0, 1.0) - math.pi / 4) <= np.spacing(math.pi / 4)
    assert poly(5e-324, 1.0) == 5e-324  # the smallest subnormal keeps its value


@pytest.mark.parametrize("y, x", [(math.nan, 1.0), (1.0, math.nan), (math.inf, 1.0), (1.0, -math.inf)])
def test_nan_and_infinity_give_nan(y, x):
    assert math.isnan(poly(y, x))


def test_fused_half_diff_coordinates_equal_the_numpy_path():
    from tables.metrics import sample_pairs
    from tables.param import Parameterization, halfdiff3, halfdiff3u

    wi, wo = sample_pairs(50_000, seed=5)
    # and edge cases: the normal, retro-reflection, mirror pairs, negative zeros
    edge_i = np.array([[0, 0, 1.0], [-0.0, -0.0, 1.0], [0.6, 0, 0.8], [0.6, 0, 0.8], [0, -0.6, 0.8]])
    edge_o = np.array([[0, 0, 1.0], [0, 0, 1.0], [0.6, 0, 0.8], [-0.6, -0.0, 0.8], [0, 0.6, 0.8]])
    wi, wo = np.concatenate([wi, edge_i]), np.concatenate([wo, edge_o])
    for param in (halfdiff3(90, 90, 180), halfdiff3u(16, 16, 16)):
        for rows in (wi.shape[0], 7):  # the parallel and the serial kernel
            assert np.array_equal(param.coords(wi[-rows:], wo[-rows:]), Parameterization.coords(param, wi[-rows:], wo[-rows:]))
