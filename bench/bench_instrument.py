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


def run(sample, poses: np.ndarray, integrate: bool) -> tuple[float, float, np.ndarray, float]:
    """Best of 3 batches: (readings per CPU second, per wall second, points, instrument hours).

    CPU time of this single-threaded process is the time on one core even when the
    machine is shared; wall time is printed beside it.
    """
    instrument(sample).measure_batch(poses[:200], integrate=integrate)  # compile
    cpu, wall, points, hours = np.inf, np.inf, None, 0.0
    for _ in range(3):
        inst = instrument(sample)
        c0, w0, start = time.process_time(), time.perf_counter(), inst.now
        batch = inst.measure_batch(poses, integrate=integrate)
        cpu, wall = min(cpu, time.process_time() - c0), min(wall, time.perf_counter() - w0)
        points, hours = batch.points, (inst.now - start) / 3600.0
    return poses.shape[0] / cpu, poses.shape[0] / wall, points, hours


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 200_000
    poses = random_poses(n)
    print(f"{n} random reachable poses {AXES}, numba threads = {os.environ['NUMBA_NUM_THREADS']}")
    samples = (Microfacet(Distribution("ggx", 0.2, 0.2), Fresnel.schlick_f0(0.9)),
               Microfacet(Distribution("ggx", 0.2, 0.2), Fresnel.metal("Au")))
    for sample in samples:
        print(f"sample {sample!r} ({sample.channels} channel(s))")
        for integrate in (False, True):
            rate, wall_rate, points, hours = run(sample, poses, integrate)
            label = "cubature ON " if integrate else "cubature OFF"
            values, counts = np.unique(points, return_counts=True)
            common = {int(v): int(c) for v, c in sorted(zip(values, counts), key=lambda vc: -vc[1])[:3]}
            print(f"  {label}: {rate:12,.0f} readings per CPU-second ({wall_rate:,.0f} per wall second)   cubature points per reading: mean {points.mean():.2f}, "
                  f"min {points.min()}, max {points.max()}, most common {common}   "
                  f"(instrument time simulated: {hours:,.1f} h)")


if __name__ == "__main__":
    main()
