"""``gonio study``: error against cost for every way of acquiring, storing and querying a BRDF.

For one sample, a study sweeps acquisition resolution x plan kind x detector
aperture x integration time (each one simulated acquisition, an :class:`AcquisitionKey`,
:func:`gonio.study.acquire.acquire`; a narrower aperture smears less and collects less
light, so its noise, and the integration that buys it back, show in the points), then for each
table every codec x interpolation method (:func:`tables.codecs.encode`), plus the
uncompressed table itself (codec ``none``).  Each point records

* ``instrument_s`` / ``instrument_h``: simulated instrument time (calibration, scheduled
  tour, integration and readout of every reading) and ``motion_s`` of the tour alone;
* ``acquire_wall_s``: wall time of simulating and gridding that acquisition (shared by the
  points of one acquisition), ``encode_wall_s``, and ``query_wall_s`` for ``queries_timed``
  random queries with ``query_s_per_1e6`` its extrapolation to 10^6 queries (exact when
  ``queries_timed`` is 10^6, as in the full preset);
* ``bytes``: stored payload (``EncodedTable.nbytes``; for ``none`` the raw values in the
  gridded table's precision, float32 by default: :mod:`tables.precision`);
* every metric of :func:`tables.metrics.compare` against the ground-truth sample (over the
  whole θ < 80° caps), and ``scene_cos_rel_rmse``, the same error at the direction pairs
  the ``scene`` plan's scene asks for (the error a scene-driven campaign is judged by).

Artefacts (:mod:`gonio.study.plots`): ``study.csv``, ``study.md`` and the plots
``error_vs_instrument_time.png`` and ``error_vs_bytes.png`` with their Pareto fronts.

This module computes points; :func:`gonio.study.runner.run_study` runs the acquisitions
(in this process or as Dask tasks, :mod:`gonio.study.distributed`), logs each as it finishes
(:mod:`gonio.study.log`) and writes the artefacts.
"""

from __future__ import annotations

import functools
import itertools
import math
import pathlib
import time
from dataclasses import dataclass, field
from typing import Any, Mapping, NamedTuple

import numpy as np

from gonio.campaign.file import checked_plan
from gonio.errors import NDFRecoveryError, NoLobeError
from gonio.study.acquire import Acquisition, acquire, deconvolved_acquisition
from gonio.study.spec import REFINE_BUDGET, REFINE_ERROR_N, StudyError

#: Incidences (deg) of the adaptive in-plane lines.
ADAPTIVE_THETA_I_DEG = [10.0, 30.0, 50.0, 70.0]
#: The scene of ``scene`` plans: a sphere under one light seen by one camera (examples/scene.toml).
SCENE = {"isotropic": True, "reciprocal": True, "camera": {"position": [0.0, 0.0, 5.0]},
         "lights": [{"position": [3.0, 0.0, 4.0]}], "objects": [{"shape": "sphere", "samples": 400}]}


@dataclass
class StudyResult:
    """The points of a study and where its artefacts went.

    Attributes
    ----------
    spec : dict
        The validated spec (preset defaults filled in, plus ``label``, the sample's name).
    rows : list of dict
        One dict per point, the columns of ``study.csv`` (see the module docstring).
    files : dict
        Artefact name (``csv``, ``markdown``, ``time_png``, ``bytes_png``, ``spec``) -> path.
    wall_s : float
        Wall seconds of the whole study (artefacts excluded).
    """

    spec: dict[str, Any]
    rows: list[dict[str, Any]] = field(default_factory=list)
    files: dict[str, pathlib.Path] = field(default_factory=dict)
    wall_s: float = 0.0


