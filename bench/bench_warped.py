"""Warped (Dupuy & Jakob 2018) tables against half/difference tables of equal bytes.

For each sample the truth is the sample itself (the analytic model, or ``read_rgl`` of the
file), evaluated on :func:`tables.metrics.sample_pairs` (uniform in solid angle over θ < 80°,
independent of any grid); the error is :func:`tables.metrics.cosine_weighted_rel_rmse`.

* gold GGX (α = 0.05, 0.3): ``WarpedTable.from_brdf`` with the model's NDF, at the database's
  resolution (8 θi over [0°, 90°], 32² square, 128² VNDF, 2 x 128 NDF) and below;
* the 8 RGL-EPFL files: ``WarpedTable.from_brdf`` on the file's θi, at its square resolution
  and below, with the file's own NDF and with the NDF recovered from the file's
  retro-reflection (the acquisition's Sec. 4 step); an NDF the warp refuses (zero somewhere,
  or not normalized within 1e-3) is reported, then floored/renormalized explicitly here.
  First row: the file's own warp resampled (its nodes measured on the file: what differs
  is the file's values at nodes below the horizon, where resampling stores 0).

Beside each: a half/difference ``Table.from_brdf`` (linear interpolation) with about the same
bytes, MERL proportions: ``halfdiff3(n, n, 2n)`` for the reciprocal GGX, ``halfdiff4(n, 1, n, 4n)``
(φd over 2π, no reciprocity fold: measured data are not reciprocal) for the RGL files.
Bytes: float32 per stored number (the warped table: NDF, σ, VNDF, luminance, values, angles
and the validity bits, as :func:`write_rgl` stores them; the half/diff table: its values).

Run: ``.venv/bin/python bench/bench_warped.py [--pairs N] [--quick]``.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import time

import numpy as np

from sim.brdf import from_spec
from tables import Table, halfdiff3, halfdiff4
from tables.formats.rgl import read_rgl
from tables.metrics import cosine_weighted_rel_rmse, sample_pairs
from tables._warped_kernels import ndf_quadrature
from tables.errors import TableError
from tables.warped import WarpedTable, check_ndf, recover_ndf

RGL = sorted((pathlib.Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "measured" / "rgl").glob("*.bsdf"))
#: (square n, VNDF n, θi count or None for the file's own) from the database's resolution down.
LEVELS = ((32, 128, 8), (16, 64, 8), (8, 32, 6))


def error(truth, table, pairs) -> float:
    wi, wo = pairs
    return cosine_weighted_rel_rmse(truth.eval(wi, wo), table.eval(wi, wo), wi[:, 2])


def halfdiff_equal_bytes(truth, nbytes: int, reciprocal: bool):
    """A half/diff table of about ``nbytes`` (float32 values) and its actual bytes."""
    per_node = 4 * truth.channels
    if reciprocal:  # n x n x 2n nodes
        n = max(2, round((nbytes / per_node / 2) ** (1 / 3)))
        param = halfdiff3(n, n, 2 * n)
    else:  # n x 1 x n x 4n nodes
        n = max(2, round((nbytes / per_node / 4) ** (1 / 3)))
        param = halfdiff4(n, 1, n, 4 * n)
    table = Table.from_brdf(truth, param)
    return table, per_node * math.prod(param.shape), "x".join(str(s) for s in param.shape)


def row(name: str, label: str, err: float, nbytes: int, hd_err: float, hd_bytes: int, hd_shape: str, secs: float) -> None:
    print(f"{name:26s} {label:22s} {err:8.4f} {nbytes / 1024:8.1f} KiB | {hd_shape:>12s} {hd_err:8.4f} "
          f"{hd_bytes / 1024:8.1f} KiB | {secs:5.1f} s")


def header() -> None:
    print(f"{'sample':26s} {'warped (θi x n², VNDF)':22s} {'error':>8s} {'bytes':>12s} | {'half/diff':>12s} "
          f"{'error':>8s} {'bytes':>12s} | build")


def bench_gold(pairs, levels) -> None:
    for alpha in (0.05, 0.3):
        m = from_spec({"model": "microfacet", "distribution": "ggx", "alpha": alpha,
                       "fresnel": {"conductor": {"material": "Au"}}})
        for n, nv, nt in levels:
            t0 = time.perf_counter()
            w = WarpedTable.from_brdf(m, theta_i=np.linspace(0.0, 0.5 * math.pi, nt), resolution=n, vndf_resolution=nv)
            secs = time.perf_counter() - t0
            hd, hd_bytes, shape = halfdiff_equal_bytes(m, w.nbytes, reciprocal=True)
            row(f"gold GGX α={alpha:g}", f"{nt}x{n}², {nv}²", error(m, w, pairs), w.nbytes,
                error(m, hd, pairs), hd_bytes, shape, secs)


def bench_rgl(pairs, levels, paths) -> None:
    for path in paths:
        m = read_rgl(path)
        own_n, theta = m.grid.resolution[0], m.grid.theta_i
        halfdiff = {}

        def compare(label: str, w, secs: float) -> None:
            if w.nbytes not in halfdiff:
                hd, hd_bytes, shape = halfdiff_equal_bytes(m, w.nbytes, reciprocal=False)
                halfdiff[w.nbytes] = (error(m, hd, pairs), hd_bytes, shape)
            row(path.stem, label, error(m, w, pairs), w.nbytes, *halfdiff[w.nbytes], secs)

        t0 = time.perf_counter()
        wi, wo, _ = m.grid.nodes()
        compare(f"file warp {theta.size}x{own_n}²", WarpedTable.from_readings(m.grid, m.eval(wi, wo)),
                time.perf_counter() - t0)
        sources = (("file NDF", usable_ndf(m.grid.ndf, f"{path.stem} file NDF")),
                   ("retro", usable_ndf(recover_ndf(m, (2, 128)), f"{path.stem} retro NDF")))
        for label, ndf in sources:
            for n, nv, _ in ((own_n, 128, None),) + tuple(lv for lv in levels if lv[0] < own_n):
                t0 = time.perf_counter()
                w = WarpedTable.from_brdf(m, ndf=ndf, theta_i=theta, resolution=n, vndf_resolution=nv)
                compare(f"{label} {theta.size}x{n}², {nv}²", w, time.perf_counter() - t0)


def usable_ndf(d: np.ndarray, label: str) -> np.ndarray:
    """``d`` if a warp can be built from it; else say why, floor its zeros at 1e-4 of its
    peak (explicitly, here) and renormalize to ∫ D cos θh dω = 1."""
    try:
        return check_ndf(d)
    except TableError as exc:
        print(f"  {label} refused: {exc}; renormalized (zeros, if any, floored at 1e-4 of the peak) below")
    d = np.where(d > 0.0, d, 1e-4 * d.max())
    h, a = ndf_quadrature(d)
    return d / float(a @ h[:, 2])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=1 << 16, help="direction pairs per error (default 65536)")
    ap.add_argument("--quick", action="store_true", help="gold GGX and two RGL files only")
    args = ap.parse_args()
    pairs = sample_pairs(args.pairs, seed=0)
    print(f"cosine-weighted relative RMS error against the sample, {args.pairs} pairs (θ < 80°); "
          "bytes as float32\n")
    header()
    bench_gold(pairs, LEVELS)
    bench_rgl(pairs, LEVELS, RGL[:2] if args.quick else RGL)


if __name__ == "__main__":
    main()
