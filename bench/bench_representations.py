"""Benchmark: rate-distortion of every representation on the real RGL-EPFL materials.

For each material (``/work/shared/data/measured/rgl/*.bsdf``, read with
:func:`tables.formats.rgl.read_rgl`, whose ``eval`` is the truth), prints

* the non-reciprocity bound: E[(f + fᵀ)/2] with fᵀ(wi, wo) = f(wo, wi), the error of the
  symmetric part of the data against the data, i.e. what the best reciprocal representation
  misses (exactly so for a metric symmetric in wi, wo; ours weighs cosθi, so it is an estimate);
* for each representation its stored bytes (every number at the precision stored) and its
  error against the material: the cosine-weighted relative RMSE of
  :func:`tables.metrics.cosine_weighted_rel_rmse` on ``--pairs`` direction pairs from
  :func:`tables.metrics.sample_pairs` (θ < 80°, a seed no fit uses), and, for the factored
  codec, its error against the data's symmetric part (how much of the miss is the data's
  non-reciprocity) and the fit's largest residual region;
* the representations: the factored codec (:mod:`tables.codecs.factored`) at several node
  counts, lobe counts and precisions, fitted to the material directly (scattered samples,
  no grid; "best of 4": four fits on independent sample sets, the one kept chosen on
  validation pairs drawn apart from the fits and from the bench's pairs), the residual codec (:mod:`tables.codecs.residual`: the 2-lobe factored fit
  times an int8 log-ratio table on a coarse unfolded half/difference grid), the warped-codes
  codec (:mod:`tables.codecs.warpcodes`: the file's own warped table, D and σ in float16,
  its values as signed-log int16 codes at several steps; a lossy re-encoding of what the
  material is, so its error is its rounding, not a model's), and the grid codecs of
  :mod:`tables.codecs` on ``Table.from_brdf(material, layout_for(material, ...))`` tables
  (quantized log-u16, low-rank, the GGX fit);
* the anchors: Bagher et al. 2016, ~3.2 KB per MERL material (90 float32 nodes x 3 factors
  x 3 channels); Ngan et al. 2005, analytic fits of a few dozen bytes.

Summary (the targets of issue 13, section 3): the median over materials of the fewest
factored bytes at <= 5 % error (target <= 3,200), and the number of materials whose best
representation of any kind within 32 KB is within 2 % (target >= 6 of 8).

Plot: ``docs/img/representations_rd.png``, bytes against error per material.

Run: ``.venv/bin/python bench/bench_representations.py [--quick] [--materials a,b]
[--pairs 65536]``
"""

from __future__ import annotations

import argparse
import math
import pathlib
import statistics
import time


from tables import Table
from tables.param import layout_for
from tables.codecs import encode
from tables.codecs.factored import factored_from_brdf
from tables.codecs.residual import residual_from_brdf
from tables.codecs.threads import single_threaded
from tables.codecs.warpcodes import encode_warped
from tables.formats.rgl import read_rgl
from tables.metrics import cosine_weighted_rel_rmse, error_concentration, sample_pairs

