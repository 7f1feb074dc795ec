"""Counter-based random numbers: every draw is a pure function of (seed, stream, counter).

A reading's noise therefore depends only on the seed and on the serial number of the
reading (or move), never on how many readings were taken before it in the same call.  That
is what makes the batch API give bit-identical values to one-at-a-time calls.

The generator is SplitMix64 (G. Steele, D. Lea, C. Flood, "Fast Splittable Pseudorandom
Number Generators", OOPSLA 2014, the ``mix64`` finalizer of Sec. 3) applied to a hash of
the key; normals by the Box-Muller transform (Box & Muller, Ann. Math. Stat. 29, 1958).
"""

from __future__ import annotations

import math

import numpy as np

from sim.numerics import JIT, njit

#: Stream identifiers (one per kind of randomness).
STREAM_STAGE, STREAM_DETECTOR, STREAM_MONITOR, STREAM_SETUP = 1, 2, 3, 4

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0


@njit(inline="always", **JIT)
def _mix64(z):
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(inline="always", **JIT)
def uniform(seed: int, stream: int, counter: int) -> float:
    """A uniform number in (0, 1) for the key (seed, stream, counter); all ints >= 0."""
    k = _mix64(np.uint64(seed) * _GOLDEN + np.uint64(stream))
    z = _mix64(k + np.uint64(counter) * _GOLDEN)
    return (float(z >> _S11) + 0.5) * _INV53


@njit(inline="always", **JIT)
def normal(seed: int, stream: int, counter: int) -> float:
    """A standard normal number for the key; uses counters ``2 counter`` and ``2 counter + 1``."""
    u1 = uniform(seed, stream, 2 * counter)
    u2 = uniform(seed, stream, 2 * counter + 1)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@njit(inline="always", **JIT)
def normal_pair(seed: int, stream: int, counter: int) -> tuple[float, float]:
    """Two independent standard normals (both Box-Muller outputs) for the key."""
    u1 = uniform(seed, stream, 2 * counter)
    u2 = uniform(seed, stream, 2 * counter + 1)
    r = math.sqrt(-2.0 * math.log(u1))
    return r * math.cos(2.0 * math.pi * u2), r * math.sin(2.0 * math.pi * u2)


@njit(inline="always", **JIT)
def poisson(mean: float, seed: int, stream: int, counter: int) -> float:
    """A Poisson count of the given mean.

    Exact inversion of the cumulative distribution from one uniform below a mean of 64
    (Devroye, *Non-Uniform Random Variate Generation*, 1986, Sec. X.3.3); above it the
    normal approximation with the exact mean and variance.
    """
    if mean <= 0.0:
        return 0.0
    if mean >= 64.0:
        return mean + math.sqrt(mean) * normal(seed, stream, counter)
    u = uniform(seed, stream, 2 * counter)
    p = math.exp(-mean)
    cdf = p
    k = 0
    while u > cdf and k < 1000:
        k += 1
        p *= mean / k
        cdf += p
    return float(k)


@njit(**JIT)
def normals(seed: int, stream: int, counters: np.ndarray, out: np.ndarray) -> None:
    """Fill ``out`` (1-D) with standard normals for the given counters (Python helper)."""
    for i in range(counters.shape[0]):
        out[i] = normal(seed, stream, counters[i])
