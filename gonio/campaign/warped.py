"""Campaign files of the ``retro_ndf`` and ``warped`` plan kinds: keys, checks, plan and result.

``[plan]`` keys (schema in :data:`RETRO_KEYS` / :data:`WARPED_KEYS`; degrees in ``_deg`` keys)::

    kind = "warped"            # or "retro_ndf" (the retro pass alone)
    n_theta_h = 32             # NDF nodes in θh (u = sqrt(θh / 90°) uniform)
    n_phi_h = 1                # φh rows (1: isotropic)
    offset_deg = 6.0           # light-detector separation of the retro pass (> the blind cone)
    ndf_tolerance = 1e-7       # power iteration: relative change to stop at ...
    ndf_iterations = 200       # ... within this many iterations, else an error
    budget_h = 0.0             # instrument-time budget (h); 0 = none
    # warped only:
    theta_i_deg = []           # incidences; empty: n_theta_i uniform over [0, theta_max_deg]
    n_theta_i = 8
    theta_max_deg = 80.0
    resolution = 16            # n x n unit square per incidence
    vndf_resolution = 64
    min_lobe_peak = 3.0        # refuse an NDF with π max D below this (a diffuse sample)

:func:`plan_problems` is what ``gonio run --check`` (and every run) checks before any
reading: the offset against the instrument's blind cone, and, when the campaign simulates
its sample, the sample's own noise-free retro-reflection at the planned poses (does the NDF
recovery converge; is there a lobe to warp into) and the instrument time of each pass
against ``budget_h``.  Real hardware has no sample to simulate: the same refusals then come
from the retro pass itself (:class:`~gonio.errors.NDFRecoveryError`,
:class:`~gonio.errors.NoLobeError`), before the warped pass takes a reading.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from gonio.errors import NDFRecoveryError, NoLobeError
from gonio.plans.warped_plan import (
    DEFAULT_MIN_LOBE_PEAK, DEFAULT_OFFSET_DEG, blind_cone, check_lobe, ndf_shape, recover, retro_ndf_plan,
    retro_poses, warped_plan, warped_poses,
)
from gonio.plans.core import Measured
from gonio.schema import Field
from sim.instrument.config import InstrumentConfig

DEG = math.pi / 180.0
RETRO_KEYS: dict[str, Field] = {
    "n_theta_h": Field(int, default=32, lo=3, hi=256, doc="NDF nodes in θh"),
    "n_phi_h": Field(int, default=1, lo=1, hi=64, doc="NDF rows in φh (1: isotropic)"),
    "offset_deg": Field(float, default=DEFAULT_OFFSET_DEG, lo=0.0, hi=45.0, doc="light-detector separation"),
    "ndf_tolerance": Field(float, default=1e-7, lo=1e-15, hi=0.1),
    "ndf_iterations": Field(int, default=200, lo=1, hi=100_000),
    "budget_h": Field(float, default=0.0, lo=0.0, doc="instrument-time budget (h); 0 = none"),
}
WARPED_KEYS: dict[str, Field] = {
    **RETRO_KEYS,
    "theta_i_deg": Field(list, default=[], items=float, lo=0.0, hi=90.0, doc="incidences (empty: n_theta_i)"),
    "n_theta_i": Field(int, default=8, lo=1, hi=64),
    "theta_max_deg": Field(float, default=80.0, lo=0.0, hi=90.0),
    "resolution": Field(int, default=16, lo=4, hi=64, doc="n x n unit square per incidence"),
    "vndf_resolution": Field(int, default=64, lo=8, hi=256),
    "min_lobe_peak": Field(float, default=DEFAULT_MIN_LOBE_PEAK, lo=0.0, doc="π max D below which: no lobe"),
}


def theta_i_nodes(plan: Mapping[str, Any]) -> np.ndarray:
    """The warped plan's incident polar angles (rad)."""
    if plan["theta_i_deg"]:
        return np.radians(np.asarray(plan["theta_i_deg"], dtype=np.float64))
    return np.linspace(0.0, plan["theta_max_deg"] * DEG, plan["n_theta_i"])


def _retro_kw(plan: Mapping[str, Any]) -> dict[str, Any]:
    return dict(n_theta_h=plan["n_theta_h"], n_phi_h=plan["n_phi_h"], offset=plan["offset_deg"] * DEG,
                tolerance=plan["ndf_tolerance"], iterations=plan["ndf_iterations"])


