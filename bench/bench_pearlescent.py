"""The fast pearlescent model against its Monte Carlo ground truth, and both models' speeds (issue 15 sec. 1).

For each parameter point (the seed's pigment, then one parameter changed at a time) and
each incidence θi in {0, 20, 40, 60, 75, 85}°, the ground truth
(:class:`sim.brdf.pearlescent.PearlescentMC`, one beam of ``--rays`` rays per incidence,
kernel ``--kernel`` degrees) and the fast model (:class:`sim.brdf.pearlescent.Pearlescent`)
are evaluated at ``--exits`` exit directions drawn uniformly over the hemisphere (the
same for every incidence).  Printed per point:

* ``rmse f``: :func:`tables.metrics.cosine_weighted_rel_rmse` of f over all those pairs
  (the Ngan et al. 2005 weighting by cos θi), f cos θo as well weighted.  Both models add
  the same closed-form top reflection, whose narrow spike (α_top = 0.01) dominates this
  norm wherever an exit falls in it: read the next column;
* ``rmse below``: the same for f minus the top interface's reflection, which both models
  share in closed form: the error of the layer below, the part the fast model approximates;
* ``noise``: the ground truth's own standard error, in the same norm as ``rmse below`` (the
  floor under which a difference means nothing);
* ``albedo``: the largest difference of the directional albedo of the light from below
  (∫ f cos θo dωo, from the same exits) over the incidences and channels;
* ``worst θi``: the incidence with the largest ``rmse below`` (and, for the seed pigment,
  that error at each incidence).

Then the speeds: the fast model's evaluations per second on 2**20 random pairs, the
ground truth's seconds per beam and its evaluations per second on cached beams.

Run: ``.venv/bin/python bench/bench_pearlescent.py [--rays 262144] [--exits 4096] [--kernel 1.5]``.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from sim.brdf import Distribution, Microfacet
from sim.brdf.pearlescent import Layer, Pearlescent, PearlescentMC
from sim.brdf.pearlescent.params import BANDS_31
from sim.fresnel import Fresnel
from tables.metrics import cosine_weighted_rel_rmse

INCIDENCES_DEG = (0.0, 20.0, 40.0, 60.0, 75.0, 85.0)
POINTS: tuple[tuple[str, dict], ...] = (
    ("seed pigment (guillen-2020)", {}),
    ("density 0.5 %", dict(density=0.005)),
    ("density 10 %", dict(density=0.10)),
    ("normal deviation 0.2", dict(normal_deviation=0.2)),
    ("roughness 0.1", dict(roughness=0.1)),
    ("coating 0 nm (bare mica)", dict(coating_thickness_nm=0.0)),
    ("coating 200 nm", dict(coating_thickness_nm=200.0)),
    ("white base", dict(albedo=1.0)),
    ("absorbing binder τ=0.5", dict(binder_absorption=0.5)),
    ("rough top α=0.2", dict(top_roughness=0.2)),
    ("31 bands", dict(wavelengths_nm=BANDS_31)),
)


def _hemisphere(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    z, phi = rng.uniform(0.0, 1.0, n), rng.uniform(0.0, 2.0 * math.pi, n)
    s = np.sqrt(1.0 - z * z)
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=-1)


def compare(layer: Layer, rays: int, exits: int, kernel: float) -> dict[str, float]:
    """Errors of the fast model against the ground truth over the incidences (module docstring)."""
    truth, fast = PearlescentMC(layer, rays=rays, kernel_deg=kernel), Pearlescent(layer)
    wo = _hemisphere(exits)
    ref, test, ref_b, test_b, noise, cos_i, albedo_gap, per_theta = [], [], [], [], [], [], 0.0, []
    for theta in INCIDENCES_DEG:
        t = math.radians(theta)
        wi = np.array([math.sin(t), 0.0, math.cos(t)])
        top = fast.coat.coat.eval(wi, wo)
        g, f = truth.eval(wi, wo) * wo[:, 2:], fast.eval(wi, wo) * wo[:, 2:]
        gb, fb = g - top * wo[:, 2:], f - top * wo[:, 2:]
        ref.append(g), test.append(f), ref_b.append(gb), test_b.append(fb)
        noise.append(truth.noise(wi, wo) * wo[:, 2:])
        cos_i.append(np.full(exits, math.cos(t)))
        albedo_gap = max(albedo_gap, float(np.max(np.abs(fb.mean(axis=0) - gb.mean(axis=0)))) * 2.0 * math.pi)
        per_theta.append(cosine_weighted_rel_rmse(gb, fb, cos_i[-1]))
    ci = np.concatenate(cos_i)
    ref_b_all = np.concatenate(ref_b)
    return {
        "rmse f": cosine_weighted_rel_rmse(np.concatenate(ref), np.concatenate(test), ci),
        "rmse below": cosine_weighted_rel_rmse(ref_b_all, np.concatenate(test_b), ci),
        "noise": cosine_weighted_rel_rmse(ref_b_all, ref_b_all + np.concatenate(noise), ci) if np.any(ref_b_all) else 0.0,
        "albedo": albedo_gap,
        "worst": INCIDENCES_DEG[int(np.argmax(per_theta))],
        "per_theta": per_theta,
    }


def speeds(rays: int, kernel: float) -> dict[str, float]:
    """Evaluations per second of both models, and the ground truth's seconds per beam."""
    layer = Layer.from_preset("guillen-2020")
    fast, truth = Pearlescent(layer), PearlescentMC(layer, rays=rays, kernel_deg=kernel)
    wi, wo = _hemisphere(1 << 20, 1), _hemisphere(1 << 20, 2)
    fast.eval(wi[:1000], wo[:1000])
    start = time.perf_counter()
    fast.eval(wi, wo)
    fast_rate = wi.shape[0] / (time.perf_counter() - start)
    ggx = Microfacet(Distribution("ggx", 0.1, 0.1), Fresnel.dielectric_eta(1.5), [1.0, 1.0, 1.0])
    ggx.eval(wi[:1000], wo[:1000])
    start = time.perf_counter()
    ggx.eval(wi, wo)
    ggx_rate = wi.shape[0] / (time.perf_counter() - start)
    incidences = _hemisphere(6, 3)
    truth.beam(incidences[0])  # compile
    start = time.perf_counter()
    for w in incidences[1:]:
        truth.beam(w)
    per_beam = (time.perf_counter() - start) / (incidences.shape[0] - 1)
    exits = wo[: 1 << 16]
    start = time.perf_counter()
    for w in incidences[1:]:
        truth.eval(w, exits)
    cached = (incidences.shape[0] - 1) * exits.shape[0] / (time.perf_counter() - start)
    return {"fast": fast_rate, "ggx": ggx_rate, "beam": per_beam, "cached": cached}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rays", type=int, default=1 << 18)
    parser.add_argument("--exits", type=int, default=4096)
    parser.add_argument("--kernel", type=float, default=1.5, help="ground truth's kernel width in degrees")
    args = parser.parse_args()
    print(f"fast model vs ground truth: {args.rays} rays a beam, kernel {args.kernel:g}°, {args.exits} exits x "
          f"{len(INCIDENCES_DEG)} incidences {INCIDENCES_DEG}")
    print(f"{'point':30s} {'rmse f':>8s} {'rmse below':>11s} {'noise':>7s} {'albedo':>7s} {'worst θi':>9s} {'wall s':>7s}")
    seed_per_theta = None
    for name, overrides in POINTS:
        start = time.perf_counter()
        r = compare(Layer.from_preset("guillen-2020", **overrides), args.rays, args.exits, args.kernel)
        seed_per_theta = seed_per_theta or r["per_theta"]
        print(f"{name:30s} {r['rmse f']:8.3f} {r['rmse below']:11.3f} {r['noise']:7.3f} {r['albedo']:7.4f} "
              f"{r['worst']:8.0f}° {time.perf_counter() - start:7.1f}")
    print("seed pigment, rmse below per incidence: "
          + ", ".join(f"{t:g}°: {e:.3f}" for t, e in zip(INCIDENCES_DEG, seed_per_theta)))
    s = speeds(args.rays, args.kernel)
    print(f"\nspeed (RGB, seed pigment): fast {s['fast'] / 1e6:.2f} M evals/s (a GGX dielectric microfacet: "
          f"{s['ggx'] / 1e6:.2f} M evals/s); ground truth {s['beam']:.2f} s a beam "
          f"of {args.rays} rays, then {s['cached'] / 1e6:.2f} M evals/s on the cached beam "
          f"({s['fast'] / s['cached']:.0f}x slower than the fast model even when cached)")


if __name__ == "__main__":
    main()
