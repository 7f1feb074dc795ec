"""A Monte Carlo ground-truth table on a local Dask cluster of 1 and 2 workers (issue 16 sec. 4).

The sample is the explicit microsurface (``model = "microsurface"``: a Gaussian heightfield
ray-traced with every interreflection, sim/brdf/microsurface.py), the slowest ground truth
we have: a beam of rays per node.  ``gonio tabulate`` evaluates it on a ``spherical4`` grid
at ``--resolution`` degrees, one storage chunk (one θi slab) per task:

* serially in this process on one thread (the reference: the cluster runs must equal it
  bit for bit),
* on an embedded cluster of 1 and of 2 worker processes (one thread each);

with wall time, the parallel efficiency (serial / (workers × wall)), and Dask's own cost
per task (the round trip of 200 empty tasks on the same cluster).  From the measured cost
per node it projects a MERL-resolution table (90 × 90 × 180 = 1,458,000 nodes) of the
default microsurface (65,536 rays per node) on 100 workers.

The microsurface traces one beam per incident direction and bins it for every outgoing
one, so a ``spherical4`` grid costs a beam per (θi, φi) node, while a half/difference grid
(every node its own wi) costs a beam per node: the projection uses the per-node cost.

Run: ``.venv/bin/python bench/bench_cluster.py [--resolution 10] [--rays 65536]``.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time

import numba
import numpy as np

import tables
from gonio.cluster import dask_client
from gonio.tabulate import layout_param, tabulate

MERL_NODES = 90 * 90 * 180


def overhead_per_task(client, n: int = 200) -> float:
    """Seconds of scheduler round trip per empty task (submitted at once, gathered)."""
    start = time.perf_counter()
    futures = client.map(lambda i: i, range(n), pure=False)
    client.gather(futures)
    return (time.perf_counter() - start) / n


def per_node_seconds(spec: dict, nodes: int = 64) -> float:
    """Seconds one core takes per node of ``spec`` (a small batch, after a warm-up)."""
    from gonio.samples import sample_from_spec
    from tables.metrics import sample_pairs

    brdf = sample_from_spec(spec)
    wi, wo = sample_pairs(nodes + 4, 7)
    brdf.eval(wi[:4], wo[:4])
    start = time.perf_counter()
    brdf.eval(wi[4:], wo[4:])
    return (time.perf_counter() - start) / nodes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--resolution", type=float, default=10.0, help="cell size in degrees (default 10)")
    ap.add_argument("--rays", type=int, default=1 << 16, help="rays per beam (default 65,536)")
    args = ap.parse_args()
    spec = {"model": "microsurface", "rms_slope": 0.3, "size": 256, "rays": args.rays}
    nodes = int(np.prod(layout_param("spherical4", args.resolution).shape))
    folder = tempfile.mkdtemp(prefix="bench-cluster-")
    numba.set_num_threads(1)  # the serial reference on one core, as each worker
    serial = tabulate(spec, "spherical4", args.resolution, f"{folder}/serial.h5", serial=True, progress=False)
    with tables.open(serial.path, lazy=False) as f:
        reference = np.asarray(f["tabulated"].values)
    print(f"microsurface, {args.rays} rays per node, spherical4 at {args.resolution:g}°: {nodes:,} nodes in "
          f"{serial.chunks} tasks\n")
    print("| run | wall s | parallel efficiency | Dask overhead per task (ms) | equals serial |")
    print("|---|---|---|---|---|")
    print(f"| serial (this process) | {serial.wall_s:.1f} | 1.00 | - | - |")
    for workers in (1, 2):
        with dask_client(workers=workers) as client:
            client.run(lambda: None)  # workers up before the clock starts
            run = tabulate(spec, "spherical4", args.resolution, f"{folder}/dask{workers}.h5", scheduler=client,
                           progress=False)
            cost = overhead_per_task(client)
        with tables.open(run.path, lazy=False) as f:
            same = np.array_equal(np.asarray(f["tabulated"].values), reference)
        print(f"| Dask, {workers} worker(s) | {run.wall_s:.1f} | {serial.wall_s / (workers * run.wall_s):.2f} | "
              f"{cost * 1e3:.2f} | {'yes' if same else 'NO'} |", flush=True)
    full = dict(spec, rays=1 << 16)
    t_node = per_node_seconds(full)
    core_h = t_node * MERL_NODES / 3600
    tasks = 90  # one θh slab per task at MERL resolution
    per_task = MERL_NODES / tasks * t_node
    wall_100 = math.ceil(tasks / 100) * per_task + tasks * cost
    print(f"\nprojection, MERL resolution ({MERL_NODES:,} nodes), default microsurface (65,536 rays per node, "
          f"{t_node * 1e3:.1f} ms per node measured here): {core_h:.1f} core-hours; on 100 workers, one θh slab "
          f"per task ({tasks} tasks of {per_task / 60:.1f} min each, Dask's {cost * 1e3:.1f} ms per task beside "
          f"them): {wall_100 / 60:.1f} min wall")


if __name__ == "__main__":
    main()