ROOT = pathlib.Path(__file__).resolve().parents[1]
RGL = ROOT.parent / "shared" / "data" / "measured" / "rgl"
PLOT = ROOT / "docs" / "img" / "representations_rd.png"
INF = float("inf")
#: Factored configurations: (label, fit options).  eps = inf fits the cosine-weighted L2
#: metric itself; eps = 1 is the relative-error (log-like) space of Bagher et al. 2016.
FACTORED = [
    ("factored 32/16 1 lobe f16", {"nodes": (32, 16, 16, 16), "eps": INF}),
    ("factored 90/32 1 lobe f16", {"nodes": (90, 32, 32, 32), "eps": INF}),
    ("factored 90/32 1 lobe rel. f16", {"nodes": (90, 32, 32, 32), "eps": 1.0}),
    ("factored 90/32 2 lobes f16", {"nodes": (90, 32, 32, 32), "eps": INF, "lobes": 2}),
    ("factored 90/32 3 lobes f16", {"nodes": (90, 32, 32, 32), "eps": INF, "lobes": 3, "polish": 12}),
    ("factored 90/32 3 lobes f16 best of 4", {"nodes": (90, 32, 32, 32), "eps": INF, "lobes": 3, "polish": 12,
                                              "restarts": 4}),
]
QUICK = {"factored 32/16 1 lobe f16", "factored 90/32 1 lobe f16", "factored 90/32 2 lobes f16"}
#: Grid codecs: (label, halfdiff3 shape, codec, params).
#: The grid is :func:`tables.param.layout_for` the material: RGL data declare isotropy but not
#: reciprocity, so φd spans [0, 2π) with twice the cells given here (halfdiff3u).
GRIDS = [
    ("quantized log-u16 16x16x2·16", (16, 16, 16), "quantized", {"mode": "log-u16", "step": 1 / 12, "eps": 1e-2}),
    ("quantized log-u16 32x32x2·32", (32, 32, 32), "quantized", {"mode": "log-u16", "step": 1 / 12, "eps": 1e-2}),
    ("lowrank r4 45x45x2·45", (45, 45, 45), "lowrank", {"rank": 4}),
    ("fit ggx 45x45x2·45", (45, 45, 45), "fit", {"model": "ggx"}),
]
QUICK_GRIDS = {"quantized log-u16 16x16x2·16", "lowrank r4 45x45x2·45", "fit ggx 45x45x2·45"}
#: Residual codec (:mod:`tables.codecs.residual`): the 2-lobe factored fit times a log-ratio
#: table of int8 codes (step 1/32 nat) on ``layout_for(material, *shape)``: (label, shape).
RESIDUAL_BASE = "factored 90/32 2 lobes f16"
RESIDUALS = [
    ("residual 16x16x2·16 int8", (16, 16, 16)),
    ("residual 24x24x2·24 int8", (24, 24, 24)),
    ("residual 32x32x2·32 int8", (32, 32, 32)),
]
#: Warped-codes codec (:mod:`tables.codecs.warpcodes`) on the file's own warp: (label, step).
WARPED = [
    ("warped codes step 1/4", 1 / 4),
    ("warped codes step 1/8", 1 / 8),
    ("warped codes step 1/16", 1 / 16),
    ("warped codes step 1/32", 1 / 32),
]
QUICK_WARPED = {"warped codes step 1/8", "warped codes step 1/16"}
ANCHORS = [("Bagher et al. 2016 (MERL)", 3200), ("Ngan et al. 2005 analytic fits", 56)]
TARGET_BYTES, TARGET_ERROR, ANY_BYTES, ANY_ERROR = 3200, 0.05, 32 * 1024, 0.02


def measure(material, test, pairs) -> float:
    wi, wo, f = pairs
    return cosine_weighted_rel_rmse(f, test.eval(wi, wo), wi[:, 2])


def factored_rows(material, pairs, sym, configs, samples) -> list[dict]:
    rows = []
    for label, opts in configs:
        start = time.perf_counter()
        enc = factored_from_brdf(material, samples=samples, seed=11, **opts)
        wall = time.perf_counter() - start
        g = enc.eval(pairs[0], pairs[1])
        err_sym = cosine_weighted_rel_rmse(sym, g, pairs[0][:, 2])
        spike = error_concentration(pairs[2], g, pairs[0][:, 2])
        worst = max((k for k in enc.residual if k != "all"), key=lambda k: enc.residual[k])
        rows.append({"label": label, "family": "factored", "bytes": enc.nbytes, "error": measure(material, enc, pairs),
                     "error_sym": err_sym, "wall_s": wall, "model": enc,
                     "note": f"vs sym {err_sym:6.2%}; worst region {worst} {enc.residual[worst]:.1%}; "
                             f"90 % of err² in {spike:,} of {len(g):,} pairs"})
    return rows


def residual_rows(material, pairs, base_rows: list[dict], configs) -> list[dict]:
    """The residual codec on the base fitted by ``RESIDUAL_BASE`` (its fit time not counted again)."""
    base = next((r["model"] for r in base_rows if r["label"] == RESIDUAL_BASE), None)
    if base is None:
        return []
    rows = []
    for label, shape in configs:
        start = time.perf_counter()
        enc = residual_from_brdf(material, shape, base=base)
        rows.append({"label": label, "family": "residual", "bytes": enc.nbytes, "error": measure(material, enc, pairs),
                     "wall_s": time.perf_counter() - start,
                     "note": f"base {base.nbytes:,} B + codes; {enc.params['clipped']} codes clipped"})
    return rows


def warped_rows(material, pairs, configs) -> list[dict]:
    """The warped-codes codec on the material's own warped table (an RGL file is one)."""
    rows = []
    for label, step in configs:
        start = time.perf_counter()
        enc = encode_warped(material, step)
        rows.append({"label": label, "family": "warped-codes", "bytes": enc.nbytes, "error": measure(material, enc, pairs),
                     "wall_s": time.perf_counter() - start, "note": "the file's warp; D, σ float16"})
    return rows


