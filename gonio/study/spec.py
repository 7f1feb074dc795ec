"""The study spec: what a study sweeps, its presets, and validation that names the bad key.

A spec is a plain dict (the shape of a TOML table)::

    sample = "gold-ggx"            # a preset name (SAMPLE_PRESETS), an RGL material name found
                                   # in shared/data/measured/rgl, or a sample table (DESIGN.md)
    out = "study-out"              # output folder
    preset = "small"               # "small" | "full": defaults for every key below
    resolutions = [4, 8]           # n: half/difference grid n x n x 2n (θh, θd, φd)
    plans = ["full", "reduced", "adaptive", "scene"]
    integration_s = [0.01, 0.1]    # detector integration time per reading (noise level)
    apertures_deg = [0.0]          # detector acceptance half-angles (0 = the instrument's 0.5°):
                                   # narrower smears less and collects less light (more noise)
    deconvolve = [false]           # also each table with the cones divided out (true), beside the
                                   # raw one (false): tables.deconvolve, refine and aligned grid plans
    codecs = [{ codec = "lossless" }, { codec = "lowrank", rank = 2 }]
    methods = ["nearest", "linear"]
    queries = 10000                # queries timed per point (1e6 in the full preset)
    metric_pairs = 16384           # direction pairs of the value metrics
    images = false                 # also the rendered-sphere image error (slower)
    seed = 0

Plan kinds (each a campaign ``[plan]``, :data:`PLAN_KINDS`): ``full`` the half/difference
plan over the whole φd range (reciprocity and isotropy only), ``reduced`` the same with
bilateral symmetry (half the φd range, half the readings), ``adaptive`` in-plane lines
bisected at the specular peak (``n_initial`` = 2n + 1), ``scene`` the poses a small
sphere scene needs (tolerance 40°/n), ``refine`` the adaptively refined tree of
:mod:`gonio.plans.refine_plan` aiming at an estimated error of :data:`REFINE_ERROR_N` / n
(8 % at n = 4, 2 % at n = 16; the ``iso3`` tree, folded like ``reduced``, for an isotropic
sample; at most :data:`REFINE_BUDGET` readings), ``warped`` the RGL acquisition (:mod:`gonio.plans.warped_plan`: a 32-node retro
NDF pass, then an n x n unit square per incidence at max(3, n/2) incidences over [0, 80°];
skipped for a sample without a lobe), and ``grid4`` the uniform 4-D grid of n θ x 4n φ
cells per direction, reduced by the sample's declared symmetries only (the reference a
smart plan is measured against).  Grid codecs apply to the half/difference and 4-D tables,
``warped-codes`` to the warped ones; a refine tree is stored as it is.
The ``small`` and ``full`` presets sweep :data:`DEFAULT_PLANS`; ``grid4`` is asked for by
name (it costs hours at n = 12).
"""

from __future__ import annotations

import math
import pathlib
from typing import Any, Mapping

from gonio.errors import UsageError

ROOT = pathlib.Path(__file__).resolve().parents[2]
RGL_DIR = ROOT.parent / "shared" / "data" / "measured" / "rgl"

PLAN_KINDS = ("full", "reduced", "adaptive", "scene", "refine", "warped", "grid4")
#: The plans the presets sweep.
DEFAULT_PLANS = ("full", "reduced", "adaptive", "scene", "refine", "warped")
#: A ``refine`` point at resolution n aims at an estimated relative RMSE of REFINE_ERROR_N / n.
REFINE_ERROR_N = 0.32
#: ... and starts no round past this many readings (about 10 instrument-hours).
REFINE_BUDGET = 50_000
METHODS = ("nearest", "linear", "cubic")
#: Analytic samples known by name.
SAMPLE_PRESETS: dict[str, dict[str, Any]] = {
    "gold-ggx": {"model": "microfacet", "distribution": "ggx", "alpha": 0.2,
                 "fresnel": {"conductor": {"material": "Au"}}},
    "lambertian": {"model": "lambertian", "albedo": [0.8, 0.6, 0.4]},
    "alum-bronze": {"model": "preset", "name": "alum-bronze"},
    "clear-coat": {"model": "layered", "coat": {"eta": 1.5, "alpha": 0.04, "absorption": [0.02, 0.1, 0.3]},
                   "base": {"model": "lambertian", "albedo": [0.7, 0.12, 0.08]}},
    "pearlescent": {"model": "pearlescent", "preset": "guillen-2020", "top_roughness": 0.04},
}
_CODECS_SMALL = [{"codec": "lossless"}, {"codec": "quantized", "mode": "log-u16"},
                 {"codec": "quantized", "mode": "float16"}, {"codec": "lowrank", "rank": 2},
                 {"codec": "fit", "model": "ggx", "max_cells": 1500}, {"codec": "warped-codes", "step": 0.0625}]
