"""Benchmark of the table query library and of the HDF5 store filters (prints figures).

Run: ``.venv/bin/python bench/bench_tables.py [--queries N] [--threads T]``

1. Mqueries/s for N (default 1e6) random in-range grid-coordinate queries on a 90x90x180x3
   (halfdiff3, the MERL layout) and a 45x90x45x90x3 (spherical4) table: ours (numba kernel,
   nearest and linear) against ``scipy.interpolate.RegularGridInterpolator`` on the same
   nodes and points, and the ratio; ours linear again with 5 % of the cells masked.  Ours
   runs on one thread (``--threads``) unless asked.  Then the same table stored as float32
   beside float64 (float32 is the float64 values rounded): nearest, linear and masked linear
   Mq/s side by side, the bytes each holds and the float32/float64 ratios.
   Also the full ``Table.eval`` pipeline from directions (half/diff mapping included), for
   both precisions, beside the mapping alone (the fused kernel and the generic NumPy path)
   and, on the MERL layout, the scipy pipeline (NumPy half/diff angles, then RGI).
2. For every filter in ``tables.FILTERS``: MB/s writing and reading a 90x90x180x3 table of a
   GGX gold BRDF (smooth data, as measured tables are; float32, as ``Table.from_brdf``
   builds it), and the compression ratio.

Query throughput is measured in CPU time of the one thread (robust on a shared machine), best
of 5 runs for ours and of 3 for RGI; store figures are wall time.  Ratios within one run are
the most robust figure: on these shared machines RGI itself has measured anywhere from 0.57 to
0.9 Mq/s (3-D) and 0.24 to 0.44 Mq/s (4-D) from one run to the next.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time

import h5py
import numpy as np
from scipy.interpolate import RegularGridInterpolator

import tables
from sim.brdf import Distribution, Microfacet
from sim.fresnel import Fresnel
from tables.interpolate import interpolate_flat, pack_axes, set_threads


def best_of(fn, repeat: int = 3, clock=time.process_time) -> float:
    """Smallest time of ``repeat`` calls (seconds) on ``clock``.

    Single-threaded comparisons use CPU time (``time.process_time``): on a shared machine it
    excludes the time the process waits for a core, which wall time does not.
    """
    times = []
    for _ in range(repeat):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return min(times)


def random_queries(param, n: int, rng) -> np.ndarray:
    """(n, D) grid coordinates uniform within the node range of each axis."""
    return np.ascontiguousarray(np.column_stack([rng.uniform(a.nodes[0], a.nodes[-1], n) for a in param.axes]))


def _ours(grid, flat, mask, q, method: str, threads: int) -> float:
    """Mq/s of :func:`interpolate_flat` on ``threads`` threads (CPU time, best of 5)."""
    out = np.empty((q.shape[0], flat.shape[1]))
    prev = set_threads(threads)
    try:
        interpolate_flat(grid, flat, mask, q[:1000], method)  # compile / warm up
        return q.shape[0] / best_of(lambda: interpolate_flat(grid, flat, mask, q, method, out), repeat=5) / 1e6
    finally:
        set_threads(prev)


def bench_queries(label: str, param, n: int, threads: int, rng) -> None:
    values = rng.random(param.shape + (3,))
    flat = np.ascontiguousarray(values.reshape(-1, 3))
    grid = pack_axes(param.axes)
    q = random_queries(param, n, rng)
    print(f"\n{label}: table {'x'.join(map(str, values.shape))} ({values.nbytes / 2**20:.0f} MiB), {n:.0e} queries")
    ours = {method: _ours(grid, flat, None, q, method, threads) for method in ("nearest", "linear")}
    rgi = {}
    for method in ("nearest", "linear"):
        interp = RegularGridInterpolator([a.nodes for a in param.axes], values, method=method)
        rgi[method] = n / best_of(lambda: interp(q), repeat=3) / 1e6
        ref = interp(q[:20000])
        mine = interpolate_flat(grid, flat, None, q[:20000], method)
        if method == "linear":
            assert np.max(np.abs(ref - mine)) < 1e-12, "kernel disagrees with RegularGridInterpolator"
    for method in ("nearest", "linear"):
        print(f"  {method:8s} ours {ours[method]:7.2f} Mq/s ({threads} thread, CPU time)   "
              f"scipy RGI {rgi[method]:6.3f} Mq/s   ratio {ours[method] / rgi[method]:6.1f}x")
    blind = rng.random(flat.shape[0]) > 0.05  # a measured table: 5 % of cells blind
    masked = _ours(grid, flat, blind, q, "linear", threads)
    print(f"  linear with 5 % of cells masked: ours {masked:7.2f} Mq/s ({threads} thread, CPU time)")
    bench_precision(grid, flat, blind, q, threads)
    bench_eval(param, values, q[: n // 4], threads)


def numpy_half_diff(wi: np.ndarray, wo: np.ndarray) -> np.ndarray:
    """The peer's direction -> (u_h, θd, φd) transform, written in NumPy (Rusinkiewicz 1998)."""
    h = wi + wo
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    theta_h, phi_h = np.arctan2(np.hypot(h[:, 0], h[:, 1]), h[:, 2]), np.arctan2(h[:, 1], h[:, 0])
    c, s = np.cos(phi_h), np.sin(phi_h)
    x1, y1 = c * wi[:, 0] + s * wi[:, 1], -s * wi[:, 0] + c * wi[:, 1]
    ct, st = np.cos(theta_h), np.sin(theta_h)
    dx, dz = ct * x1 - st * wi[:, 2], st * x1 + ct * wi[:, 2]
    theta_d, phi_d = np.arctan2(np.hypot(dx, y1), dz), np.mod(np.arctan2(y1, dx), math.pi)
    return np.column_stack([np.sqrt(theta_h / (0.5 * math.pi)), theta_d, phi_d])


