"""Tables larger than memory: building with ``gonio tabulate`` and querying out of core (issue 16 sec. 3).

1. **Build.** ``gonio tabulate gold-ggx --layout spherical4`` (anisotropic 4-D grid,
   float32, gzip4) at 5°, 3° and 2°, on an embedded cluster of 2 worker processes and
   serially, each in a subprocess whose process tree is sampled every 20 ms (psutil):
   wall time, the peak resident memory of the writing process and of the largest worker,
   and the file's bytes.  The writer holds at most 2 chunks per worker of 4 MiB each, so
   memory does not grow with the table: the 1° figures (12.6 GB of float32) are projected
   from 2° with the measured scaling (time × 16 cells, memory flat).
2. **Query.** 10^6 random pairs (uniform in solid angle on both hemispheres) on the 2°
   table: in memory (loaded whole), out of core with a cold 256 MiB cache (every slab read
   from disk and inflated), and the same pairs confined to one θi cell (the access pattern
   of a renderer's one light, or of a slice).  Bytes read per query are the uncompressed
   slab bytes :class:`tables.lazy.LazyGrid` fetched.

The bound of a random batch out of core: 10^6 pairs over 6.6·10^7 cells touch every slab,
so the whole table is read and inflated once; its time is the disk's and gzip's, measured
here as the cold batch.  Run: ``.venv/bin/python bench/bench_scale.py [--resolutions 4 3 2]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import psutil

import tables

N_QUERIES = 1_000_000


def watch(cmd: list[str]) -> dict[str, float]:
    """Run ``cmd``; wall seconds and peak RSS (bytes) of it and of its largest child."""
    start = time.perf_counter()
    proc = psutil.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    writer = worker = 0
    while proc.poll() is None:
        try:
            writer = max(writer, proc.memory_info().rss)
            for child in proc.children(recursive=True):
                worker = max(worker, child.memory_info().rss)
        except psutil.Error:
            pass
        time.sleep(0.02)
    out = proc.stdout.read().decode()
    if proc.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}): {out}")
    return {"wall_s": time.perf_counter() - start, "writer_rss": writer, "worker_rss": worker}


def build(folder: str, res: float, serial: bool) -> tuple[str, dict[str, float]]:
    path = os.path.join(folder, f"gold-{res:g}deg-{'serial' if serial else 'dask'}.h5")
    cmd = [sys.executable, "-m", "gonio.cli", "tabulate", "gold-ggx", "--layout", "spherical4", "--resolution",
           f"{res:g}", "--out", path, "--quiet"] + (["--serial"] if serial else ["--workers", "2"])
    fig = watch(cmd)
    fig["file_bytes"] = os.path.getsize(path)
    return path, fig


def random_pairs(n: int, seed: int, theta_i: tuple[float, float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)

    def dirs(lo_cos: float, hi_cos: float) -> np.ndarray:
        c = rng.uniform(lo_cos, hi_cos, n)
        s = np.sqrt(1 - c * c)
        p = rng.uniform(0, 2 * np.pi, n)
        return np.stack([s * np.cos(p), s * np.sin(p), c], axis=-1)

    wi = dirs(0.0, 1.0) if theta_i is None else dirs(np.cos(theta_i[1]), np.cos(theta_i[0]))
    return wi, dirs(0.0, 1.0)


def query(path: str, lazy: bool, pairs: tuple[np.ndarray, np.ndarray], cache: int = 256 << 20) -> dict[str, float]:
    with tables.open(path, lazy=lazy, cache_bytes=cache) as f:
        t = f["tabulated"]
        start = time.perf_counter()
        t.eval(*pairs)
        wall = time.perf_counter() - start
        read = t.values.bytes_read if lazy else 0
    return {"wall_s": wall, "bytes_per_query": read / len(pairs[0]), "bytes_read": read}


def inflate_all(path: str) -> float:
    """Seconds to read and inflate every slab of the table once (no lookup): the I/O bound."""
    with tables.open(path, lazy=True, cache_bytes=0) as f:
        grid = f["tabulated"].values
        start = time.perf_counter()
        buf = np.empty(grid.shape[1:], dtype=grid.dtype)
        for i in range(grid.shape[0]):
            grid.dataset.read_direct(buf, np.s_[i])
        return time.perf_counter() - start


def draw_task_graph(path: str) -> None:
    """The picture of docs/scale.md: ``gonio tabulate``'s task graph and its one writer."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.2))
    ax.set_axis_off()
    ax.set_xlim(0, 10)
    ax.set_ylim(0, 5)

    def box(x, y, text, color):
        ax.text(x, y, text, ha="center", va="center", fontsize=8.5,
                bbox={"boxstyle": "round,pad=0.4", "fc": color, "ec": "0.3"})

    def arrow(x0, y0, x1, y1):
        ax.annotate("", (x1, y1), (x0, y0), arrowprops={"arrowstyle": "->", "color": "0.35"})

    box(1.1, 2.5, "sample spec\n+ layout + resolution\n(client)", "#e8eef7")
    for k, y in enumerate((4.3, 3.4, 2.5, 1.6, 0.7)):
        label = "…" if k == 3 else f"evaluate_chunk k={k if k < 3 else 'n-1'}\n(a worker: sample built once)"
        box(4.3, y, label, "#fdf1dc")
        if k != 3:
            arrow(2.2, 2.5, 3.1, y)
            arrow(5.5, y, 6.6, 2.5)
    box(7.6, 2.5, "as_completed\n≤ 2 tasks per worker in flight\nGridBuild.write(k)\n(client: the only writer)",
        "#e3f3e3")
    box(9.3, 3.6, "out.h5.partial\nvalues, mask,\nbuild_done[k]", "#f2f2f2")
    box(9.3, 1.3, "out.h5\n(renamed when\nevery chunk is in)", "#f2f2f2")
    arrow(8.8, 2.9, 9.1, 3.2)
    arrow(9.3, 3.0, 9.3, 1.9)
    ax.set_title("gonio tabulate: one task per storage chunk, one writer", fontsize=10)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--resolutions", type=float, nargs="+", default=[5.0, 3.0, 2.0])
    ap.add_argument("--keep", help="folder to keep the tables in (default: a temporary one)")
    ap.add_argument("--picture", metavar="PNG", help="draw the task graph of docs/scale.md there and stop")
    args = ap.parse_args()
    if args.picture:
        draw_task_graph(args.picture)
        return
    folder = args.keep or tempfile.mkdtemp(prefix="bench-scale-")
    os.makedirs(folder, exist_ok=True)
    print(f"tables in {folder}\n")
    print("| resolution | cells | how | wall s | writer peak MiB | worker peak MiB | file MiB |")
    print("|---|---|---|---|---|---|---|")
    built = {}
    for res in args.resolutions:
        for serial in (False, True):
            path, fig = build(folder, res, serial)
            cells = int(np.prod(tables.open(path)["tabulated"].param.shape))
            print(f"| {res:g}° | {cells:,} | {'serial' if serial else 'Dask, 2 workers'} | {fig['wall_s']:.1f} | "
                  f"{fig['writer_rss'] / 2**20:.0f} | {fig['worker_rss'] / 2**20:.0f} | {fig['file_bytes'] / 2**20:.0f} |",
                  flush=True)
            if not serial:
                built[res] = (path, cells, fig)
    finest = min(args.resolutions)
    path, cells, fig = built[finest]
    scale = (finest / 1.0) ** 4
    print(f"\nprojected 1° (×{scale:g} cells of {finest:g}°, 12.6 GB float32): Dask 2 workers "
          f"{fig['wall_s'] * scale / 60:.1f} min, writer peak {fig['writer_rss'] / 2**20:.0f} MiB, "
          f"worker peak {fig['worker_rss'] / 2**20:.0f} MiB (chunk-bounded, flat in the table's size)\n")
    pairs = random_pairs(N_QUERIES, 0)
    one_slab = random_pairs(N_QUERIES, 1, (np.radians(31.0), np.radians(31.9)))
    rows = [("in memory", query(path, False, pairs)),
            ("out of core, cold 256 MiB cache", query(path, True, pairs)),
            ("out of core, one θi cell", query(path, True, one_slab)),
            ("in memory, one θi cell", query(path, False, one_slab))]
    with tables.open(path, lazy=True) as f:
        slab = f["tabulated"].values.slab_bytes
    print(f"queries: 10^6 pairs on the {finest:g}° table ({cells * 12 / 2**20:.0f} MiB float32, one slab "
          f"{slab / 2**20:.1f} MiB)\n")
    print("| table | wall s | × in memory | bytes read / query | slabs read |")
    print("|---|---|---|---|---|")
    base = rows[0][1]["wall_s"]
    for name, q in rows:
        print(f"| {name} | {q['wall_s']:.2f} | {q['wall_s'] / base:.1f} | {q['bytes_per_query']:,.0f} | "
              f"{q['bytes_read'] / slab:.0f} |")
    cold = rows[1][1]["wall_s"]
    bound = inflate_all(path) + base
    print(f"\nbound of a random batch out of core: read + inflate every slab once, then the in-memory lookup: "
          f"{bound:.2f} s = {bound / base:.1f}× in memory; the batch took {cold / bound:.2f}× the bound")
    print(f"\nprojected 1°: a random batch reads the whole table ({cells * 12 * scale / 2**30:.1f} GiB): "
          f"~{cold * scale:.0f} s cold; a batch in one θi cell reads 2 slabs whatever the table's size")


if __name__ == "__main__":
    main()