def campaign_plan(kind: str, n: int, reciprocal: bool = True,
                  isotropic: bool = True) -> tuple[dict[str, Any], dict[str, Any]]:
    """The campaign ``[plan]`` and ``[output]`` of a study plan kind at resolution ``n``.

    The table is a half/difference table of n x n x 2n cells (φd over [0, π)), aligned with
    the readings for ``full``/``reduced`` and ``scene`` (which measures only the nodes its
    scene's pairs interpolate from), kernel-gridded from the scattered readings for
    ``adaptive``.  For a sample that does not declare reciprocity (``reciprocal=False``:
    measured data) it is the unfolded n x n x 4n ``halfdiff3u`` (φd over [0, 2π)), measured so.
    ``refine`` keeps its own tree and ``grid4`` its own 4-D grid (:mod:`gonio.study.spec`).
    """
    if kind in ("refine", "warped", "grid4"):
        return _own_table_plan(kind, n, reciprocal, isotropic)
    phi_cells = 2 * n if reciprocal else 4 * n
    raw: dict[str, Any] = {"kind": "half_diff", "n_theta_h": n, "n_theta_d": n, "n_phi_d": phi_cells,
                           "reciprocal": reciprocal}
    if kind == "reduced":
        raw["bilateral"] = True
    elif kind == "adaptive":
        raw = {"kind": "adaptive", "theta_i_deg": ADAPTIVE_THETA_I_DEG, "n_initial": 2 * n + 1, "max_rounds": 4}
    elif kind == "scene":
        raw = {"kind": "scene", "scene": {**SCENE, "tolerance_deg": 40.0 / n, "reciprocal": reciprocal},
               "shape": [n, n, phi_cells]}
    plan = checked_plan(raw)  # the dicts above are fixed: a CampaignFileError here is a bug
    param = "auto" if raw["kind"] in ("half_diff", "scene") else ("halfdiff3" if reciprocal else "halfdiff3u")
    shape = [] if raw["kind"] == "scene" else [n, n, phi_cells]
    output = {"param": param, "shape": shape, "pose": "commanded", "table": f"{kind}-{n}"}
    return plan, output


