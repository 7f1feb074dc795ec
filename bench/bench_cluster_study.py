"""A study sweep serially and on a local Dask cluster of 1 and 2 worker processes (issue 16, sec. 4).

The sweep is the ``small`` preset on gold GGX (24 acquisitions, 188 points;
``--preset full`` for the README study).  Rows:

* ``serial``: :func:`gonio.study.run_study` in this process, after a warm-up study (numba's
  cache loaded, the modules imported) so it is the best one process does;
* ``N workers``: the same study on an embedded :class:`distributed.LocalCluster` of N
  worker processes (one thread each), once on fresh workers (each pays its imports, numba
  cache loads and sample build on its first task) and once more on the same, now warm,
  workers.  ``startup`` is the cluster's start.

Serial and warm times are the best of ``--repeat`` runs (the machine is shared: the best
run is the one least disturbed); ``CPU s`` is the CPU time that run took (this process for
serial, the sum over the workers otherwise): when it stays put while the wall time does
not shrink, the workers waited for cores, not for Dask.  Speed-up and parallel efficiency (serial / (N x wall))
are taken on the warm times.  The
scheduler's overhead per task is measured on no-op tasks: a batch of ``--noop`` tasks
submitted at once (throughput: wall / N) and one task at a time (round-trip latency).
The machine is shared: the load average is printed beside.

Run: ``.venv/bin/python bench/bench_cluster_study.py [--preset full] [--repeat 2] [--noop 500]``.
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time
from typing import Any

from gonio.cluster import dask_client
from gonio.study import run_study
from gonio.study.plots import TIMING_COLUMNS
from gonio.study.spec import check_study
from gonio.study.sweep import sweep_keys

SAMPLE = "gold-ggx"
WARMUP = {"resolutions": [4], "plans": ["reduced"], "integration_s": [0.01], "codecs": [{"codec": "lossless"}],
          "methods": ["linear"], "queries": 1000}


def _noop(x: int) -> int:
    return x


def _cpu_s() -> float:
    """CPU seconds (user + system) of the calling process."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _timed(preset: str, client: Any = None) -> tuple[float, float, list[dict[str, Any]]]:
    """(wall s, CPU s, rows) of one study: CPU of this process (serial) or of every worker."""
    cpu = (lambda: sum(client.run(_cpu_s).values())) if client is not None else _cpu_s
    before = cpu()
    wall, rows = _study(preset, **({"client": client} if client is not None else {}))
    return wall, cpu() - before, rows


def _study(preset: str, **run: Any) -> tuple[float, list[dict[str, Any]]]:
    """Wall seconds of one run of the study, and its rows without the wall-clock columns."""
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        result = run_study({"sample": SAMPLE, "preset": preset, "out": out}, **run)
        wall = time.perf_counter() - start
    return wall, [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in result.rows]


def task_overhead(client: Any, n: int) -> tuple[float, float]:
    """(seconds per task of ``n`` no-op tasks submitted together, seconds per one-at-a-time round trip)."""
    client.gather(client.map(_noop, range(8), pure=False))  # the function reaches every worker first
    start = time.perf_counter()
    client.gather(client.map(_noop, range(n), pure=False))
    batch = (time.perf_counter() - start) / n
    k = max(20, n // 10)
    start = time.perf_counter()
    for i in range(k):
        client.submit(_noop, i, pure=False).result()
    return batch, (time.perf_counter() - start) / k


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="small", choices=("small", "full"))
    ap.add_argument("--noop", type=int, default=500, help="no-op tasks for the overhead per task")
    ap.add_argument("--repeat", type=int, default=2, help="runs of the serial and warm studies (the best is kept)")
    args = ap.parse_args()
    spec = check_study({"sample": SAMPLE, "preset": args.preset})
    n_acq = len(sweep_keys(spec))
    with tempfile.TemporaryDirectory() as out:
        run_study({"sample": SAMPLE, "out": out, **WARMUP})
    runs = [_timed(args.preset) for _ in range(args.repeat)]
    serial, serial_cpu, reference = min(runs, key=lambda run: run[0])
    print(f"study: {SAMPLE}, {args.preset} preset, {n_acq} acquisitions (one task each), {len(reference)} points; "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start")
    print(f"{'run':12s} {'startup s':>9s} {'fresh s':>8s} {'warm s':>7s} {'CPU s':>6s} {'speed-up':>8s} "
          f"{'efficiency':>10s} {'same points':>11s} {'batch ms/task':>13s} {'round trip ms':>13s}")
    print(f"{'serial':12s} {'-':>9s} {'-':>8s} {serial:7.2f} {serial_cpu:6.2f} {1.0:8.2f} {1.0:10.2f} {'-':>11s} "
          f"{'-':>13s} {'-':>13s}", flush=True)
    for workers in (1, 2):
        start = time.perf_counter()
        with dask_client(workers=workers) as client:
            client.wait_for_workers(workers)
            startup = time.perf_counter() - start
            fresh, rows_fresh = _study(args.preset, client=client)
            warm_runs = [_timed(args.preset, client) for _ in range(args.repeat)]
            batch, trip = task_overhead(client, args.noop)
        warm, warm_cpu, _ = min(warm_runs, key=lambda run: run[0])
        same = rows_fresh == reference and all(rows == reference for *_, rows in warm_runs + runs)
        print(f"{f'{workers} worker(s)':12s} {startup:9.2f} {fresh:8.2f} {warm:7.2f} {warm_cpu:6.2f} "
              f"{serial / warm:8.2f} {serial / (workers * warm):10.2f} {str(same):>11s} {1e3 * batch:13.2f} "
              f"{1e3 * trip:13.2f}", flush=True)
    print(f"load average {os.getloadavg()[0]:.2f} at the end; per acquisition, serial: {serial / n_acq:.3f} s")


if __name__ == "__main__":
    main()
