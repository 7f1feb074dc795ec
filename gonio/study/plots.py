"""A study's artefacts: CSV, Markdown table and Pareto plots (matplotlib, Agg backend).

:func:`pareto_front` marks the points no other point beats on both cost and error (both
minimized); the plots show every point, coloured by plan kind (against instrument time) or
by codec (against bytes), with the front drawn as a step line.
"""

from __future__ import annotations

import csv
import json
import math
import pathlib
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: The error the plots and the Markdown table rank by.
ERROR = "cos_rel_rmse"
#: CSV columns first in this order (any others follow, sorted).
COLUMNS = ("sample", "plan", "resolution", "integration_s", "readings", "valid_cells", "instrument_s",
           "instrument_h", "motion_s", "acquire_wall_s", "codec", "method", "bytes", "encode_wall_s",
           "queries_timed", "query_wall_s", "query_s_per_1e6", "cos_rel_rmse", "log_rmse", "max_rel_error",
           "albedo_error", "image_rmse", "psnr_db", "scene_cos_rel_rmse", "pareto_time", "pareto_bytes")
#: Columns that measure this computer's wall clock, not the study: they differ from run to run
#: (and with the number of workers); every other column is the same, bit for bit.
TIMING_COLUMNS = ("acquire_wall_s", "deconvolve_wall_s", "encode_wall_s", "query_wall_s", "query_s_per_1e6")


def pareto_front(cost: ArrayLike, error: ArrayLike) -> NDArray[np.bool_]:
    """True where no other point has cost <= and error <= with one of them strictly less.

    NaN points are never on the front; of exact duplicates, all are kept.
    """
    c, e = np.asarray(cost, dtype=np.float64), np.asarray(error, dtype=np.float64)
    ok = np.isfinite(c) & np.isfinite(e)
    front = np.zeros(c.shape, dtype=bool)
    for k in np.flatnonzero(ok):
        le = ok & (c <= c[k]) & (e <= e[k])
        lt = (c < c[k]) | (e < e[k])
        front[k] = not np.any(le & lt)
    return front


def mark_fronts(rows: list[dict[str, Any]]) -> None:
    """Add ``pareto_time`` (error vs instrument time) and ``pareto_bytes`` to each row."""
    err = [r[ERROR] for r in rows]
    for key, cost in (("pareto_time", "instrument_s"), ("pareto_bytes", "bytes")):
        for r, on in zip(rows, pareto_front([r[cost] for r in rows], err)):
            r[key] = bool(on)


def columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """CSV column order: :data:`COLUMNS` present, then the rest sorted."""
    present = set().union(*(r.keys() for r in rows)) if rows else set()
    return [c for c in COLUMNS if c in present] + sorted(present - set(COLUMNS))


def write_csv(rows: Sequence[Mapping[str, Any]], path: pathlib.Path) -> None:
    """One line per point (floats with full precision)."""
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns(rows))
        writer.writeheader()
        writer.writerows(rows)


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "yes" if v else ""
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return str(v)


MD_COLUMNS = ("plan", "resolution", "integration_s", "readings", "instrument_h", "codec", "method", "bytes",
              "cos_rel_rmse", "log_rmse", "albedo_error", "query_s_per_1e6", "pareto_time", "pareto_bytes")


#: Errors the per-sample summary gives the instrument-hours of.
SUMMARY_TARGETS = (0.05, 0.02)


def _hours(r: Mapping[str, Any] | None) -> str:
    if r is None:
        return "not reached"
    return (f"{r['instrument_h']:.3f} h ({r['plan']} n={int(r['resolution'])}, {r['codec']}, "
            f"error {100 * r[ERROR]:.2f} %)")