def _own_table_plan(kind: str, n: int, reciprocal: bool, isotropic: bool) -> tuple[dict[str, Any], dict[str, Any]]:
    """``refine``, ``warped`` and ``grid4``: plans whose table is their own (a tree, a
    WarpedTable, the grid's spherical4)."""
    if kind == "refine":
        raw = {"kind": "refine", "layout": "iso3" if isotropic else "aniso4", "target": REFINE_ERROR_N / n,
               "safety": 1.0, "budget_readings": REFINE_BUDGET}
    elif kind == "warped":
        raw = {"kind": "warped", "resolution": max(n, 4), "n_theta_i": max(3, n // 2), "n_theta_h": 32,
               "theta_max_deg": 80.0}
    else:
        raw = {"kind": "grid", "n_theta": n, "n_phi": 4 * n, "isotropic": isotropic, "reciprocal": reciprocal}
    plan = checked_plan(raw)  # the dicts above are fixed: a CampaignFileError here is a bug
    return plan, {"param": "auto", "shape": [], "pose": "commanded", "table": f"{kind}-{n}"}


def codec_label(codec: Mapping[str, Any]) -> str:
    """``lowrank rank=2`` style name of a codec entry."""
    params = " ".join(f"{k}={v}" for k, v in codec.items() if k != "codec")
    return f"{codec['codec']} {params}".strip()


def time_queries(brdf: Any, n: int, seed: int) -> float:
    """Wall seconds of ``brdf.eval`` on ``n`` random direction pairs (θ < 80°)."""
    from tables.metrics import sample_pairs

    wi, wo = sample_pairs(n, seed + 1)
    start = time.perf_counter()
    brdf.eval(wi, wo)
    return time.perf_counter() - start


@functools.lru_cache(maxsize=1)
def scene_pairs() -> tuple[np.ndarray, np.ndarray]:
    """The (wi, wo) pairs the study's scene (:data:`SCENE`) asks for: (Q, 3) x 2."""
    from gonio.poses import directions
    from gonio.scene import parse_scene, queries

    return directions(queries(parse_scene({**SCENE, "tolerance_deg": 5.0})))


def measure_point(truth: Any, brdf: Any, spec: Mapping[str, Any]) -> dict[str, float]:
    """Every metric of ``brdf`` against ``truth`` (also ``scene_cos_rel_rmse`` at the scene's
    own direction pairs) and its query timing."""
    from tables.metrics import compare, cosine_weighted_rel_rmse

    metrics = compare(truth, brdf, n=spec["metric_pairs"], seed=spec["seed"], images=spec["images"])
    wi, wo = scene_pairs()
    metrics["scene_cos_rel_rmse"] = cosine_weighted_rel_rmse(truth.eval(wi, wo), brdf.eval(wi, wo), wi[:, 2])
    q = time_queries(brdf, spec["queries"], spec["seed"])
    return {**metrics, "queries_timed": spec["queries"], "query_wall_s": q,
            "query_s_per_1e6": q * 1e6 / spec["queries"]}


def _methods(codec: Mapping[str, Any], methods: list[str]) -> list[str]:
    """Interpolation methods a codec is swept over: fits and factored models are evaluated
    directly, not interpolated (one row, method "-")."""
    return ["-"] if codec["codec"] in ("fit", "factored") else methods


def encoded_points(truth: Any, acq: Acquisition, spec: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The codec x method points of one acquisition (codec ``none``: the table itself)."""
    from tables.codecs import encode

    if not hasattr(acq.table, "with_method"):  # a tree or a warped table: only its own codecs apply
        return own_table_points(truth, acq.table, spec)
    out = []
    for codec in [{"codec": "none"}] + [c for c in spec["codecs"] if c["codec"] not in OWN_TABLE_CODECS]:
        params = {k: v for k, v in codec.items() if k != "codec"}
        for method in _methods(codec, spec["methods"]):
            table = acq.table.with_method(spec["methods"][0] if method == "-" else method)
            if codec["codec"] == "none":
                brdf, nbytes, wall = table, int(np.asarray(table.values).nbytes), 0.0
            else:
                brdf = encode(table, codec["codec"], **params)
                nbytes, wall = int(brdf.nbytes), brdf.encode_seconds
            out.append({"codec": codec_label(codec), "method": method, "bytes": nbytes, "encode_wall_s": wall,
                        **measure_point(truth, brdf, spec)})
    return out


#: Codecs of warped tables (the others encode grid tables).
OWN_TABLE_CODECS = ("warped-codes",)


def valid_nodes(table: Any) -> int:
    """Measured cells of a grid table, measured nodes of a tree or a warped table."""
    if hasattr(table, "counts"):
        return int(table.counts()["measured"])
    return int(np.count_nonzero(table.valid if hasattr(table, "valid") else table.mask))


def own_table_points(truth: Any, table: Any, spec: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The points of a refine tree (stored as it is) or a WarpedTable (as it is, and under
    each ``warped-codes`` entry of the spec): method ``-``, their own interpolation."""
    from tables.codecs import encode
    from tables.warped import WarpedTable

    out = [{"codec": "none", "method": "-", "bytes": int(table.nbytes), "encode_wall_s": 0.0,
            **measure_point(truth, table, spec)}]
    for codec in spec["codecs"] if isinstance(table, WarpedTable) else []:
        if codec["codec"] in OWN_TABLE_CODECS:
            enc = encode(table, codec["codec"], **{k: v for k, v in codec.items() if k != "codec"})
            out.append({"codec": codec_label(codec), "method": "-", "bytes": int(enc.nbytes),
                        "encode_wall_s": enc.encode_seconds, **measure_point(truth, enc, spec)})
    return out


class AcquisitionKey(NamedTuple):
    """One acquisition of the sweep: its place in sweep order and what it measures.

    Attributes
    ----------
    index : int
        Position in sweep order (resolutions x plans x apertures x integration times).
    plan : str
        Plan kind (:data:`gonio.study.spec.PLAN_KINDS`).
    resolution : int
        Resolution n of the plan.
    aperture_deg : float
        Detector acceptance half-angle (deg; 0 = the instrument's).
    integration_s : float
        Integration time per reading (s).
    """

    index: int
    plan: str
    resolution: int
    aperture_deg: float
    integration_s: float

    @property
    def name(self) -> str:
        """The key of this acquisition in the study log and on a Dask cluster (exact floats)."""
        return (f"{self.index:04d}:{self.plan}:n={self.resolution}:aperture={self.aperture_deg!r}"
                f":t={self.integration_s!r}")

    @property
    def label(self) -> str:
        """``reduced n=4 t=0.01 s`` (and the aperture when not the instrument's): for progress lines."""
        aperture = f" aperture {self.aperture_deg:g}°" if self.aperture_deg else ""
        return f"{self.plan} n={self.resolution} t={self.integration_s:g} s{aperture}"


def sweep_keys(spec: Mapping[str, Any]) -> list[AcquisitionKey]:
    """Every acquisition of the validated ``spec``, in sweep order."""
    combos = itertools.product(spec["resolutions"], spec["plans"], spec["apertures_deg"], spec["integration_s"])
    return [AcquisitionKey(k, kind, n, aperture, t_int) for k, (n, kind, aperture, t_int) in enumerate(combos)]


def build_truth(sample: Mapping[str, Any]) -> Any:
    """The ground-truth sample of a resolved sample table (:func:`gonio.study.spec.sample_spec`).

    Raises
    ------
    StudyError
        A bad sample table (the message names the key).
    """
    from gonio.samples import sample_from_spec
    from sim.errors import SpecError

    try:
        return sample_from_spec(dict(sample), where="study.sample")
    except SpecError as exc:
        raise StudyError(str(exc)) from None


def study_points(truth: Any, spec: Mapping[str, Any], progress: Any = None) -> list[dict[str, Any]]:
    """Every point of the sweep (see the module docstring), in sweep order, in this process.

    ``progress`` (a callable, optional) is called with one line per acquisition.
    """
    rows = []
    for key in sweep_keys(spec):
        points, line = acquisition_points(truth, spec, key)
        if progress:
            progress(line)
        rows += points
    return rows


def acquisition_points(truth: Any, spec: Mapping[str, Any], key: AcquisitionKey) -> tuple[list[dict[str, Any]], str]:
    """The points of one acquisition, and the progress line that says what it measured.

    Depends on nothing but its arguments: every acquisition's instrument noise is seeded with
    the spec's ``seed`` (and every metric with the same), never from a shared stream, so the
    points are the same whatever ran before, in this process or another.  Numba and OpenBLAS
    run on one thread (:func:`tables.codecs.threads.single_threaded`) as in every study.

    Parameters
    ----------
    truth : BRDF
        The ground-truth sample (:func:`build_truth`).
    spec : dict
        The validated spec, with ``label``.
    key : AcquisitionKey
        Which acquisition.

    Returns
    -------
    rows : list of dict
        One per table (as measured, and deconvolved when the spec asks) x codec x method
        (none when a warped plan finds no lobe to measure).
    line : str
        ``reduced n=4 t=0.01 s: 44 readings, 0.01 instrument h``, or why it was skipped.
    """
    from gonio.mockrig import mock_config
    from tables.codecs.threads import single_threaded

    plan, output = campaign_plan(key.plan, key.resolution, bool(getattr(truth, "is_reciprocal", False)),
                                 bool(getattr(truth, "is_isotropic", False)))
    config = mock_config({"aperture_deg": key.aperture_deg})
    with single_threaded():
        try:
            acq = acquire(truth, plan, output, key.integration_s, spec["seed"], config=config)
        except (NoLobeError, NDFRecoveryError) as exc:  # a warped plan on a diffuse sample
            return [], f"{key.label}: skipped ({exc})"
        head = {"sample": spec["label"], "plan": key.plan, "resolution": key.resolution,
                "integration_s": key.integration_s,
                "aperture_deg": math.degrees(config.detector.aperture_half_angle), "readings": acq.readings,
                "valid_cells": valid_nodes(acq.table), "instrument_s": acq.instrument_s,
                "instrument_h": acq.instrument_s / 3600.0, "motion_s": acq.motion_s, "acquire_wall_s": acq.wall_s}
        rows = []
        for deconvolve in spec.get("deconvolve", [False]):  # the table as measured, and with the cones divided out
            got, wall = deconvolved_acquisition(acq, plan, output, config) if deconvolve else (acq, 0.0)
            if got is None:
                continue  # a table not made of its readings at its nodes (adaptive, warped)
            extra = {"deconvolved": deconvolve, "deconvolve_wall_s": wall}
            rows += [{**head, **extra, **p} for p in encoded_points(truth, got, spec)]
    return rows, f"{key.label}: {acq.readings} readings, {acq.instrument_s / 3600:.2f} instrument h"


__all__ = ["StudyResult", "AcquisitionKey", "sweep_keys", "build_truth", "study_points", "acquisition_points",
           "campaign_plan", "codec_label", "time_queries"]