def grid_rows(material, pairs, configs) -> list[dict]:
    rows, tables = [], {}
    for label, shape, codec, params in configs:
        start = time.perf_counter()
        if shape not in tables:
            tables[shape] = Table.from_brdf(material, layout_for(material, *shape))
        enc = encode(tables[shape], codec, **params)
        rows.append({"label": label, "family": codec, "bytes": enc.nbytes, "error": measure(material, enc, pairs),
                     "wall_s": time.perf_counter() - start, "note": ""})
    return rows


def print_material(name: str, bound: float, rows: list[dict]) -> None:
    print(f"\n== {name}: non-reciprocity bound (error of (f + fᵀ)/2) {bound:.2%}")
    print(f"   {'representation':34s} {'bytes':>9s} {'error':>8s} {'wall s':>7s}")
    for r in sorted(rows, key=lambda r: r["bytes"]):
        print(f"   {r['label']:34s} {r['bytes']:9,d} {r['error']:8.2%} {r['wall_s']:7.1f}  {r['note']}", flush=True)
    front = pareto(rows)
    print("   rate-distortion front: " + ", ".join(f"{r['bytes']:,} B -> {r['error']:.2%}" for r in front))
    for anchor, nbytes in ANCHORS:
        print(f"   anchor: {anchor}: ~{nbytes:,} B")


def pareto(rows: list[dict]) -> list[dict]:
    front, best = [], math.inf
    for r in sorted(rows, key=lambda r: (r["bytes"], r["error"])):
        if r["error"] < best:
            front.append(r)
            best = r["error"]
    return front


def limit_note(bound: float, rows: list[dict]) -> str:
    """What limits a material that misses a target: its non-reciprocity or the model."""
    fac = min((r for r in rows if r["family"] == "factored"), key=lambda r: r["error"])
    if bound >= TARGET_ERROR:
        return f"the data's own non-reciprocity ({bound:.1%} >= 5 %)"
    if fac["error_sym"] < 0.6 * fac["error"]:
        return (f"non-reciprocity beyond G/G' (best factored {fac['error']:.1%}, "
                f"{fac['error_sym']:.1%} vs the symmetric part)")
    return f"the model's separability (best factored {fac['error']:.1%}; {fac['note'].split('; ')[1]})"


def _fewest_within(rows: list[dict], error: float) -> dict | None:
    """The row of fewest bytes within ``error`` (ties: the smaller error), or None."""
    ok = [r for r in rows if r["error"] <= error and r["bytes"] <= ANY_BYTES]
    return min(ok, key=lambda r: (r["bytes"], r["error"])) if ok else None


def summarize(results: dict[str, tuple[float, list[dict]]]) -> None:
    print("\n== summary (errors against each material's own eval)")
    fewest, within, within_models = [], 0, 0
    for name, (bound, rows) in results.items():
        ok = [r["bytes"] for r in rows if r["family"] == "factored" and r["error"] <= TARGET_ERROR]
        small = [r for r in rows if r["bytes"] <= ANY_BYTES]
        best = min(small, key=lambda r: r["error"]) if small else None
        hit = best is not None and best["error"] <= ANY_ERROR
        within += hit
        cheap = _fewest_within(rows, ANY_ERROR)
        model = _fewest_within([r for r in rows if r["family"] != "warped-codes"], ANY_ERROR)
        within_models += model is not None
        fewest.append(min(ok) if ok else math.inf)
        miss = "" if ok and hit else f"  limited by {limit_note(bound, rows)}"
        print(f"   {name:26s} bound {bound:6.2%}  fewest factored bytes at <= 5 %: "
              f"{(f'{min(ok):,}' if ok else 'none'):>7s}  best <= 32 KB: {best['label'] if best else '-'} "
              f"{best['error'] if best else math.nan:.2%}{miss}")
        print(f"   {'':26s} fewest bytes within 2 %: "
              + (f"{cheap['label']} {cheap['bytes']:,} B ({cheap['error']:.2%})" if cheap else "none <= 32 KB")
              + "; without the file's warp: "
              + (f"{model['label']} {model['bytes']:,} B ({model['error']:.2%})" if model else "none <= 32 KB"))
    med = statistics.median(fewest)
    print(f"   median fewest factored bytes at <= 5 %: {med if math.isinf(med) else f'{med:,.0f}'} (target <= 3,200)")
    print(f"   materials within 2 % at <= 32 KB (any representation): {within} of {len(results)} (target >= 6 of 8)")
    print(f"   of which without the file's own warp (models, grids, residual): {within_models} of {len(results)}")