def summary_lines(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Per error target: the instrument-hours of the cheapest point, and among tables (no
    analytic fit) those of the best plan, of the reduced uniform grid and of the uniform 4-D
    grid (when swept), with their ratios to the best."""
    lines = []
    tables = [r for r in rows if not str(r["codec"]).startswith("fit")]
    for target in SUMMARY_TARGETS:
        lines.append(f"{100 * target:g} %, any representation: {_hours(cheapest(rows, target))}")
        best = cheapest(tables, target)
        line = f"{100 * target:g} %, tables only (no analytic fit): best {_hours(best)}"
        for plan, name in (("reduced", "reduced grid"), ("grid4", "uniform 4-D grid")):
            pts = [r for r in tables if r["plan"] == plan]
            if not pts:
                continue
            peer = cheapest(pts, target)
            if peer is not None:
                line += f"; {name} {_hours(peer)}"
                if best is not None and best["instrument_h"] > 0:
                    line += f", {peer['instrument_h'] / best['instrument_h']:.1f}x the best"
                continue
            top = min(pts, key=lambda r: (r[ERROR], r["instrument_h"]))
            line += (f"; {name} not reached (at best {100 * top[ERROR]:.2f} % in {top['instrument_h']:.3f} h, "
                     f"n={int(top['resolution'])})")
            if best is not None and top["instrument_h"] > best["instrument_h"] > 0:
                line += f", > {top['instrument_h'] / best['instrument_h']:.1f}x the best"
        lines.append(line)
    return lines


def write_markdown(rows: Sequence[Mapping[str, Any]], path: pathlib.Path, spec: Mapping[str, Any],
                   wall_s: float) -> None:
    """The per-target summary, then the points on either Pareto front as a Markdown table."""
    keep = sorted((r for r in rows if r["pareto_time"] or r["pareto_bytes"]), key=lambda r: r["instrument_s"])
    lines = [f"# Study: {spec['label']} ({spec['preset']} preset)", "",
             "Instrument-hours to reach each error against the sample:", "",
             *[f"- {line}" for line in summary_lines(rows)], "",
             f"{len(rows)} points, {wall_s:.1f} s wall. Error = cosine-weighted relative RMSE over "
             f"{spec['metric_pairs']} direction pairs (θ < 80°). Query time per 1e6 queries extrapolated from "
             f"{spec['queries']} timed queries. All points: study.csv. Points on a Pareto front "
             "(error vs instrument time, or error vs bytes):", "",
             "| " + " | ".join(MD_COLUMNS) + " |", "|" + "---|" * len(MD_COLUMNS)]
    lines += ["| " + " | ".join(_fmt(r.get(c, "")) for c in MD_COLUMNS) + " |" for r in keep]
    path.write_text("\n".join(lines) + "\n")


def _scatter(ax: Any, rows: Sequence[Mapping[str, Any]], x: str, group: str, front: str, xlabel: str) -> None:
    from matplotlib import colormaps

    groups = sorted({r[group] for r in rows})
    cmap = colormaps["tab10"]
    for k, g in enumerate(groups):
        pts = [r for r in rows if r[group] == g]
        ax.scatter([r[x] for r in pts], [r[ERROR] for r in pts], s=14, alpha=0.6, color=cmap(k % 10), label=g)
    on = sorted((r for r in rows if r[front]), key=lambda r: (r[x], r[ERROR]))
    ax.step([r[x] for r in on], [r[ERROR] for r in on], where="post", color="k", lw=1.2, label="Pareto front")
    ax.scatter([r[x] for r in on], [r[ERROR] for r in on], s=40, facecolors="none", edgecolors="k")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_ylim(top=min(3.0, 1.5 * max(r[ERROR] for r in rows)))  # failed fits (errors 10-100) off the plot
    ax.set_xlabel(xlabel)
    ax.set_ylabel("cosine-weighted relative RMSE")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)


def plot(rows: Sequence[Mapping[str, Any]], path: pathlib.Path, x: str, group: str, front: str,
         xlabel: str, title: str) -> None:
    """One Pareto scatter plot as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=90)
    _scatter(ax, [r for r in rows if np.isfinite(r[ERROR])], x, group, front, xlabel)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_artefacts(rows: list[dict[str, Any]], out: pathlib.Path, spec: Mapping[str, Any],
                    wall_s: float) -> dict[str, pathlib.Path]:
    """Mark the fronts and write ``study.csv``, ``study.md``, the two PNGs and ``study_spec.json``
    (the spec as run, with its wall time) into ``out``, and ``report.html`` (:mod:`gonio.report`)."""
    out.mkdir(parents=True, exist_ok=True)
    mark_fronts(rows)
    files = {"csv": out / "study.csv", "markdown": out / "study.md",
             "time_png": out / "error_vs_instrument_time.png", "bytes_png": out / "error_vs_bytes.png",
             "spec": out / "study_spec.json"}
    files["spec"].write_text(json.dumps({**spec, "wall_s": wall_s}, indent=2, default=str) + "\n")
    write_csv(rows, files["csv"])
    write_markdown(rows, files["markdown"], spec, wall_s)
    label = spec["label"]
    plot(rows, files["time_png"], "instrument_h", "plan", "pareto_time", "instrument time (h)",
         f"{label}: error vs instrument time")
    plot(rows, files["bytes_png"], "bytes", "codec", "pareto_bytes", "stored bytes", f"{label}: error vs bytes")
    from gonio.report import write_study_report  # the Pareto plots and table as one HTML page

    files["report"] = write_study_report(out)
    return files


