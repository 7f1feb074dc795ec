"""The instrument's smear against everything else that parts a measured table from the sample (issue 14 sec. 5).

A reading is the BRDF averaged over the beam cone (half-angle δb, the source's divergence)
and the detector's acceptance cone (δd, the aperture half-angle), uniform in solid angle
(:func:`sim.instrument.cubature.cone_average`).  Before dividing that average out of a
table, this bench measures how much it costs.

1. **The bound.** The cone average against the point value, for the default cones
   (δb = 0.1°, δd = 0.5°) and for cones narrowed by 1/2 and 1/4, as the cosine-weighted
   relative RMSE over 65,536 direction pairs (θ < 80°).  No deconvolution can gain more
   than this figure.
2. **Where the error comes from.** The same ``refine`` plan is run on three instruments:
   the default one; the default one with both cones halved, its integration time 4x
   longer so the shot-noise signal-to-noise ratio stays the same (the aperture's solid
   angle, and with it the signal, falls as δd²); the ideal instrument
   (``InstrumentConfig.ideal()``: no noise, drift, tilt or backlash, cones kept); and the
   sample's own point values at the poses the plan asks for (no instrument: the tree alone).  Each table's error is against the sample's
   own eval at 65,536 pairs drawn apart from the tree.
3. **The smear divided out.** The default instrument's tree deconvolved by its own cones
   (:func:`tables.deconvolve.deconvolve_table`: Van Cittert steps through the instrument's
   cubature), with the default single step and with ``--steps`` more; ``wall s`` is the
   deconvolution's compute time alone (the readings and the hours are the default row's).
   As a control, the point-value tree is "deconvolved" too: no cone smeared it, so what
   that changes is the fit of the representation through the forward model, not the smear.

Run: ``.venv/bin/python bench/bench_smear.py [--samples colodur_napoli_4f_rgb gold] [--target 0.015] [--steps 1 3]``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any

import numpy as np

from bench_refine import INTEGRATION_S, OUTPUT, truth_of
from gonio.campaign.file import checked_plan
from gonio.study.acquire import acquire
from sim.instrument import InstrumentConfig
from sim.instrument.cubature import cone_average
from tables.deconvolve import deconvolve_table
from tables.metrics import cosine_weighted_rel_rmse, sample_pairs

DEG = math.pi / 180.0


def smear(truth: Any, pairs: tuple[np.ndarray, np.ndarray], scale: float) -> float:
    """Cone average (default cones x ``scale``) against the point value."""
    cfg = InstrumentConfig()
    wi, wo = pairs
    beam, aperture = scale * cfg.source.divergence, scale * cfg.detector.aperture_half_angle
    fbar, _, _ = cone_average(truth, wi, wo, beam, aperture, cfg.cubature_rtol, cfg.cubature_atol)
    return cosine_weighted_rel_rmse(truth.eval(wi, wo), fbar, wi[:, 2])


def instruments() -> list[tuple[str, InstrumentConfig, float]]:
    """(label, config, integration s) of the four instruments of the module docstring."""
    cfg = InstrumentConfig()
    half = cfg.with_cones(0.5 * cfg.source.divergence, 0.5 * cfg.detector.aperture_half_angle)
    return [("default (0.1°, 0.5° cones)", cfg, INTEGRATION_S),
            ("cones halved, 4x integration", half, 4 * INTEGRATION_S),
            ("ideal, cones kept", InstrumentConfig.ideal(), INTEGRATION_S)]


def point_values(truth: Any, plan: dict, pairs: tuple[np.ndarray, np.ndarray]) -> str:
    """The same plan answered with the sample's point values (no instrument): the tree alone."""
    from gonio.campaign.refine import build
    from gonio.plans import run_offline
    from gonio.poses import directions

    wall = time.perf_counter()
    _, result = run_offline(build(plan, calibrate=False), lambda p: truth.eval(*directions(p)))
    err = cosine_weighted_rel_rmse(truth.eval(*pairs), result.table.eval(*pairs), pairs[0][:, 2])
    line = (f"{'point values (no instrument)':<32} {result.readings[-1]:>8d} {'-':>7} {100 * err:>8.2f} "
            f"{time.perf_counter() - wall:>7.1f}")
    cfg = InstrumentConfig()  # control: "deconvolving" values that no cone smeared
    table, rep = deconvolve_table(result.table, cfg.source.divergence, cfg.detector.aperture_half_angle)
    err = cosine_weighted_rel_rmse(truth.eval(*pairs), table.eval(*pairs), pairs[0][:, 2])
    return line + (f"\n{'point values, deconvolved anyway':<32} {result.readings[-1]:>8d} {'-':>7} {100 * err:>8.2f} "
                   f"{rep.wall_s:>7.1f}")


def deconvolved(truth: Any, got: Any, pairs: tuple[np.ndarray, np.ndarray], steps: int) -> str:
    """The default instrument's table with its cones divided out in ``steps`` Van Cittert steps."""
    cfg = InstrumentConfig()
    table, rep = deconvolve_table(got.table, cfg.source.divergence, cfg.detector.aperture_half_angle,
                                  max_iter=steps, tol=1e-9)
    err = cosine_weighted_rel_rmse(truth.eval(*pairs), table.eval(*pairs), pairs[0][:, 2])
    label = f"deconvolved, {steps} step{'s' if steps > 1 else ''}, corr {100 * rep.correction:.1f} %"
    return f"{label:<32} {got.readings:>8d} {got.instrument_s / 3600:>7.3f} {100 * err:>8.2f} {rep.wall_s:>7.1f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", nargs="+", default=["colodur_napoli_4f_rgb", "gold"])
    ap.add_argument("--target", type=float, default=0.015, help="the refine plan's target")
    ap.add_argument("--steps", type=int, nargs="*", default=[1, 3], help="Van Cittert steps of the deconvolved rows")
    args = ap.parse_args(argv)
    pairs = sample_pairs(1 << 16, seed=7)
    plan = checked_plan({"kind": "refine", "layout": "iso3", "target": args.target, "safety": 1.0})
    for name in args.samples:
        truth = truth_of(name)
        f = truth.eval(*pairs)
        print(f"\n{name}: cone average vs point value (the smear), 65,536 pairs: "
              + ", ".join(f"cones x{s:g} {100 * smear(truth, pairs, s):.3f} %" for s in (1.0, 0.5, 0.25)))
        print(f"refine iso3, target {100 * args.target:g} %\n{'instrument':<32} {'readings':>8} {'hours':>7} "
              f"{'error %':>8} {'wall s':>7}")
        for k, (label, cfg, t_int) in enumerate(instruments()):
            wall = time.perf_counter()
            got = acquire(truth, plan, OUTPUT, t_int, seed=1, config=cfg)
            err = cosine_weighted_rel_rmse(f, got.table.eval(*pairs), pairs[0][:, 2])
            print(f"{label:<32} {got.readings:>8d} {got.instrument_s / 3600:>7.3f} {100 * err:>8.2f} "
                  f"{time.perf_counter() - wall:>7.1f}", flush=True)
            if k == 0:
                for steps in args.steps:
                    print(deconvolved(truth, got, pairs, steps), flush=True)
        print(point_values(truth, plan, pairs), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