PRESETS: dict[str, dict[str, Any]] = {
    "small": {"resolutions": [4, 8], "plans": list(DEFAULT_PLANS), "integration_s": [0.01, 0.1],
              "codecs": _CODECS_SMALL, "methods": ["nearest", "linear"], "queries": 10_000,
              "metric_pairs": 1 << 14, "images": False, "seed": 0, "apertures_deg": [0.0],
              "deconvolve": [False]},
    "full": {"resolutions": [4, 8, 12, 16], "plans": list(DEFAULT_PLANS), "integration_s": [0.001, 0.1],
             "codecs": _CODECS_SMALL + [{"codec": "lowrank", "rank": 4},
                                        {"codec": "quantized", "mode": "mantissa", "bits": 6},
                                        {"codec": "factored", "nodes": [90, 32, 32, 32]}],
             "methods": ["nearest", "linear", "cubic"], "queries": 1_000_000,
             "metric_pairs": 1 << 16, "images": True, "seed": 0, "apertures_deg": [0.0],
             "deconvolve": [False]},
}
KEYS = {"sample", "out", "preset"} | set(PRESETS["small"])


class StudyError(UsageError, ValueError):
    """A bad study spec; the message names the key (exit status 2 on the command line)."""


def _fail(key: str, message: str) -> None:
    raise StudyError(f"study.{key}: {message}")


def _list(spec: Mapping[str, Any], key: str) -> list[Any]:
    value = spec[key]
    if not isinstance(value, (list, tuple)) or not value:
        _fail(key, f"must be a non-empty list; got {value!r}")
    return list(value)


def _ints(spec: Mapping[str, Any], key: str, lo: int, hi: int) -> list[int]:
    values = _list(spec, key)
    for k, v in enumerate(values):
        if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
            _fail(f"{key}[{k}]", f"must be an integer in [{lo}, {hi}]; got {v!r}")
    return values


def _choices(spec: Mapping[str, Any], key: str, allowed: tuple[str, ...]) -> list[str]:
    values = _list(spec, key)
    for k, v in enumerate(values):
        if v not in allowed:
            _fail(f"{key}[{k}]", f"must be one of {', '.join(allowed)}; got {v!r}")
    return values


def _floats(spec: Mapping[str, Any], key: str, lo: float, hi: float, unit: str = "s") -> list[float]:
    values = _list(spec, key)
    for k, v in enumerate(values):
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and lo <= v <= hi and math.isfinite(v)
        if not ok:
            _fail(f"{key}[{k}]", f"must be a number in [{lo:g}, {hi:g}] {unit}; got {v!r}")
    return [float(v) for v in values]


def _bools(spec: Mapping[str, Any], key: str) -> list[bool]:
    values = _list(spec, key)
    for k, v in enumerate(values):
        if not isinstance(v, bool):
            _fail(f"{key}[{k}]", f"must be true or false; got {v!r}")
    return values


def _codecs(spec: Mapping[str, Any]) -> list[dict[str, Any]]:
    from tables.codecs import ENCODERS

    values = _list(spec, "codecs")
    for k, v in enumerate(values):
        if not isinstance(v, Mapping) or v.get("codec") not in ENCODERS:
            _fail(f"codecs[{k}]", f"must be a table with codec = one of {', '.join(sorted(ENCODERS))}; got {v!r}")
        if v["codec"] == "pca":
            _fail(f"codecs[{k}]", "pca needs a basis of materials; not swept by studies")
    return [dict(v) for v in values]


