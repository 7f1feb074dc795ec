"""Scene campaigns against the sample itself, beside the cheapest full-hemisphere plan.

For the scene of ``examples/scene.toml`` (a sphere, one light, one camera) and a sample
(gold GGX α = 0.3 by default, or ``--rgl FILE.bsdf``), each scene plan (one per tolerance
τ) is acquired on the virtual instrument (:func:`gonio.study.acquire.acquire`: scheduled
tour, calibration, noise, beam and detector cones) and gridded as a campaign grids it.
Its table is evaluated at the scene's own (wi, wo) pairs and compared with the sample's
own ``eval`` there (cosine-weighted relative RMSE, :func:`tables.metrics.cosine_weighted_rel_rmse`):

* ``err all``: every pair of the scene;
* ``err seen``: the pairs the instrument can take (``sim.instrument.blind_reason`` empty):
  the figure both plans are compared by (no plan can measure the rest);
* ``floor``: the table's own measured nodes against the sample (noise + cone smear);
* ``supported``: share of pairs whose every interpolation corner was measured
  (:func:`tables.support.support`).

The full-hemisphere plans are ``half_diff`` grids (n_θh, n_θd, n_φd, with and without the
bilateral fold).  They are ranked by their cells above the horizon; a candidate whose table
tabulated from the sample itself (no noise: a lower bound) misses the target is skipped,
the others are acquired in that order until one reaches the scene plan's ``err seen``.

Run: ``PYTHONPATH=. python bench/bench_scene.py [--tolerances 8 5 3] [--rgl FILE]``.
"""

from __future__ import annotations

import argparse
import itertools
import pathlib
import sys
import time
import tomllib
from dataclasses import dataclass
from typing import Any

import numpy as np

from gonio.campaign.file import check_campaign, checked_plan
from gonio.campaign.plan import table_error
from gonio.poses import directions, from_directions
from gonio.scene import parse_scene, queries
from gonio.study.acquire import acquire
from sim.instrument import InstrumentConfig, blind_reason
from tables.metrics import cosine_weighted_rel_rmse
from tables.param import halfdiff3, halfdiff3u
from tables.support import support
from tables.table import Table

ROOT = pathlib.Path(__file__).resolve().parents[1]
INTEGRATION_S = 0.05
N_THETA_H = (16, 24, 32, 40, 48, 64, 90)
N_THETA_D = (4, 6, 8, 12, 16, 24)
N_PHI_D = (4, 6, 8, 12, 16, 24, 32)


@dataclass
class Point:
    """One acquisition: its label, cost and errors at the scene's pairs."""

    label: str
    readings: int
    hours: float
    err_all: float
    err_seen: float
    floor: float
    supported: float


def _errors(table: Any, truth: Any, wi: np.ndarray, wo: np.ndarray, seen: np.ndarray) -> tuple[float, float]:
    f, g = truth.eval(wi, wo), table.eval(wi, wo)
    return (cosine_weighted_rel_rmse(f, g, wi[:, 2]),
            cosine_weighted_rel_rmse(f[seen], g[seen], wi[seen, 2]))


def _acquire(truth: Any, raw: dict, label: str, pairs: tuple) -> Point:
    plan = checked_plan(raw)
    output = {"param": "auto", "shape": [], "pose": "commanded", "table": label}
    got = acquire(truth, plan, output, INTEGRATION_S, seed=1)
    wi, wo, seen = pairs
    err_all, err_seen = _errors(got.table, truth, wi, wo, seen)
    sup = float(np.mean(support(got.table, wi, wo).measured))
    return Point(label, got.readings, got.instrument_s / 3600, err_all, err_seen, table_error(got.table, truth), sup)


def _candidates(truth: Any, reciprocal: bool, pairs: tuple) -> list[tuple[float, float, dict]]:
    """(cells measured, noiseless error at the seen pairs, raw plan) of every full grid, cheapest first."""
    wi, wo, seen = pairs
    out = []
    for nh, nd, npd, bilateral in itertools.product(N_THETA_H, N_THETA_D, N_PHI_D, (False, True)):
        if bilateral and npd % 2:
            continue
        cells = 2 * npd if not reciprocal else npd
        param = (halfdiff3 if reciprocal else halfdiff3u)(nh, nd, cells)
        table = Table.from_brdf(truth, param, assume=("reciprocal",) if reciprocal else (), dtype=np.float64)
        cost = int(table.mask.sum()) / (2 if bilateral else 1)
        err = _errors(table, truth, wi, wo, seen)[1]
        raw = {"kind": "half_diff", "n_theta_h": nh, "n_theta_d": nd, "n_phi_d": cells,
               "bilateral": bilateral, "reciprocal": reciprocal}
        out.append((cost, err, raw))
    return sorted(out, key=lambda c: c[0])


