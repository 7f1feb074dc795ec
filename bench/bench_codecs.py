"""Benchmark: every codec on 90x90x180x3 tables (the MERL layout): size, speed and error.

For each material (a GGX gold and the real RGL-EPFL materials, resampled at the nodes of
the layout their declared symmetries allow, :func:`tables.param.layout_for`: the MERL
layout ``halfdiff3(90, 90, 180)`` for the gold, the unfolded ``halfdiff3u(90, 90, 360)``
for the measured materials, which never declare reciprocity) and each codec configuration, prints: stored bytes (payload
after the HDF5 filters, :attr:`EncodedTable.nbytes`), the ratio to raw MERL float64
(34,992,012 bytes), encode and decode wall seconds, Mqueries/s of ``eval`` on the encoded
form (``--queries`` random pairs), and the metrics of :func:`tables.metrics.compare`
against the sample itself, the analytic model or the RGL file's own reader (cosine-weighted
relative RMSE, θ < 80°; the lobe-sampled relative RMSE over the whole hemispheres; log
RMSE; max relative error; albedo error; PSNR in dB of a 64 x 64 point-lit sphere, linear
RGB).  The column ``vsTab`` is the cosine-weighted RMSE against the resampled
90x90x180 table, labelled as such: it shows how much of the error is the codec's and how
much the layout's.
Queries are timed on one thread (``single_threaded``: on this shared 2-core machine threads
only add contention).  A summary averages the RGL materials per codec and marks
the configurations meeting the issue's goal (<= 1 % of raw at <= 2 % cos-weighted RMSE).

The PCA basis (Nielsen et al. 2015 mapping; 100 Ngan presets + 30 analytic samples) is
built on ``halfdiff3(45, 45, 90)``: the full MERL layout would need ~4.5 GB of training
matrix.  Its shared bytes are printed once; per material it stores k float32 numbers.

Run: ``.venv/bin/python bench/bench_codecs.py [--materials N] [--queries 1000000] [--codecs LABEL ...]``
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
from tables.errors import TableError
from tables.metrics import compare, sample_pairs
from tables.param import layout_for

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
    """The sample on the MERL-resolution layout its symmetries allow: halfdiff3 for a
    reciprocal model, the unfolded halfdiff3u (90 x 90 x 360) for measured materials."""
    param = layout_for(brdf, *shape)
    wi, wo = node_directions(param)
    return Table(param, brdf.eval(wi, wo).reshape(param.shape + (brdf.channels,)))


def materials(limit: int | None) -> list[tuple[str, object, Table]]:
    """(name, the sample itself, its 90x90x180 table) per material."""
    gold = Microfacet(Distribution("ggx", 0.1, 0.1), Fresnel.metal("Au"))
    out = [("ggx-gold a=0.1", gold, tabulate(gold))]
    if RGL.exists():
        from tables.formats.rgl import read_rgl

        for path in sorted(RGL.glob("*.bsdf"))[:limit]:
            material = read_rgl(path)
            out.append((path.stem, material, tabulate(material)))
    return out


def run_one(truth, table: Table, codec: str, params: dict, basis, queries: tuple) -> dict:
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
    row.update(compare(truth, enc, n=1 << 16, seed=1, images=True))
    row["vs_table"] = compare(table, enc, n=1 << 16, seed=1, albedo=False)["cos_rel_rmse"]
    return row


HEADER = (f"{'codec':34s} {'bytes':>10s} {'% raw':>8s} {'enc s':>7s} {'dec s':>7s} {'Mq/s':>6s} "
          f"{'cosRMSE':>8s} {'lobeRMSE':>8s} {'logRMSE':>8s} {'maxRel':>8s} {'albedo':>7s} {'PSNR':>6s} {'vsTab':>7s}")


def fmt(name: str, r: dict) -> str:
    return (f"{name:34s} {r['bytes']:10d} {100 * r['ratio']:8.4f} {r['encode_s']:7.2f} {r['decode_s']:7.2f} "
            f"{r['mq_s']:6.1f} {r['cos_rel_rmse']:8.4f} {r['lobe_rel_rmse']:8.4f} {r['log_rmse']:8.4f} "
            f"{r['max_rel_error']:8.3g} {r['albedo_error']:7.4f} {min(r['psnr_db'], 999.0):6.1f} {r['vs_table']:7.4f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--materials", type=int, default=None, help="number of RGL materials (default all)")
    ap.add_argument("--queries", type=int, default=1_000_000)
    ap.add_argument("--codecs", nargs="*", default=None,
                    help="only the configurations whose label contains one of these (e.g. 'lossless' 'step=0.0625')")
    args = ap.parse_args()
    configs = [c for c in CONFIGS if not args.codecs or any(k in label(*c) for k in args.codecs)]
    queries = sample_pairs(args.queries, seed=9, theta_max=np.pi / 2)
    t0 = time.perf_counter()
    basis = None
    if any(codec == "pca" for codec, _ in configs):
        basis = build_basis(training_brdfs(), halfdiff3(45, 45, 90), n_components=16)
        print(f"PCA basis: 130 training materials on halfdiff3(45, 45, 90), 16 components, "
              f"{basis.nbytes:,} shared bytes, built in {time.perf_counter() - t0:.1f} s")
    results: dict[str, list[dict]] = {}
    for name, truth, table in materials(args.materials):
        print(f"\n## {name}  ({table.param!r} x3 table; % raw is of raw MERL float64 = {RAW_MERL:,} bytes)\n{HEADER}")
        for codec, params in configs:
            try:
                r = run_one(truth, table, codec, params, basis, queries)
            except TableError as exc:  # e.g. the PCA basis lives on the folded layout
                print(f"{label(codec, params):34s} n/a on {table.param.kind}: {str(exc)[:80]}", flush=True)
                continue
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