def _positive_int(spec: Mapping[str, Any], key: str, lo: int, hi: int) -> int:
    v = spec[key]
    if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
        _fail(key, f"must be an integer in [{lo}, {hi}]; got {v!r}")
    return v


def sample_spec(sample: Any) -> dict[str, Any]:
    """The sample table a study's ``sample`` names (preset, RGL material name or a table)."""
    if isinstance(sample, Mapping):
        return dict(sample)
    if not isinstance(sample, str) or not sample:
        _fail("sample", f"must be a preset name, an RGL material or a sample table; got {sample!r}")
    if sample in SAMPLE_PRESETS:
        return dict(SAMPLE_PRESETS[sample])
    path = pathlib.Path(sample)
    if path.suffix == ".bsdf":
        return {"rgl": str(path.resolve())}
    if (RGL_DIR / f"{sample}.bsdf").is_file():
        return {"rgl": str(RGL_DIR / f"{sample}.bsdf")}
    from sim.brdf import preset_names

    if sample in preset_names():
        return {"model": "preset", "name": sample}
    _fail("sample", f"unknown sample {sample!r}: not a preset ({', '.join(SAMPLE_PRESETS)}, or a Lafortune "
                    f"preset of sim.brdf.preset_names()), nor an RGL material in {RGL_DIR}")
    return {}  # unreachable


def sample_label(sample: Any) -> str:
    """A short name for plots and tables."""
    if isinstance(sample, str):
        return pathlib.Path(sample).stem
    return str(sample.get("name") or pathlib.Path(str(sample.get("rgl", sample.get("model", "sample")))).stem)


def check_study(spec: Mapping[str, Any]) -> dict[str, Any]:
    """The spec with the preset's defaults filled in, validated.

    Raises
    ------
    StudyError
        Unknown key, unknown preset, or a bad sweep value (the message names ``study.KEY[i]``).
    """
    if not isinstance(spec, Mapping):
        raise StudyError(f"study: must be a table; got {type(spec).__name__}")
    unknown = sorted(set(spec) - KEYS)
    if unknown:
        _fail(unknown[0], f"unknown key (allowed: {', '.join(sorted(KEYS))})")
    preset = spec.get("preset", "small")
    if preset not in PRESETS:
        _fail("preset", f"must be one of {', '.join(PRESETS)}; got {preset!r}")
    full = {**PRESETS[preset], **spec, "preset": preset}
    if "sample" not in full:
        _fail("sample", "missing (a preset name, an RGL material or a sample table)")
    full["out"] = str(full.get("out", "study-out"))
    full["resolutions"] = _ints(full, "resolutions", 2, 45)
    full["plans"] = _choices(full, "plans", PLAN_KINDS)
    full["methods"] = _choices(full, "methods", METHODS)
    full["integration_s"] = _floats(full, "integration_s", 1e-5, 100.0)
    full["apertures_deg"] = _floats(full, "apertures_deg", 0.0, 10.0, "deg")
    full["deconvolve"] = _bools(full, "deconvolve")
    full["codecs"] = _codecs(full)
    full["queries"] = _positive_int(full, "queries", 1, 10_000_000)
    full["metric_pairs"] = _positive_int(full, "metric_pairs", 64, 1 << 22)
    full["seed"] = _positive_int(full, "seed", 0, 2 ** 31)
    if not isinstance(full["images"], bool):
        _fail("images", f"must be true or false; got {full['images']!r}")
    return full


__all__ = ["StudyError", "check_study", "sample_spec", "sample_label", "PRESETS", "SAMPLE_PRESETS", "PLAN_KINDS",
           "DEFAULT_PLANS", "REFINE_ERROR_N", "REFINE_BUDGET",
           "METHODS", "RGL_DIR"]
