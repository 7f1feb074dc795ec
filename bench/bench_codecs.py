"""Benchmark: every codec on 90x90x180x3 tables (the MERL layout): size, speed and error.

For each material (a GGX gold and the real RGL-EPFL materials, resampled at the nodes of
``halfdiff3(90, 90, 180)``) and each codec configuration, prints: stored bytes (payload
after the HDF5 filters, :attr:`EncodedTable.nbytes`), the ratio to raw MERL float64
(34,992,012 bytes), encode and decode wall seconds, Mqueries/s of ``eval`` on the encoded
form (``--queries`` random pairs), and the metrics of :func:`tables.metrics.compare`
against the 90x90x180 table (cosine-weighted relative RMSE, θ < 80°; log RMSE; max
relative error; albedo error; PSNR in dB of a 64 x 64 point-lit sphere, linear RGB).
Queries are timed on one thread (``single_threaded``: on this shared 2-core machine threads
only add contention).  A summary averages the RGL materials per codec and marks
the configurations meeting the issue's goal (<= 1 % of raw at <= 2 % cos-weighted RMSE).

The PCA basis (Nielsen et al. 2015 mapping; 100 Ngan presets + 30 analytic samples) is
built on ``halfdiff3(45, 45, 90)``: the full MERL layout would need ~4.5 GB of training
matrix.  Its shared bytes are printed once; per material it stores k float32 numbers.

Run: ``.venv/bin/python bench/bench_codecs.py [--materials N] [--queries 1000000]``
"""

from __future__ import annotations

import argparse
import pathlib
import time

import numpy as np

from sim.brdf import Distribution, Microfacet
from sim.fresnel import Fresnel
from tables import Table, halfdiff3
from tables.codecs import build_basis, encode, training_brdfs
from tables.codecs.base import node_directions
from tables.codecs.threads import single_threaded
from tables.metrics import compare, sample_pairs

RAW_MERL = 34_992_012
RGL = pathlib.Path(__file__).resolve().parents[1].parent / "shared" / "data" / "measured" / "rgl"
CONFIGS = [
    ("lossless", {}),
    ("quantized", {"mode": "log-u16"}),
    ("quantized", {"mode": "log-u16", "step": 1 / 16}),
    ("quantized", {"mode": "log-u16", "step": 1 / 12, "eps": 1e-2}),
    ("quantized", {"mode": "float16"}),
    ("quantized", {"mode": "mantissa", "bits": 6}),
    ("quantized", {"mode": "mantissa", "bits": 3}),
    ("lowrank", {"rank": 4}),
    ("lowrank", {"rank": 10}),
    ("lowrank", {"rank": 16}),
    ("lowrank", {"rank": 10, "mapping": "log"}),
    ("pca", {"k": 16}),
    ("pca", {"k": 16, "cells": 60}),
    ("fit", {"model": "ggx"}),
    ("fit", {"model": "cook-torrance"}),
    ("fit", {"model": "lafortune"}),
]


def label(codec: str, params: dict) -> str:
    return codec + "".join(f" {k}={v:.4g}" if isinstance(v, float) else f" {k}={v}" for k, v in params.items())


def tabulate(brdf, shape=(90, 90, 180)) -> Table:
    param = halfdiff3(*shape)
    wi, wo = node_directions(param)
    return Table(param, brdf.eval(wi, wo).reshape(param.shape + (brdf.channels,)))


def materials(limit: int | None) -> list[tuple[str, Table]]:
    out = [("ggx-gold a=0.1", tabulate(Microfacet(Distribution("ggx", 0.1, 0.1), Fresnel.metal("Au"))))]
    if RGL.exists():
        from tables.formats.rgl import read_rgl

        for path in sorted(RGL.glob("*.bsdf"))[:limit]:
            out.append((path.stem, tabulate(read_rgl(path))))
    return out


def run_one(table: Table, codec: str, params: dict, basis, queries: tuple) -> dict:
    kw = dict(params)
    if codec == "pca":
        kw["basis"] = basis
        if "cells" in kw:
            kw["cells"] = basis.sample_cells(int(kw["cells"]), kw.get("k"))
    enc = encode(table, codec, **kw)
    t0 = time.perf_counter()
    enc.decode()
    decode_s = time.perf_counter() - t0
    wi, wo = queries
    enc.eval(wi[:1000], wo[:1000])  # warm caches (decoded table of PCA, compiled kernels)
    with single_threaded():
        t0 = time.perf_counter()
        enc.eval(wi, wo)
        mq = wi.shape[0] / (time.perf_counter() - t0) / 1e6
    row = {"bytes": enc.nbytes, "ratio": enc.nbytes / RAW_MERL, "encode_s": enc.encode_seconds,
           "decode_s": decode_s, "mq_s": mq}
    row.update(compare(table, enc, n=1 << 16, seed=1, images=True))
    return row


HEADER = (f"{'codec':34s} {'bytes':>10s} {'% raw':>8s} {'enc s':>7s} {'dec s':>7s} {'Mq/s':>6s} "
          f"{'cosRMSE':>8s} {'logRMSE':>8s} {'maxRel':>8s} {'albedo':>7s} {'PSNR':>6s}")


def fmt(name: str, r: dict) -> str:
    return (f"{name:34s} {r['bytes']:10d} {100 * r['ratio']:8.4f} {r['encode_s']:7.2f} {r['decode_s']:7.2f} "
            f"{r['mq_s']:6.1f} {r['cos_rel_rmse']:8.4f} {r['log_rmse']:8.4f} {r['max_rel_error']:8.3g} "
            f"{r['albedo_error']:7.4f} {min(r['psnr_db'], 999.0):6.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--materials", type=int, default=None, help="number of RGL materials (default all)")
    ap.add_argument("--queries", type=int, default=1_000_000)
    args = ap.parse_args()
    queries = sample_pairs(args.queries, seed=9, theta_max=np.pi / 2)
    t0 = time.perf_counter()
    basis = build_basis(training_brdfs(), halfdiff3(45, 45, 90), n_components=16)
    print(f"PCA basis: 130 training materials on halfdiff3(45, 45, 90), 16 components, "
          f"{basis.nbytes:,} shared bytes, built in {time.perf_counter() - t0:.1f} s")
    results: dict[str, list[dict]] = {}
    for name, table in materials(args.materials):
        print(f"\n## {name}  (90x90x180x3 table; raw MERL float64 = {RAW_MERL:,} bytes)\n{HEADER}")
        for codec, params in CONFIGS:
            r = run_one(table, codec, params, basis, queries)
            print(fmt(label(codec, params), r), flush=True)
            if not name.startswith("ggx"):
                results.setdefault(label(codec, params), []).append(r)
    if results:
        print(f"\n## Mean over {len(next(iter(results.values())))} RGL materials "
              f"(goal: <= 1 % of raw at <= 2 % cos-weighted RMSE; * = met)\n{HEADER}")
        for lab, rows in results.items():
            mean = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
            mean["bytes"] = int(round(mean["bytes"]))
            ok = mean["ratio"] <= 0.01 and mean["cos_rel_rmse"] <= 0.02
            print(fmt(lab, mean) + (" *" if ok else ""))


if __name__ == "__main__":
    main()
