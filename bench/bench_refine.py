"""Adaptive refinement against the sample itself, beside the uniform grids it should beat (issue 14 sec. 4).

For each sample, a ``refine`` plan (:func:`gonio.plans.refine_plan.refine_plan`) is run on
the virtual instrument (:func:`gonio.study.acquire.acquire`: scheduled tour, calibration,
noise, beam and detector cones) to its target, and so are its peers, uniform grids on the
same instrument:

* gold GGX α = 0.3 (Au at 550 nm): the half/difference grid with the bilateral fold
  (``half_diff``, the "reduced" plan of the study) at n_θh = n_θd = n, n_φd = 2n;
* an RGL material: the 4-D grid reduced by isotropy and the bilateral fold (``grid``) and
  the unfolded half/difference grid (no reciprocity assumed).

Every error is the cosine-weighted relative RMSE of the stored table against the sample's
own ``eval`` at 65,536 direction pairs (θ < 80°, :func:`tables.metrics.compare`), drawn
independently of any grid or tree.  ``estimate`` is the refine plan's own a posteriori
estimate of that figure when it stopped, and ``ratio`` estimate / error (the issue asks for
a factor 2 at most).

Run: ``.venv/bin/python bench/bench_refine.py [--samples gold paper_white_rgb ...] [--target 0.02]``.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time
from typing import Any

from gonio.campaign.file import checked_plan
from gonio.samples import sample_from_spec
from gonio.study.acquire import acquire
from tables.metrics import cosine_weighted_rel_rmse, sample_pairs

RGL = pathlib.Path(__file__).resolve().parents[2] / "shared" / "data" / "measured" / "rgl"
GOLD = {"model": "microfacet", "distribution": "ggx", "alpha": 0.3,
        "fresnel": {"conductor": {"material": "Au", "wavelengths_nm": [550.0]}}}
INTEGRATION_S = 0.05
OUTPUT = {"param": "auto", "shape": [], "pose": "commanded", "table": "bench"}


def truth_of(name: str) -> Any:
    """The sample: ``gold`` or the stem of an RGL file."""
    return sample_from_spec(GOLD if name == "gold" else {"rgl": str(RGL / f"{name}.bsdf")})


def peers(name: str) -> list[tuple[str, dict]]:
    """The uniform plans a refine plan is compared with (module docstring)."""
    if name == "gold":
        return [(f"half_diff bilateral n={n}", {"kind": "half_diff", "n_theta_h": n, "n_theta_d": n,
                                                 "n_phi_d": 2 * n, "bilateral": True}) for n in (12, 16, 20)]
    grids = [(f"grid iso+bilateral {t}x{p}", {"kind": "grid", "n_theta": t, "n_phi": p, "isotropic": True,
                                              "bilateral": True}) for t, p in ((9, 36), (12, 48))]
    return grids + [(f"half_diff unfolded n={n}", {"kind": "half_diff", "n_theta_h": n, "n_theta_d": n,
                                                    "n_phi_d": 4 * n, "reciprocal": False}) for n in (12,)]


def refine_plans(name: str, target: float) -> list[tuple[str, dict]]:
    """The refine plans of a sample: iso3 (mirror fold) for gold; iso3u and iso3 for measured data."""
    layouts = ["iso3"] if name == "gold" else ["iso3u", "iso3"]
    return [(f"refine {lay} target {100 * t:g} %", {"kind": "refine", "layout": lay, "target": t, "safety": 1.0})
            for lay in layouts for t in (target, 1.3 * target)]


def run(truth: Any, label: str, raw: dict, pairs: tuple) -> str:
    """One acquisition: its cost and its error against the sample."""
    plan = checked_plan(raw, f"plan {label!r}")
    wall = time.perf_counter()
    got = acquire(truth, plan, OUTPUT, INTEGRATION_S, seed=1)
    wi, wo = pairs
    err = cosine_weighted_rel_rmse(truth.eval(wi, wo), got.table.eval(wi, wo), wi[:, 2])
    est = ratio = ""
    if raw["kind"] == "refine":
        from tables.refined.error import estimate

        e = estimate(got.table).value
        est, ratio = f"{100 * e:.2f}", f"{e / err:.2f}"
    return (f"{label:<32} {got.readings:>8d} {got.instrument_s / 3600:>7.3f} {100 * err:>8.2f} {est:>9} "
            f"{ratio:>6} {time.perf_counter() - wall:>7.1f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", nargs="+", default=["gold", "paper_white_rgb", "colodur_napoli_4f_rgb"])
    ap.add_argument("--target", type=float, default=0.02, help="the refine plans' target (relative RMSE)")
    ap.add_argument("--no-peers", action="store_true", help="run the refine plans only")
    args = ap.parse_args(argv)
    pairs = sample_pairs(1 << 16, seed=7)
    print(f"integration {INTEGRATION_S} s; error = cosine-weighted relative RMSE (%) against the sample's own eval "
          "at 65,536 pairs (θ < 80°)")
    for name in args.samples:
        truth = truth_of(name)
        print(f"\n{name}\n{'plan':<32} {'readings':>8} {'hours':>7} {'error %':>8} {'estimate':>9} {'ratio':>6} "
              f"{'wall s':>7}")
        todo = refine_plans(name, args.target) + ([] if args.no_peers else peers(name))
        for label, raw in todo:
            print(run(truth, label, raw, pairs), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
