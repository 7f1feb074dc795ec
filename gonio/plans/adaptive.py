"""Adaptive refinement: measure coarse lines, then bisect where neighbouring readings jump.

Each line is a straight segment in pose space, pose(t) = start + t (end - start), t ∈ [0, 1].
Round 0 measures ``n_initial`` equally spaced points per line; every later round measures,
as one batch (so it is scheduled as a whole), the midpoints of the neighbouring pairs whose
readings differ by more than ``threshold`` relative to the larger one,

    max_c |f_a,c - f_b,c| / max(|f_a,c|, |f_b,c|, floor) > threshold,

or whose end is mispredicted by as much by the line through its two neighbours (a
curvature test, so that a peak between two equal readings is not missed), until no pair qualifies, the pair is shorter than ``min_step`` (rad, the largest axis change
between the two poses) or ``max_rounds`` rounds are done.  Around a specular peak of width
σ the spacing thus ends near ``min(min_step, σ · threshold)`` while flat parts stay coarse
(the classic adaptive bisection of a 1-D function, e.g. W. H. Press et al., *Numerical
Recipes*, 3rd ed., Sec. 4.7).  Blind points split a line: pairs with a blind end are not
compared.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gonio.errors import PlanError
from gonio.messages import Calibrate
from gonio.plans.core import Measured, Plan, make_context, measure_batch, stack_values
from gonio.poses import HALF_PI, fold_phi

Array = NDArray[np.float64]


def in_plane_segments(theta_i: ArrayLike, theta_max: float = 85.0 * np.pi / 180.0) -> Array:
    """Two lines per incidence angle in the plane of incidence, shape ``(2 n_i, 2, 4)``.

    For each θi (rad): the light's side (φo = 0, θo from θmax to 0) and the specular side
    (φo = π, θo from 0 to θmax), which holds the mirror direction θo = θi.
    """
    t_i = np.asarray(theta_i, dtype=np.float64).reshape(-1)
    if t_i.size == 0 or np.any(~np.isfinite(t_i)) or np.any((t_i < 0) | (t_i > HALF_PI)):
        raise PlanError(f"theta_i must be angles in [0, π/2] rad; got {t_i}")
    if not 0.0 < theta_max <= HALF_PI:
        raise PlanError(f"theta_max must lie in (0, π/2] rad; got {theta_max!r}")
    segs = []
    for t in t_i:
        segs.append([[t, 0.0, theta_max, 0.0], [t, 0.0, 0.0, 0.0]])
        segs.append([[t, 0.0, 0.0, np.pi], [t, 0.0, theta_max, np.pi]])
    return np.asarray(segs, dtype=np.float64)


def _segments(segments: ArrayLike) -> Array:
    s = np.asarray(segments, dtype=np.float64)
    if s.ndim != 3 or s.shape[1:] != (2, 4) or not np.all(np.isfinite(s)):
        raise PlanError(f"segments must be finite, shape (L, 2, 4) = (line, start/end, pose); got {s.shape}")
    return s


def _poses(segs: Array, line: NDArray[np.intp], t: Array) -> Array:
    start, end = segs[line, 0], segs[line, 1]
    p = start + t[:, None] * (end - start)
    p[:, 1], p[:, 3] = fold_phi(p[:, 1]), fold_phi(p[:, 3])
    return p


def _relative(a: Array, b: Array, floor: float) -> Array:
    """max over channels of |a - b| / max(|a|, |b|, floor); NaN where a value is unknown."""
    scale = np.maximum(np.maximum(np.abs(a), np.abs(b)), floor)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.where(scale > 0, np.abs(a - b) / scale, 0.0)
    return np.where(np.all(np.isfinite(a) & np.isfinite(b), axis=-1), np.max(rel, axis=-1), np.nan)


def split_pairs(
    line: NDArray[np.intp], t: Array, values: Array, lengths: Array,
    threshold: float, floor: float, min_step: float,
) -> tuple[NDArray[np.intp], Array]:
    """Midpoints ``(line, t)`` of the neighbouring pairs to refine, shapes (S,).

    A pair is split when its readings differ by more than ``threshold`` (module doc), or
    when one of its ends is mispredicted by more than ``threshold`` by the straight line
    through its two neighbours (so a peak that falls between two equal readings is found).
    ``values`` ``(K, C)`` is NaN for blind points; ``lengths`` (L,) is each line's largest
    axis change (rad).
    """
    order = np.lexsort((t, line))
    line, t, values = line[order], t[order], values[order]
    same = line[1:] == line[:-1]
    split = same & (_relative(values[:-1], values[1:], floor) > threshold)
    inner = same[:-1] & same[1:]
    w = ((t[1:-1] - t[:-2]) / np.where(inner, t[2:] - t[:-2], 1.0))[:, None]
    predicted = values[:-2] + w * (values[2:] - values[:-2])
    bent = inner & (_relative(values[1:-1], predicted, floor) > threshold)
    split[:-1] |= bent
    split[1:] |= bent
    step = (t[1:] - t[:-1]) * lengths[line[:-1]]
    split &= same & (step > min_step)
    return line[:-1][split], 0.5 * (t[:-1][split] + t[1:][split])


def _check(name: str, value: float, lo: float) -> None:
    if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= lo):
        raise PlanError(f"{name} must be a finite number >= {lo:g}; got {value!r}")


def adaptive_plan(
    segments: ArrayLike,
    *,
    n_initial: int = 9,
    threshold: float = 0.25,
    floor: float = 0.0,
    min_step: float = 0.25 * np.pi / 180.0,
    max_rounds: int = 8,
    calibrate: bool = True,
    **options: Any,
) -> Plan:
    """Refine lines of poses where the readings change fast (see the module docstring).

    Parameters
    ----------
    segments : array_like, shape (L, 2, 4)
        Start and end pose of each line (rad), e.g. :func:`in_plane_segments`.
    n_initial : int
        Points per line in round 0 (>= 2, ends included).
    threshold : float
        Relative difference above which a pair is bisected (> 0).
    floor : float
        Smallest denominator (1/sr), so that noise around f = 0 is not chased.
    min_step : float
        Pairs closer than this (rad, largest axis change) are not split further.
    max_rounds : int
        Refinement rounds after round 0.
    options
        ``blind_reason``, ``order``, ``start`` as for :func:`~gonio.plans.core.measure_poses`.
    """
    segs = _segments(segments)
    if not isinstance(n_initial, int) or n_initial < 2:
        raise PlanError(f"n_initial must be an integer >= 2; got {n_initial!r}")
    if not isinstance(max_rounds, int) or max_rounds < 0:
        raise PlanError(f"max_rounds must be an integer >= 0; got {max_rounds!r}")
    _check("threshold", threshold, 1e-12)
    _check("floor", floor, 0.0)
    _check("min_step", min_step, 0.0)
    ctx = make_context(options.pop("blind_reason", None), options.pop("order", None), options.pop("start", None))
    if options:
        raise PlanError(f"unknown options {sorted(options)}; allowed blind_reason, order, start")
    if calibrate:
        yield Calibrate()
    lengths = np.max(np.abs(segs[:, 1] - segs[:, 0]), axis=1)
    line = np.repeat(np.arange(len(segs)), n_initial)
    t = np.tile(np.linspace(0.0, 1.0, n_initial), len(segs))
    all_line, all_t, all_values, parts = [], [], [], []
    for _ in range(max_rounds + 1):
        batch = yield from measure_batch(_poses(segs, line, t), ctx)
        parts.append(batch)
        values = np.full((len(t), max(batch.values.shape[1], 1)), np.nan)
        values[batch.source] = batch.values
        all_line.append(line), all_t.append(t), all_values.append(values)
        line, t = split_pairs(np.concatenate(all_line), np.concatenate(all_t), stack_values(all_values), lengths,
                              threshold, floor, min_step)
        if len(t) == 0:
            break
    return Measured.concat(parts, np.cumsum([0] + [len(x) for x in all_t[:-1]]))


__all__ = ["adaptive_plan", "in_plane_segments", "split_pairs"]