def build(plan: Mapping[str, Any], **opts: Any) -> Any:
    """The plan generator of a checked ``retro_ndf`` or ``warped`` ``[plan]``."""
    if plan["kind"] == "retro_ndf":
        return retro_ndf_plan(**_retro_kw(plan), **opts)
    return warped_plan(theta_i_nodes(plan), plan["resolution"], vndf_resolution=plan["vndf_resolution"],
                       min_lobe_peak=plan["min_lobe_peak"], **_retro_kw(plan), **opts)


def instrument_config(spec: Mapping[str, Any]) -> InstrumentConfig:
    """The configuration the campaign's instrument has (the mock's; the default one for real ports)."""
    from gonio.mockrig import mock_config

    return mock_config(spec.get("instrument", {}).get("mock", {}))


def estimate_hours(poses: np.ndarray, spec: Mapping[str, Any], config: InstrumentConfig, channels: int) -> float:
    """Instrument time (h) of measuring ``poses`` in plan order: the stages' motion
    (:meth:`gonio.schedule.motion.MotionModel.path_time`) plus, per reading, the integration (once
    per channel when read sequentially) and the detector's readout."""
    from gonio.schedule.motion import MotionModel

    det = spec.get("detector", {})
    reads = channels if det.get("read", "all") == "sequential" else 1
    per = reads * (det.get("integration_time_s", 0.05) + config.detector.readout_time)
    return (MotionModel.from_config(config).path_time(poses) + len(poses) * per) / 3600.0


def plan_problems(spec: Mapping[str, Any], sample: Any, where: str) -> list[str]:
    """Every problem of a ``retro_ndf`` / ``warped`` plan knowable before any reading (module docstring)."""
    plan, problems = spec["plan"], []
    config = instrument_config(spec)
    cone = blind_cone(config)
    if plan["offset_deg"] * DEG < cone:
        problems.append(f"{where}.offset_deg: {plan['offset_deg']:g}° lies inside the instrument's blind cone "
                        f"({math.degrees(cone):.2f}°: the arms cannot bring light and detector closer); "
                        f"use offset_deg >= {math.ceil(math.degrees(cone) * 10) / 10:g}")
        return problems
    if plan["kind"] == "warped":
        theta = theta_i_nodes(plan)
        if np.any(np.diff(theta) <= 0.0):
            problems.append(f"{where}.theta_i_deg: must be strictly increasing; got {plan['theta_i_deg']}")
            return problems
    if sample is None:
        return problems
    shape = ndf_shape(plan["n_theta_h"], plan["n_phi_h"])
    poses, source, w, wi, wo = retro_poses(shape, plan["offset_deg"] * DEG)
    from sim.instrument import blind_reason

    reach = np.flatnonzero(blind_reason(poses, config) == "")
    channels = int(getattr(sample, "channels", 1))
    hours = estimate_hours(poses[reach], spec, config, channels)
    got = Measured(poses[reach], sample.eval(wi[reach], wo[reach]), reach)
    try:
        ndf = recover(got, poses, source, w, wi, wo, shape, plan["offset_deg"] * DEG, plan["ndf_tolerance"],
                      plan["ndf_iterations"])
        if plan["kind"] == "warped":
            check_lobe(ndf.ndf, plan["min_lobe_peak"])
    except NDFRecoveryError as exc:
        return problems + [f"{where}: {exc} (found on the sample's own retro-reflection)"]
    except NoLobeError as exc:
        return problems + [f"{where}.kind: {exc} (found on the sample's own retro-reflection)"]
    budget = plan["budget_h"]
    if budget and budget < hours:
        return problems + [f"{where}.budget_h: {budget:g} h is too small for the coarsest pass: the retro pass "
                           f"alone needs about {hours:.3f} h ({len(reach)} readings)"]
    if plan["kind"] == "warped" and budget:
        from tables.warped import WarpGrid

        grid = WarpGrid.from_ndf(ndf.ndf, theta_i_nodes(plan), (0.0,), plan["resolution"], plan["vndf_resolution"])
        wposes = warped_poses(grid)[0]  # the distinct poses
        wposes = wposes[blind_reason(wposes, config) == ""]
        total = hours + estimate_hours(wposes, spec, config, channels)
        if budget < total:
            problems.append(f"{where}.budget_h: {budget:g} h is too small: the retro pass needs about {hours:.3f} h "
                            f"and the warped pass about {total - hours:.3f} h more ({len(wposes)} readings at "
                            f"resolution {plan['resolution']}); lower plan.resolution or plan.n_theta_i")
    return problems


__all__ = ["RETRO_KEYS", "WARPED_KEYS", "build", "plan_problems", "theta_i_nodes", "estimate_hours",
           "instrument_config"]