def read_csv(path: pathlib.Path) -> list[dict[str, Any]]:
    """Rows of a ``study.csv`` with numbers as floats and the Pareto flags as bools."""
    def value(v: str) -> Any:
        if v in ("True", "False"):
            return v == "True"
        try:
            return float(v)
        except ValueError:
            return v

    with open(path, newline="") as fh:
        return [{k: value(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def cheapest(rows: Sequence[Mapping[str, Any]], target: float, cost: str = "instrument_s") -> Mapping[str, Any] | None:
    """The point of least ``cost`` whose error is <= ``target`` (None if none reaches it)."""
    ok = [r for r in rows if r[ERROR] <= target]
    return min(ok, key=lambda r: (r[cost], r[ERROR])) if ok else None


def plot_fronts(studies: Mapping[str, Sequence[Mapping[str, Any]]], path: pathlib.Path) -> None:
    """The two Pareto fronts (error vs instrument hours, vs bytes) of several studies, side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), dpi=80)
    for (label, rows), color in zip(studies.items(), ("tab:orange", "tab:blue", "tab:green", "tab:red")):
        pts = [r for r in rows if np.isfinite(r[ERROR])]
        tabulated = [r for r in pts if not str(r["codec"]).startswith("fit")]
        for ax, x in ((axes[0], "instrument_h"), (axes[1], "bytes")):
            ax.scatter([r[x] for r in pts], [r[ERROR] for r in pts], s=6, alpha=0.25, color=color)
            for subset, style, what in ((pts, "-", "all codecs"), (tabulated, "--", "tables only, no fit")):
                mask = pareto_front([r[x] for r in subset], [r[ERROR] for r in subset])
                on = sorted((r for r, m in zip(subset, mask) if m), key=lambda r: (r[x], r[ERROR]))
                ax.step([r[x] for r in on], [r[ERROR] for r in on], style, where="post", color=color, lw=1.4,
                        marker="o", ms=3, label=f"{label}: front, {what}")
    for ax, xlabel in zip(axes, ("instrument time (h)", "stored bytes")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("cosine-weighted relative RMSE")
        ax.set_ylim(top=3.0)  # failed fits (errors of 10-100) would flatten the fronts
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m gonio.study.plots A/study.csv B/study.csv --out fronts.png``: compare studies.

    Plots the fronts of each sample and prints, per error target, the cheapest point in
    instrument time (any codec, and tables only: no analytic fit).
    """
    import argparse

    p = argparse.ArgumentParser(prog="python -m gonio.study.plots", description=main.__doc__)
    p.add_argument("csv", nargs="+", type=pathlib.Path)
    p.add_argument("--out", type=pathlib.Path, required=True)
    args = p.parse_args(argv)
    studies: dict[str, list[dict[str, Any]]] = {}
    for path in args.csv:  # CSVs of the same sample are merged (fronts are recomputed)
        rows = read_csv(path)
        studies.setdefault(str(rows[0]["sample"]) if rows else path.parent.name, []).extend(rows)
    plot_fronts(studies, args.out)
    for label, rows in studies.items():
        tabulated = [r for r in rows if not str(r["codec"]).startswith("fit")]
        for target in (0.2, 0.1, 0.05, 0.02, 0.01):
            for kind, pts in (("any codec", rows), ("tabulated", tabulated)):
                r = cheapest(pts, target)
                print(f"{label:22s} {kind:9s} error <= {target:4.0%}: " + ("not reached" if r is None else
                      f"{r['instrument_h']:.3f} h ({int(r['readings'])} readings, {r['plan']} "
                      f"n={int(r['resolution'])}, t={r['integration_s']:g} s, {r['codec']} {r['method']}, "
                      f"{int(r['bytes'])} B, error {r[ERROR]:.4f})"))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())


__all__ = ["pareto_front", "mark_fronts", "write_csv", "write_markdown", "plot", "write_artefacts", "ERROR",
           "COLUMNS", "TIMING_COLUMNS", "read_csv", "cheapest", "plot_fronts", "summary_lines", "SUMMARY_TARGETS"]