def plot(results: dict[str, tuple[float, list[dict]]], path: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(results)
    cols = min(4, n)
    fig, axes = plt.subplots((n + cols - 1) // cols, cols, figsize=(4.2 * cols, 3.6 * ((n + cols - 1) // cols)),
                             squeeze=False)
    markers = {"factored": "o", "residual": "P", "warped-codes": "X", "quantized": "s", "lowrank": "^", "fit": "D"}
    for ax, (name, (bound, rows)) in zip(axes.flat, results.items()):
        for family, marker in markers.items():
            pts = [r for r in rows if r["family"] == family]
            if pts:
                ax.scatter([r["bytes"] for r in pts], [r["error"] for r in pts], marker=marker, label=family)
        front = pareto(rows)
        ax.step([r["bytes"] for r in front], [r["error"] for r in front], where="post", color="k", lw=0.8)
        ax.axhline(bound, ls="--", color="gray", lw=0.8, label="non-reciprocity")
        for y in (TARGET_ERROR, ANY_ERROR):
            ax.axhline(y, ls=":", color="red", lw=0.6)
        for anchor, nbytes in ANCHORS:
            ax.axvline(nbytes, ls="-.", color="green", lw=0.6)
        ax.set(xscale="log", yscale="log", title=name, xlabel="stored bytes", ylabel="cos-weighted rel. RMSE")
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"\nplot: {path}")


def speed(material, samples: int, n: int = 1 << 19) -> None:
    """Queries per second of ``eval`` (one thread): factored models against a linear table."""
    wi, wo = sample_pairs(n, seed=7)
    models = [("table 90x90x2·90, linear", Table.from_brdf(material, layout_for(material, 90, 90, 90)))]
    for lobes in (1, 2):
        models.append((f"factored 90/32, {lobes} lobe(s)",
                       factored_from_brdf(material, samples=samples, seed=11, nodes=(90, 32, 32, 32), lobes=lobes,
                                          eps=INF, iterations=3, polish=3)))
    print("\n== eval speed (one thread, random pairs)")
    for label, model in models:
        model.eval(wi[:1024], wo[:1024])
        start = time.perf_counter()
        model.eval(wi, wo)
        print(f"   {label:28s} {n / (time.perf_counter() - start) / 1e6:6.2f} Mqueries/s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--materials", default="", help="comma-separated stems (default: all 8)")
    ap.add_argument("--quick", action="store_true", help="fewer configurations and pairs")
    ap.add_argument("--pairs", type=int, default=1 << 16)
    ap.add_argument("--samples", type=int, default=1 << 15, help="fit samples of the factored codec")
    ap.add_argument("--plot", default=str(PLOT))
    args = ap.parse_args()
    paths = sorted(RGL.glob("*.bsdf"))
    if args.materials:
        wanted = set(args.materials.split(","))
        paths = [p for p in paths if p.stem in wanted]
    fac = [c for c in FACTORED if not args.quick or c[0] in QUICK]
    grids = [g for g in GRIDS if not args.quick or g[0] in QUICK_GRIDS]
    warped = [w for w in WARPED if not args.quick or w[0] in QUICK_WARPED]
    n_pairs = min(args.pairs, 1 << 14) if args.quick else args.pairs
    results = {}
    start = time.perf_counter()
    with single_threaded():
        for path in paths:
            material = read_rgl(path)
            wi, wo = sample_pairs(n_pairs, seed=2026)
            f = material.eval(wi, wo)
            sym = 0.5 * (f + material.eval(wo, wi))
            bound = cosine_weighted_rel_rmse(f, sym, wi[:, 2])
            pairs = (wi, wo, f)
            rows = factored_rows(material, pairs, sym, fac, args.samples)
            rows += residual_rows(material, pairs, rows, RESIDUALS) + warped_rows(material, pairs, warped)
            rows += grid_rows(material, pairs, grids)
            results[path.stem] = (bound, rows)
            print_material(path.stem, bound, rows)
    summarize(results)
    with single_threaded():
        speed(read_rgl(paths[0]), args.samples)
    plot(results, pathlib.Path(args.plot))
    print(f"wall {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
