"""Adaptive refinement in the sample's own coordinates: split the cells whose estimated error is too large.

The plan measures the nodes of a coarse grid in a :class:`~tables.refined.layout.RefinedLayout`
(3-D for an isotropic sample, 4-D otherwise), splits every cell once so each has an error
estimate, then repeats: estimate each leaf's interpolation error a posteriori
(:func:`tables.refined.error.estimate`: curvature from second differences, and the
surplus of the last split), stop when the estimate of the cosine-weighted relative RMSE over
the hemisphere is at most ``target`` (or the budget is spent, or no leaf can be split), else
split the fewest leaves that should bring it there (:func:`tables.refined.error.marked`),
along the axes their error lies on, and measure the new nodes as one batch (scheduled by
``order``).  The result is a :class:`~tables.refined.RefinedTable` whose ``eval`` covers
the whole hemisphere with multilinear interpolation in its leaves; blind nodes are filled
and marked so (:data:`tables.refined.FILLED`).  Every decision depends on the readings
only, so a resumed run that replays its logged readings plans the same poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Generator, Sequence

import numpy as np

from gonio.errors import PlanError
from gonio.messages import Calibrate, Message
from gonio.plans.core import BlindReason, Order, make_context, measure_batch
from gonio.poses import Pose, pose_keys, unique_poses
from tables.errors import TableError
from tables.refined.checks import MEASURED, PENDING
from tables.refined.table import RefinedTable
from tables.refined.error import estimate, marked
from tables.refined.layout import RefinedLayout


@dataclass
class RefinedMeasured:
    """What a refine plan measured: the table, and the estimate after each round.

    Attributes
    ----------
    table : RefinedTable
        The refined table (calibrated readings, blind nodes filled).
    estimates : list of float
        The estimated relative RMSE after each round (after the first split).
    readings : list of int
        Readings taken by the end of each round.
    stopped : str
        Why the refinement stopped: ``"target"``, ``"budget"`` or ``"max_level"``.
    """

    table: RefinedTable
    estimates: list[float] = field(default_factory=list)
    readings: list[int] = field(default_factory=list)
    stopped: str = ""


def _check(name: str, value: Any, lo: float, hi: float = math.inf) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
        raise PlanError(f"{name} must be a number in [{lo:g}, {hi:g}]; got {value!r}")


def _measure(table: RefinedTable, ids: np.ndarray, ctx: Any,
             taken: dict[tuple[int, ...], np.ndarray]) -> Generator[Message, Any, int]:
    """Measure the pending nodes ``ids``, each distinct pose once in a run (``taken`` holds the
    poses read in earlier rounds, by :func:`gonio.poses.pose_keys`: a pole node of a new
    φd is the same pose); returns the readings taken."""
    poses, pose_of = unique_poses(table.poses_of(ids))
    keys = [tuple(k) for k in pose_keys(poses).tolist()]
    new = np.asarray([k not in taken for k in keys], dtype=bool)
    got = yield from measure_batch(poses[new], ctx)
    channels = table.channels or (got.values.shape[1] if got.values.ndim == 2 and got.values.shape[1] else 1)
    per_pose = np.full((len(poses), channels), np.nan)
    for j in np.flatnonzero(~new):
        per_pose[j] = taken[keys[j]]
    if len(got.poses):
        rows = np.flatnonzero(new)[got.source]
        per_pose[rows] = got.values
        taken.update((keys[j], per_pose[j]) for j in rows)
    values = per_pose[pose_of]
    ok = np.all(np.isfinite(values), axis=1)
    if not ok.any() and not np.any(table.status == MEASURED):
        raise PlanError("the base grid has no reachable pose: nothing to refine from")
    table.set_readings(ids, np.where(ok[:, None], values, 0.0), ok)
    return len(got.poses)


def refine_plan(layout: RefinedLayout | str = "iso3", base: Sequence[int] = (), *, target: float = 0.02,
                max_level: int = 5, safety: float = 0.8, budget_readings: int = 0,
                blind_reason: BlindReason | None = None, order: Order | None = None, start: Pose | None = None,
                calibrate: bool = True) -> Generator[Message, Any, RefinedMeasured]:
    """Refine until the estimated error meets ``target`` (module docstring).

    Parameters
    ----------
    layout : RefinedLayout or str
        The coordinates (``"iso3"`` needs an isotropic, mirror-symmetric sample; ``"iso3u"``
        an isotropic one; ``"aniso4"`` nothing).
    base : sequence of int
        Root cells per axis; default 4 per θ axis and 4 (iso3) or 8 (2π) per φ axis.
    target : float
        Estimated cosine-weighted relative RMSE to stop at (dimensionless, > 0).
    max_level : int
        Most halvings of a root cell per axis.
    safety : float
        Rounds aim at ``safety · target`` (in (0, 1]).
    budget_readings : int
        Readings after which no further round starts (0: none): a run ends at most one
        round past it.
    blind_reason, order, start, calibrate
        As for :func:`gonio.plans.core.measure_poses`.

    Returns
    -------
    RefinedMeasured
    """
    try:
        lay = layout if isinstance(layout, RefinedLayout) else RefinedLayout(str(layout))
    except TableError as exc:
        raise PlanError(str(exc)) from None
    _check("target", target, 1e-6, 10.0)
    _check("safety", safety, 1e-3, 1.0)
    if isinstance(budget_readings, bool) or not isinstance(budget_readings, int) or budget_readings < 0:
        raise PlanError(f"budget_readings must be an integer >= 0; got {budget_readings!r}")
    base = tuple(base) or tuple(8 if (p and h > 4) else 4 for p, h in zip(lay.periodic, lay.hi))
    try:
        table = RefinedTable.empty(lay, base, max_level, name="refined")
    except TableError as exc:
        raise PlanError(str(exc)) from None
    ctx = make_context(blind_reason, order, start)
    if calibrate:
        yield Calibrate()
    result = RefinedMeasured(table)
    read: dict[tuple[int, ...], np.ndarray] = {}
    taken = yield from _measure(table, np.flatnonzero(table.status == PENDING), ctx, read)
    while True:
        est = estimate(table)
        leaves, axes = marked(table, est, target, safety)
        if np.isfinite(est.value):
            result.estimates.append(est.value)
            result.readings.append(taken)
        if not len(leaves):
            result.stopped = "target" if est.value <= target else "max_level"
            return result
        if budget_readings and taken >= budget_readings:
            result.stopped = "budget"
            return result
        new = table.refine(leaves, axes)
        taken += yield from _measure(table, new, ctx, read)


__all__ = ["refine_plan", "RefinedMeasured"]