def _cheapest_full(truth: Any, target: float, candidates: list, pairs: tuple, cache: dict) -> Point | None:
    for cost, noiseless, raw in candidates:
        if noiseless > target:
            continue
        key = tuple(sorted(raw.items()))
        if key not in cache:
            label = (f"half_diff {raw['n_theta_h']}x{raw['n_theta_d']}x{raw['n_phi_d']}"
                     + (" bilateral" if raw["bilateral"] else ""))
            cache[key] = _acquire(truth, raw, label, pairs)
        if cache[key].err_seen <= target:
            return cache[key]
    return None


def _row(p: Point) -> str:
    return (f"{p.label:<34} {p.readings:>7d} {p.hours:>8.3f} {100 * p.err_all:>8.2f} {100 * p.err_seen:>9.2f} "
            f"{100 * p.floor:>7.2f} {100 * p.supported:>9.1f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tolerances", type=float, nargs="+", default=[8.0, 5.0, 3.0], help="scene τ (deg)")
    ap.add_argument("--rgl", default="", help="an RGL .bsdf file as the sample (default gold GGX α = 0.3)")
    args = ap.parse_args(argv)
    doc = tomllib.loads((ROOT / "examples" / "scene.toml").read_text())
    if args.rgl:
        doc["sample"] = {"rgl": str(pathlib.Path(args.rgl).resolve())}
    truth = check_campaign(doc, ROOT / "examples" / "scene.toml").sample
    reciprocal = bool(getattr(truth, "is_reciprocal", False))
    scene = dict(doc["plan"]["scene"], reciprocal=reciprocal)
    q = queries(parse_scene(scene))
    wi, wo = directions(q)
    seen = blind_reason(from_directions(wi, wo)) == ""
    pairs = (wi, wo, seen)
    print(f"sample {truth!r:.90}\nscene: {len(q)} pairs, {int(seen.sum())} the instrument can take; "
          f"integration {INTEGRATION_S} s; errors in % (cosine-weighted relative RMSE vs the sample's eval)")
    wall = time.perf_counter()
    candidates = _candidates(truth, reciprocal, pairs)
    cache: dict = {}
    head = f"{'plan':<34} {'readings':>7} {'hours':>8} {'err all':>8} {'err seen':>9} {'floor':>7} {'supported':>9}"
    for tol in args.tolerances:
        sp = _acquire(truth, {"kind": "scene", "scene": dict(scene, tolerance_deg=tol)}, f"scene τ={tol:g}°", pairs)
        full = _cheapest_full(truth, sp.err_seen, candidates, pairs, cache)
        print("\n" + head + "\n" + _row(sp))
        if full is None:
            cells = max(c[0] for c in candidates)
            hours = cells * sp.hours / sp.readings  # the scene plan's hours per reading
            print(f"  no full-hemisphere half_diff grid up to {N_THETA_H[-1]}x{N_THETA_D[-1]}x{N_PHI_D[-1]} "
                  f"({cells:.0f} readings, ~{hours:.1f} h) reaches {100 * sp.err_seen:.2f} % at the seen pairs "
                  f"even tabulated from the sample without noise: > {hours / sp.hours:.0f}x fewer hours")
            continue
        print(_row(full))
        ratio = full.hours / sp.hours
        ok = sp.err_seen <= max(0.01, sp.floor) and ratio >= 10.0
        print(f"  -> scene plan {100 * sp.err_seen:.2f} % at the seen pairs in {sp.hours:.3f} h; cheapest full plan "
              f"reaching it {full.hours:.3f} h: {ratio:.1f}x fewer hours ({'target met' if ok else 'target missed'})")
        if sp.err_all > sp.err_seen:
            print(f"  limit: {int((~seen).sum())} of {len(q)} pairs lie in the instrument's blind spots "
                  f"(grazing beyond {np.degrees(InstrumentConfig().geometry.grazing_limit):.0f}° or arm collision) and {100 * (1 - sp.supported):.1f} % "
                  f"have a corner there or below the horizon: {100 * sp.err_all:.2f} % over all pairs")
    print(f"\nwall {time.perf_counter() - wall:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
