"""``gonio check``: the numerical-stability report over every model and every codec.

Each *case* is a BRDF: an analytic model at an extreme parameter (roughness α from 1e-6 to
1, anisotropy ratio 1e-3, cosine powers to 1e7, conductors with k = 1e4, dielectrics with
η = 1 and η < 1 past the critical angle), or a codec's encoded form of a tabulated model
(a GGX gold, a near-specular GGX with 1e4 dynamic range, a Lambertian + GGX mix).  Each is
evaluated on a direction set made of the stiff angles θ ∈ {0, 30°, 60°, 89°, 89.9999°, 90°}
x four azimuths (all pairs, so wi = wo, mirrored pairs with h = n, and wi = -wo occur),
plus random pairs over the whole sphere.  Per case, one row:

* ``nan/inf``: non-finite values (must be 0);
* ``min f``: the smallest value (must be >= 0);
* ``recip``: max relative |f(wi, wo) - f(wo, wi)| (must be <= 1e-12 when reciprocal;
  <= 1e-8 for codecs, whose tables are reciprocal by construction up to the rounding of the
  swapped pair's grid coordinates times the table's log-gradient);
* ``max albedo``: the largest directional albedo over incidences 0, 60°, 89.9° (must be
  <= 1 + 1e-3 when the case claims energy conservation; ``sim.properties.albedo`` for the
  analytic models, the fixed quadrature of ``tables.table.directional_albedo`` for codecs).
  No codec claims it (a table holds what it was given);
* ``albedo x`` (codecs): the codec's directional albedo over its source's (the table it
  encoded) at the incidence where they differ most, albedos below ``ALBEDO_FLOOR`` = 0.05
  counted as 0.05 (a dark or grazing incidence has no energy to lose).  Must lie within a
  factor ``ALBEDO_FACTOR`` = 4 either way: a lossy codec may blur a lobe, but one that
  multiplies or divides the light a surface reflects by more is broken for its user;
* ``f32 path``: max relative difference between eval on float32 inputs and eval on those
  same inputs promoted to float64 (must be 0: float32 input is promoted, never computed in
  single precision);
* ``f32 vs f64``: max relative difference between eval on float32-rounded and on exact
  float64 directions, for values above 1e-6 of the case's maximum.  Informative: it is the
  conditioning of the lobe (a lobe 1e-6 wide moves by O(1) when directions move by the
  6e-8 of float32 rounding), not an error of the code.

Exit status 1 when any case fails a "must", else 0.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass, field

import numpy as np

ALPHAS = (1e-6, 1e-4, 1e-3, 0.01, 0.1, 1.0)
EXPONENTS = (1.0, 1e3, 1e7)
THETAS_DEG = (0.0, 30.0, 60.0, 89.0, 89.9999, 90.0)
PHIS_DEG = (0.0, 45.0, 90.0, 180.0)
ALBEDO_THETAS_DEG = (0.0, 60.0, 89.9)
RECIPROCITY_TOL = 1e-12
#: Tables are reciprocal by construction (halfdiff3 folds φd by reciprocity); what remains is
#: the rounding of the swapped pair's coordinates (~1e-16 rad) times the table's log-gradient.
RECIPROCITY_TOL_TABLE = 1e-8
ALBEDO_TOL = 1e-3
#: A codec's albedo must lie within this factor of its source's, at every incidence.
ALBEDO_FACTOR = 4.0
#: Albedos below this count as this in the ratio (no energy to lose at that incidence).
ALBEDO_FLOOR = 0.05


@dataclass
class Row:
    """One line of the report."""

    name: str
    nan_inf: int
    min_value: float
    reciprocity: float
    max_albedo: float
    f32_path: float
    f32_sensitivity: float
    failures: list[str] = field(default_factory=list)
    albedo_change: float = math.nan  #: codec albedo / source albedo (``albedo x``); NaN for models


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="stability report over stiff and extreme cases", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--models-only", action="store_true", help="skip the codec cases")
    p.add_argument("--quiet", action="store_true", help="print only failures and the summary")
    p.set_defaults(func=lambda args: run_model_check(verbose=not args.quiet, codecs=not args.models_only))


def direction_pairs() -> tuple[np.ndarray, np.ndarray]:
    """The stiff direction set: every pair of the stiff angles, plus 2048 random pairs: (N, 3) x 2."""
    t, p = np.meshgrid(np.radians(THETAS_DEG), np.radians(PHIS_DEG), indexing="ij")
    w = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1).reshape(-1, 3)
    w[np.abs(w) < 1e-15] = 0.0  # cos 90° is exactly 0, sin 0 exactly 0
    mirrored = w * [-1.0, -1.0, 1.0]
    rng = np.random.default_rng(0)
    r = rng.normal(size=(2, 2048, 3))
    r /= np.linalg.norm(r, axis=-1, keepdims=True)
    n = w.shape[0]
    wi = np.concatenate([np.repeat(w, n, axis=0), w, w, r[0]])
    wo = np.concatenate([np.tile(w, (n, 1)), mirrored, -w, r[1]])
    return wi, wo


def model_cases() -> list[tuple[str, object]]:
    """(name, BRDF) for every analytic model over its extreme parameters."""
    from sim.brdf import (
        AshikhminShirley, BlinnPhong, Distribution, Lafortune, Lambertian, Microfacet, Mirror, Mix, Pearlescent, Phong,
        SmoothGlass, cook_torrance, preset,
    )
    from sim.fresnel import Fresnel

    au = Fresnel.metal("Au")
    cases: list[tuple[str, object]] = [
        ("lambertian", Lambertian([0.8, 0.5, 0.2])),
        ("mirror k=1e4", Mirror(Fresnel.conductor_nk(0.05, 1e4))),
        ("smooth-glass eta=1/1.5", SmoothGlass(1 / 1.5)),
        ("preset alum-bronze", preset("alum-bronze")),
        ("mix lambertian+ggx a=1e-3",
         Mix([(0.5, Lambertian(0.9)), (0.5, Microfacet(Distribution("ggx", 1e-3, 1e-3), au))])),
    ]
    for a in ALPHAS:
        cases.append((f"ggx Au a={a:g}", Microfacet(Distribution("ggx", a, a), au)))
        cases.append((f"beckmann sep a={a:g}", Microfacet(Distribution("beckmann", a, a, "smith-separable"))))
    cases += [
        ("ggx aniso 0.1 x 1e-4", Microfacet(Distribution("ggx", 0.1, 1e-4))),
        ("ggx a=0.1 k=1e4", Microfacet(Distribution("ggx", 0.1, 0.1), Fresnel.conductor_nk(0.05, 1e4))),
        ("ggx a=0.1 eta=1", Microfacet(Distribution("ggx", 0.1, 0.1), Fresnel.dielectric_eta(1.0))),
        ("ggx a=0.1 eta=1/1.5", Microfacet(Distribution("ggx", 0.1, 0.1), Fresnel.dielectric_eta(1 / 1.5))),
    ]
    for e in EXPONENTS:
        cases += [
            (f"phong n={e:g}", Phong(0.2, 0.8, e)),
            (f"blinn-phong n={e:g}", BlinnPhong(0.2, 0.5, e)),
            (f"cook-torrance e={e:g}", cook_torrance(e, Fresnel.dielectric_eta(1.5))),
            (f"ashikhmin {e:g} x {max(e * 1e-3, 1.0):g}", AshikhminShirley(0.3, 0.7, e, max(e * 1e-3, 1.0))),
            (f"lafortune n={e:g}", Lafortune(0.1, [{"cxy": -1.0, "cz": 0.99, "n": e, "rho_s": 0.9}])),
        ]
    cases += [
        ("pearlescent guillen-2020", Pearlescent()),
        ("pearlescent dense, aligned 1e-4", Pearlescent(density=0.5, normal_deviation=1e-4, roughness=0.0,
                                                        thickness_um=1e4, top_roughness=1e-7)),
        ("pearlescent rough 1, eta=3", Pearlescent(normal_deviation=1.0, roughness=1.0, top_roughness=1.0, binder_index=3.0)),
        ("pearlescent no platelets, eta=1", Pearlescent(density=0.0, binder_index=1.0)),
    ]
    return cases


def codec_cases() -> list[tuple[str, object, object]]:
    """(name, encoded table, source table) for every codec on three tabulated models (coarse grids)."""
    from sim.brdf import Distribution, Lambertian, Microfacet, Mix
    from sim.fresnel import Fresnel
    from tables import Table, halfdiff3
    from tables.codecs import build_basis, encode, training_brdfs
    from tables.codecs.base import node_directions

    sources = {
        "ggx-au a=0.1": Microfacet(Distribution("ggx", 0.1, 0.1), Fresnel.metal("Au")),
        "ggx-au a=1e-3": Microfacet(Distribution("ggx", 1e-3, 1e-3), Fresnel.metal("Au")),
        "mix lamb+ggx": Mix([(0.6, Lambertian([0.7, 0.4, 0.2])),
                             (0.4, Microfacet(Distribution("ggx", 0.05, 0.05), Fresnel.dielectric_eta(1.5)))]),
    }
    param = halfdiff3(24, 24, 32)
    wi, wo = node_directions(param)
    basis = build_basis(training_brdfs(n_analytic=10), halfdiff3(12, 12, 16), n_components=8)
    configs = [("lossless", {}), ("quantized", {"mode": "log-u16"}), ("quantized", {"mode": "float16"}),
               ("quantized", {"mode": "mantissa", "bits": 8}), ("lowrank", {"rank": 4}),
               ("lowrank", {"rank": 4, "c_floor": 1e-3}),
               ("pca", {"basis": basis}), ("fit", {"model": "ggx", "max_cells": 2000})]
    cases = []
    for src_name, brdf in sources.items():
        table = Table(param, brdf.eval(wi, wo).reshape(param.shape + (3,)))
        for codec, kw in configs:
            tag = kw.get("mode", kw.get("model", "c_floor" if "c_floor" in kw else ""))
            cases.append((f"{codec}{'-' + tag if tag else ''} [{src_name}]", encode(table, codec, **kw), table))
    return cases


def _rel(a: np.ndarray, b: np.ndarray, floor: float = 0.0) -> float:
    scale = np.maximum(np.abs(a), np.abs(b))
    keep = scale > floor
    return float(np.max(np.abs(a - b)[keep] / scale[keep])) if np.any(keep) else 0.0


def _albedos(brdf, codec: bool) -> np.ndarray:
    """Directional albedo at each of ``ALBEDO_THETAS_DEG``, ``(n, C)``."""
    t = np.radians(ALBEDO_THETAS_DEG)
    wi = np.stack([np.sin(t) * math.cos(0.5), np.sin(t) * math.sin(0.5), np.cos(t)], axis=-1)
    if codec:
        from tables.table import directional_albedo

        return directional_albedo(brdf, wi)
    from sim.properties import albedo

    return albedo(brdf, wi, rtol=1e-4)


def albedo_change(albedo: np.ndarray, source: np.ndarray) -> float:
    """The ratio ``albedo / source`` (each at least ``ALBEDO_FLOOR``) farthest from 1 (either way)."""
    ratio = np.maximum(albedo, ALBEDO_FLOOR) / np.maximum(source, ALBEDO_FLOOR)
    return float(ratio.reshape(-1)[np.argmax(np.abs(np.log(ratio)).reshape(-1))])


def check_case(name: str, brdf, wi: np.ndarray, wo: np.ndarray, codec: bool = False, source=None) -> Row:
    """Evaluate one case on the direction set and judge it (see the module docstring).

    ``source`` (codecs): the table the codec encoded, whose albedo the codec's must stay within
    ``ALBEDO_FACTOR`` of."""
    f = brdf.eval(wi, wo)
    bad = int(np.count_nonzero(~np.isfinite(f)))
    finite = f[np.isfinite(f)]
    up = (wi[:, 2] > 0.0) & (wo[:, 2] > 0.0)
    recip = _rel(f[up], brdf.eval(wo[up], wi[up]))
    w32i, w32o = wi.astype(np.float32), wo.astype(np.float32)
    f32 = brdf.eval(w32i, w32o)
    path = _rel(f32, brdf.eval(w32i.astype(np.float64), w32o.astype(np.float64)))
    sens = _rel(f32, f, 1e-6 * float(np.max(np.abs(finite), initial=0.0)))
    albedo = np.full(1, math.nan)
    try:
        albedo, albedo_problem = _albedos(brdf, codec), ""
    except (ValueError, ArithmeticError) as exc:  # a model returning NaN can break the quadrature
        albedo_problem = f"albedo quadrature failed ({type(exc).__name__})"
    max_albedo = float(np.max(albedo))
    row = Row(name, bad, float(np.min(finite, initial=0.0)), recip, max_albedo, path, sens)
    if source is not None and not albedo_problem:
        row.albedo_change = albedo_change(albedo, _albedos(source, True))
        if not 1.0 / ALBEDO_FACTOR <= row.albedo_change <= ALBEDO_FACTOR:
            row.failures.append(f"albedo x{row.albedo_change:.3g} of its source's (bound: a factor "
                                f"{ALBEDO_FACTOR:g} either way)")
    if albedo_problem or not math.isfinite(max_albedo):
        row.failures.append(albedo_problem or "albedo not finite")
    if bad:
        row.failures.append(f"{bad} NaN/Inf")
    if row.min_value < 0.0:
        row.failures.append(f"negative value {row.min_value:.3g}")
    recip_tol = RECIPROCITY_TOL_TABLE if codec else RECIPROCITY_TOL
    if getattr(brdf, "is_reciprocal", False) and not getattr(brdf, "is_delta", False) and recip > recip_tol:
        row.failures.append(f"reciprocity {recip:.3g} > {recip_tol:g}")
    if getattr(brdf, "conserves_energy", False) and row.max_albedo > 1.0 + ALBEDO_TOL:
        row.failures.append(f"albedo {row.max_albedo:.6f} > 1 + {ALBEDO_TOL:g}")
    if path != 0.0:
        row.failures.append(f"float32 input path differs by {path:.3g}")
    return row


HEADER = (f"{'case':40s} {'nan/inf':>7s} {'min f':>9s} {'recip':>9s} {'max albedo':>10s} {'albedo x':>8s} "
          f"{'f32 path':>8s} {'f32 vs f64':>10s}  status")


def format_row(r: Row) -> str:
    status = "ok" if not r.failures else "FAIL: " + "; ".join(r.failures)
    change = "" if math.isnan(r.albedo_change) else f"{r.albedo_change:.3f}"
    return (f"{r.name:40s} {r.nan_inf:7d} {r.min_value:9.2g} {r.reciprocity:9.2g} {r.max_albedo:10.6f} {change:>8s} "
            f"{r.f32_path:8.2g} {r.f32_sensitivity:10.2g}  {status}")


def run_model_check(verbose: bool = True, codecs: bool = True) -> int:
    """Run every case, print the report; return 0 when no case fails, else 1."""
    start = time.perf_counter()
    wi, wo = direction_pairs()
    cases = [(n, b, None) for n, b in model_cases()]
    if codecs:
        cases += codec_cases()
    rows = [check_case(name, brdf, wi, wo, source is not None, source) for name, brdf, source in cases]
    failed = [r for r in rows if r.failures]
    print(f"gonio check: {len(rows)} cases x {wi.shape[0]} direction pairs "
          f"(θ in {list(THETAS_DEG)} deg x φ in {list(PHIS_DEG)} deg, all pairs + mirrored + opposite + random)")
    print(HEADER)
    for r in rows:
        if verbose or r.failures:
            print(format_row(r))
    print(f"{len(rows) - len(failed)}/{len(rows)} cases pass; {len(failed)} fail "
          f"({time.perf_counter() - start:.1f} s).  'f32 vs f64' is the lobe's conditioning, not a failure.")
    return 1 if failed else 0
