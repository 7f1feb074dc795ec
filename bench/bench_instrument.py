"""Throughput of the virtual instrument's batch API (readings per second, one core).

Prints, for a GGX sample over random reachable poses, the readings per second of
``VirtualInstrument.measure_batch`` with the aperture/divergence cubature off (centre point
only) and on, and the number of cubature points the adaptive rule chose.  Targets: >= 1e6
readings/s without blur and >= 1e5 with it, on one core.

Run: ``NUMBA_NUM_THREADS=1 python bench/bench_instrument.py [n_readings]`` (the script sets
one thread itself when the variable is unset).
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from sim.brdf import Distribution, Microfacet  # noqa: E402
from sim.fresnel import Fresnel  # noqa: E402
from sim.instrument import AXES, InstrumentConfig, VirtualInstrument, reachable  # noqa: E402


def random_poses(n: int, seed: int = 0) -> np.ndarray:
    """``n`` reachable poses drawn uniformly in (θi, φi, θo, φo)."""
    rng = np.random.default_rng(seed)
    out = np.empty((0, 4))
    while out.shape[0] < n:
        p = np.column_stack([rng.uniform(0, 1.45, n), rng.uniform(0, 6.28, n), rng.uniform(0, 1.45, n), rng.uniform(0, 6.28, n)])
        out = np.vstack([out, p[reachable(p)]])
    return out[:n]


def instrument(sample) -> VirtualInstrument:
    inst = VirtualInstrument(sample, InstrumentConfig(), seed=1)
    inst.home()
    inst.wait()
    inst.set_lamp(True)
    inst.set_shutter(True)
    inst.advance(3600.0)
    return inst


def run(sample, poses: np.ndarray, integrate: bool) -> tuple[float, np.ndarray, float]:
    """Best-of-3 wall time of one batch; returns (readings/s, points, instrument hours)."""
    instrument(sample).measure_batch(poses[:200], integrate=integrate)  # compile
    best, points, hours = np.inf, None, 0.0
    for _ in range(3):
        inst = instrument(sample)
        t0, start = time.perf_counter(), inst.now
        batch = inst.measure_batch(poses, integrate=integrate)
        best = min(best, time.perf_counter() - t0)
        points, hours = batch.points, (inst.now - start) / 3600.0
    return poses.shape[0] / best, points, hours


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 200_000
    sample = Microfacet(Distribution("ggx", 0.2, 0.2), Fresnel.metal("Au"))
    poses = random_poses(n)
    print(f"sample {sample!r}, {n} random reachable poses, numba threads = {os.environ['NUMBA_NUM_THREADS']}")
    print(f"axes {AXES}")
    for integrate in (False, True):
        rate, points, hours = run(sample, poses, integrate)
        label = "aperture + divergence cubature ON " if integrate else "aperture + divergence cubature OFF"
        counts = {k: int(np.sum(points == k)) for k in np.unique(points)[:4]}
        print(f"{label}: {rate:12,.0f} readings/s   cubature points per reading: mean {points.mean():.2f}, "
              f"min {points.min()}, max {points.max()}, most common {counts}   "
              f"(instrument time simulated: {hours:,.1f} h)")


if __name__ == "__main__":
    main()