def bench_eval(param, values: np.ndarray, q: np.ndarray, threads: int) -> None:
    """``Table.eval`` from directions (the mapping included) on ``threads`` threads, CPU time,
    for float32 and float64 storage, beside the generic NumPy mapping and the scipy pipeline
    (:func:`numpy_half_diff` then RegularGridInterpolator) on the same pairs."""
    wi, wo = param.directions(q)
    ok = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    wi, wo = np.ascontiguousarray(wi[ok]), np.ascontiguousarray(wo[ok])
    m = wi.shape[0]
    prev = set_threads(threads)
    try:
        rates = {}
        for dtype in (np.float64, np.float32):
            table = tables.Table(param, values, dtype=dtype)
            table.eval(wi[:100], wo[:100])
            rates[np.dtype(dtype).name] = m / best_of(lambda: table.eval(wi, wo), repeat=5) / 1e6
        generic = m / best_of(lambda: tables.param.Parameterization.coords(param, wi, wo), repeat=3) / 1e6
        fused = m / best_of(lambda: param.coords(wi, wo), repeat=5) / 1e6
    finally:
        set_threads(prev)
    line = ", ".join(f"{k} {v:.2f} Mq/s" for k, v in rates.items())
    print(f"  Table.eval from directions ({threads} thread, CPU time): {line}")
    print(f"    direction -> grid coordinates alone: {fused:.2f} Mq/s ({type(param).__name__}.coords), "
          f"generic NumPy path {generic:.2f} Mq/s")
    if param.kind == "halfdiff3":
        interp = RegularGridInterpolator([a.nodes for a in param.axes], values, bounds_error=False, fill_value=None)
        peer = m / best_of(lambda: interp(numpy_half_diff(wi, wo)), repeat=2) / 1e6
        print(f"    peer: NumPy half/diff + scipy RGI {peer:.3f} Mq/s; ours (float32) {rates['float32'] / peer:.1f}x")


def bench_precision(grid, flat, blind, q, threads: int, repeat: int = 7) -> None:
    """float32 against float64 storage of the same table (float32 is the float64 values
    rounded): Mq/s of nearest, linear and masked linear, and the bytes each table holds.

    The two precisions are timed alternately, run by run (best of ``repeat`` each), so that a
    change in the machine's load between them does not pass for a difference.
    """
    print(f"  precision  values MiB   nearest Mq/s   linear Mq/s   linear, 5 % masked   ({threads} thread, CPU time)")
    tables_ = {dt: np.ascontiguousarray(flat, dtype=dt) for dt in (np.float64, np.float32)}
    cases = (("nearest", None), ("linear", None), ("linear", blind))
    out = np.empty((q.shape[0], flat.shape[1]))
    best = {dt: [math.inf] * len(cases) for dt in tables_}
    prev = set_threads(threads)
    try:
        for k, (method, mask) in enumerate(cases):
            for vals in tables_.values():
                interpolate_flat(grid, vals, mask, q[:1000], method)  # compile / warm up
            for _ in range(repeat):
                for dt, vals in tables_.items():
                    t0 = time.process_time()
                    interpolate_flat(grid, vals, mask, q, method, out)
                    best[dt][k] = min(best[dt][k], time.process_time() - t0)
    finally:
        set_threads(prev)
    rates = {dt: [q.shape[0] / t / 1e6 for t in best[dt]] for dt in tables_}
    for dt, vals in tables_.items():
        nearest, linear, masked = rates[dt]
        print(f"  {np.dtype(dt).name:9s} {vals.nbytes / 2**20:9.1f}   {nearest:12.2f}   {linear:11.2f}   {masked:18.2f}")
    ratio = [a / b for a, b in zip(rates[np.float32], rates[np.float64])]
    memory = tables_[np.float32].nbytes / tables_[np.float64].nbytes
    print(f"  float32 / float64: memory {memory:.2f}, nearest {ratio[0]:.2f}x, linear {ratio[1]:.2f}x, "
          f"masked {ratio[2]:.2f}x")


def bench_filters(rng) -> None:
    gold = Microfacet(Distribution("ggx", 0.3, 0.3), Fresnel.metal("Au"))
    table = tables.Table.from_brdf(gold, tables.halfdiff3())
    raw = table.values.nbytes
    print(f"\nstore: {'x'.join(map(str, table.values.shape))} GGX gold table (Table.from_brdf), "
          f"{raw / 2**20:.1f} MiB raw {table.dtype.name}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in sorted(tables.FILTERS):
            path = os.path.join(tmp, f"{name}.h5")
            t_write = best_of(lambda: tables.save(path, table, filter=name), repeat=2, clock=time.perf_counter)
            with h5py.File(path, "r") as f:
                stored = f["tables/table/values"].id.get_storage_size()
                t_read = best_of(lambda: f["tables/table/values"][...], repeat=2, clock=time.perf_counter)
            print(f"  {name:6s} write {raw / t_write / 1e6:7.1f} MB/s   read {raw / t_read / 1e6:7.1f} MB/s   "
                  f"ratio {raw / stored:5.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--queries", type=int, default=1_000_000)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    rng = np.random.default_rng(12345)
    bench_queries("halfdiff3 (MERL layout)", tables.halfdiff3(90, 90, 180), args.queries, args.threads, rng)
    bench_queries("spherical4", tables.spherical4(45, 90, 45, 90), args.queries, args.threads, rng)
    bench_filters(rng)


if __name__ == "__main__":
    main()
