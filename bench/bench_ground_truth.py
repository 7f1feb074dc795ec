"""A MERL-layout table of a Monte Carlo ground truth from one beam per incidence (issue 15 sec. 3).

``--model microsurface`` (default; the ray-traced heightfield) or ``--model pearlescent``
(the seed pigment's random walk, :class:`sim.brdf.pearlescent.PearlescentMC`), built with
``incidence_nodes=90``: it traces 90 beams (θi every 1°, φi = 0: the surface's
statistics are isotropic) and estimates each on a 1° grid of exit directions, Δφ and -Δφ
folded together (:class:`sim.brdf.beam_grid.BeamGrid`).  The MERL table (90 × 90 × 180
nodes, the reciprocity fold assumed: the physical BRDF is reciprocal, the estimate only
within its noise) is then interpolated from that grid.  Printed, for each ray count:

* wall time of the beams and of the table, on this machine's cores (numba threads);
* the noise per cell: the kernel estimate's standard error at every node, cosine-weighted
  over the cells as tables.metrics weights errors, sqrt(Σ σ² cos θi / Σ f² cos θi), f the
  Monte Carlo part of the value (for the pearlescent walk, without the top coat's own
  closed-form reflection, which would otherwise hide the noise; the table-vs-sample figure
  leaves it out too);
* the table against the sample itself: the same microsurface answering each of 300
  random pairs with its own beam (one beam per pair, as many rays), so the figure holds the
  noise of both, the grid's interpolation and the φd fold;
* the per-node alternative's cost: one beam per node, projected from the measured time of
  a beam.

Run: ``.venv/bin/python bench/bench_ground_truth.py [--model pearlescent] [--rays 65536 524288]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import tables
from sim.brdf import Microsurface
from tables.metrics import cosine_weighted_rel_rmse, sample_pairs
from tables.param import halfdiff3

SURFACE = {"rms_slope": 0.3, "correlation": 3.0, "size": 512, "seed": 0}


def make(model: str, rays: int, incidence_nodes: int | None = None):
    """The ground truth of ``model`` at ``rays`` rays per beam (gridded if ``incidence_nodes``)."""
    if model == "pearlescent":
        from sim.brdf import from_spec

        spec = {"model": "pearlescent", "ground_truth": True, "rays": rays}
        return from_spec(spec | ({"incidence_nodes": incidence_nodes} if incidence_nodes else {}))
    return Microsurface(**SURFACE, rays=rays, incidence_nodes=incidence_nodes)


def cell_noise(sample, table: tables.Table) -> float:
    """Cosine-weighted relative standard error over the table's valid cells, against the
    Monte Carlo part of the value (``BeamSample.traced``: for the pearlescent walk, without the top coat's own closed-form reflection)."""
    wi, wo = table.param.directions(table.param.node_coords())
    wi, wo = wi.reshape(-1, 3), wo.reshape(-1, 3)
    valid = table.mask.reshape(-1)
    f = sample.traced(wi[valid], wo[valid])
    sigma = sample.grid.noise(wi[valid], wo[valid])
    cos = wi[valid, 2:3]
    return float(np.sqrt(np.sum(sigma**2 * cos) / np.sum(f**2 * cos)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", choices=("microsurface", "pearlescent"), default="microsurface")
    ap.add_argument("--rays", type=int, nargs="+", default=[65536, 524288])
    ap.add_argument("--pairs", type=int, default=300)
    args = ap.parse_args()
    wi, wo = sample_pairs(args.pairs, 5)
    print("| rays per beam | beams | beams s | table s | noise per cell | table vs sample | per-node cost, projected |")
    print("|---|---|---|---|---|---|---|")
    for rays in args.rays:
        sample = make(args.model, rays, 90)
        start = time.perf_counter()
        sample.grid.build()
        beams_s = time.perf_counter() - start
        start = time.perf_counter()
        table = tables.Table.from_brdf(sample, halfdiff3(), assume=("reciprocal",))
        table_s = time.perf_counter() - start
        noise = cell_noise(sample, table)
        direct = make(args.model, rays)
        start = time.perf_counter()
        f_direct = direct.eval(wi[:50], wo[:50])
        per_beam = (time.perf_counter() - start) / 50
        f_direct = np.concatenate([f_direct, direct.eval(wi[50:], wo[50:])])
        err = cosine_weighted_rel_rmse(f_direct, table.eval(wi, wo), wi[:, 2])
        top = f_direct - direct.traced(wi, wo)  # a closed-form part both share (the pearlescent top coat), else 0
        if np.any(top):
            err = cosine_weighted_rel_rmse(f_direct - top, table.eval(wi, wo) - top, wi[:, 2])
        nodes = int(np.prod(table.param.shape))
        print(f"| {rays:,} | {sample.grid.beams} | {beams_s:.0f} | {table_s:.1f} | {100 * noise:.2f} % | "
              f"{100 * err:.2f} % | {nodes * per_beam / 3600:.0f} h ({nodes:,} beams) |", flush=True)


if __name__ == "__main__":
    main()
