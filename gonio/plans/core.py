"""The measuring core every plan is built from: blind-pose screening, ordering and batching.

A plan is a generator of :mod:`gonio.messages`; its building block is :func:`measure_batch`,
used as ``measured = yield from measure_batch(poses, ctx)``.  A batch yields ``Blind`` for
every pose the instrument cannot take, then ``Move``/``Measure`` for the others in the order
chosen by ``ctx.order`` (e.g. a :class:`gonio.schedule.Scheduler`, starting from the last
pose of the previous batch), then a ``Checkpoint``; it returns the poses and the readings
the runner sent back, which is how adaptive plans see what they measured.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Generator, Iterable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gonio.errors import PlanError
from gonio.messages import Blind, Calibrate, Checkpoint, Measure, Message, Move, reading_value
from gonio.poses import Pose, as_poses

#: ``blind_reason(poses (N, 4)) -> (N,)`` strings, "" where the pose is reachable.
BlindReason = Callable[[NDArray[np.float64]], ArrayLike]
#: ``order(poses (N, 4), start: Pose | None) -> (N,)`` permutation: the measuring order.
Order = Callable[[NDArray[np.float64], "Pose | None"], ArrayLike]
Plan = Generator[Message, Any, "Measured"]


def instrument_blind_reason(poses: NDArray[np.float64]) -> NDArray[np.str_]:
    """:func:`sim.instrument.blind_reason` with the default instrument configuration.

    Bind another configuration with ``functools.partial(blind_reason, config=cfg)``.
    """
    from sim.instrument import blind_reason

    return blind_reason(poses)


def never_blind(poses: NDArray[np.float64]) -> NDArray[np.str_]:
    """Every pose reachable (for tests and for instruments without blind zones)."""
    return np.full(len(poses), "", dtype=np.str_)


@dataclass(frozen=True)
class Measured:
    """What a plan or batch measured, in measuring order.

    Attributes
    ----------
    poses : ndarray, shape (M, 4)
        Measured poses (rad).
    values : ndarray, shape (M, C)
        Readings (1/sr) the runner sent back.
    source : ndarray of int, shape (M,)
        Row of each measured pose in the pose list given to the batch (or plan).
    """

    poses: NDArray[np.float64]
    values: NDArray[np.float64]
    source: NDArray[np.intp]

    @staticmethod
    def concat(parts: Iterable["Measured"], offsets: Iterable[int]) -> "Measured":
        """Join batches; ``offsets`` shift each batch's ``source`` to the whole list's rows."""
        parts, offsets = list(parts), list(offsets)
        keep = [k for k, p in enumerate(parts) if len(p.poses)]
        if not keep:
            return Measured(np.zeros((0, 4)), np.zeros((0, 0)), np.zeros(0, dtype=np.intp))
        return Measured(
            np.concatenate([parts[k].poses for k in keep]),
            stack_values([parts[k].values for k in keep]),
            np.concatenate([parts[k].source + offsets[k] for k in keep]),
        )


@dataclass
class Context:
    """Mutable state of one run of a plan (created by the plan, never shared between runs).

    Attributes
    ----------
    blind_reason : callable
        See :data:`BlindReason`; default :func:`instrument_blind_reason`.
    order : callable or None
        See :data:`Order`; None measures in plan order.
    start : Pose or None
        Where the stages are: the last measured pose (the schedule's start).
    measured, batch : int
        Measurements and batches yielded so far.
    """

    blind_reason: BlindReason = instrument_blind_reason
    order: Order | None = None
    start: Pose | None = None
    measured: int = 0
    batch: int = 0
    blind: list[Blind] = field(default_factory=list)


def _reasons(ctx: Context, poses: NDArray[np.float64]) -> NDArray[np.str_]:
    reasons = np.asarray(ctx.blind_reason(poses)).astype(np.str_).reshape(-1)
    if reasons.shape != (len(poses),):
        raise PlanError(f"blind_reason must return one string per pose ({len(poses)}); got shape {reasons.shape}")
    return reasons


def _order(ctx: Context, poses: NDArray[np.float64]) -> NDArray[np.intp]:
    if ctx.order is None or len(poses) < 2:
        return np.arange(len(poses))
    idx = np.asarray(ctx.order(poses, ctx.start), dtype=np.intp).reshape(-1)
    if idx.shape != (len(poses),) or not np.array_equal(np.sort(idx), np.arange(len(poses))):
        raise PlanError(f"order must return a permutation of range({len(poses)})")
    return idx


def measure_batch(poses: ArrayLike, ctx: Context) -> Plan:
    """Measure one batch of poses ``(N, 4)``; returns the :class:`Measured` readings.

    Yields ``Blind`` (in plan order) for unreachable poses, then ``Move`` + ``Measure`` per
    reachable pose in ``ctx.order``'s order, then ``Checkpoint``.
    """
    p = as_poses(poses)
    reasons = _reasons(ctx, p)
    for k in np.flatnonzero(reasons != ""):
        msg = Blind(Pose.of(p[k]), str(reasons[k]))
        ctx.blind.append(msg)
        yield msg
    source = np.flatnonzero(reasons == "")
    source = source[_order(ctx, p[source])]
    ok = p[source]
    values = []
    for row in ok:
        pose = Pose.of(row)
        yield Move(pose)
        reading = yield Measure(pose, ctx.measured)
        values.append(reading_value(reading, ctx.measured))
        ctx.measured += 1
        ctx.start = pose
    yield Checkpoint(ctx.batch, ctx.measured)
    ctx.batch += 1
    return Measured(ok, stack_values(values), source)


def stack_values(values: list[NDArray[np.float64]]) -> NDArray[np.float64]:
    """Stack readings ``(C_k,)`` or blocks ``(K, C_k)`` into ``(K, C)``, NaN-padding narrower
    ones (a dry-run ``[nan]`` next to real C-channel readings)."""
    blocks = [np.atleast_2d(v) for v in values if np.size(v)]
    if not blocks:
        return np.zeros((0, 0))
    width = max(b.shape[1] for b in blocks)
    return np.concatenate([np.pad(b, ((0, 0), (0, width - b.shape[1])), constant_values=np.nan) for b in blocks])


def measure_poses(
    poses: ArrayLike,
    *,
    blind_reason: BlindReason | None = None,
    order: Order | None = None,
    start: Pose | None = None,
    batch_size: int | None = None,
    calibrate: bool = True,
) -> Plan:
    """The generic plan: measure ``poses`` ``(N, 4)`` (radians) in batches.

    Parameters
    ----------
    poses : array_like, shape (N, 4) or (..., 4)
        Planned poses (θi, φi, θo, φo), rad.
    blind_reason : callable, optional
        ``(N, 4) -> (N,)`` reasons ("" = reachable); default the instrument's
        (:func:`instrument_blind_reason`).
    order : callable, optional
        Measuring order per batch (e.g. ``gonio.schedule.Scheduler(...)``); default plan order.
    start : Pose, optional
        Where the stages are when the plan starts (the first batch's schedule start).
    batch_size : int, optional
        Poses per batch (a ``Checkpoint`` after each); default one batch.
    calibrate : bool
        Yield ``Calibrate()`` first.

    Returns
    -------
    Measured
        (as the generator's return value) the measured poses and readings.
    """
    ctx = make_context(blind_reason, order, start)
    if calibrate:
        yield Calibrate()
    p = as_poses(poses)
    parts, offsets = [], []
    for offset, chunk in split_batches(p, batch_size):
        parts.append((yield from measure_batch(chunk, ctx)))
        offsets.append(offset)
    return Measured.concat(parts, offsets)


def make_context(blind_reason: BlindReason | None, order: Order | None, start: Pose | None) -> Context:
    """A fresh :class:`Context` (the defaults filled in)."""
    return Context(blind_reason=blind_reason or instrument_blind_reason, order=order, start=start)


def split_batches(poses: NDArray[np.float64], batch_size: int | None) -> list[tuple[int, NDArray[np.float64]]]:
    """Consecutive ``(offset, chunk)`` pairs of ``batch_size`` poses (one chunk when None)."""
    if batch_size is None:
        return [(0, poses)]
    if not isinstance(batch_size, (int, np.integer)) or isinstance(batch_size, bool) or batch_size < 1:
        raise PlanError(f"batch_size must be an integer >= 1 or None; got {batch_size!r}")
    return [(k, poses[k:k + batch_size]) for k in range(0, max(len(poses), 1), batch_size)]


def run_offline(plan: Plan, measure: Callable[[Pose], ArrayLike]) -> tuple[list[Message], Measured]:
    """Drive ``plan`` without hardware: ``measure(pose)`` answers every :class:`Measure`.

    Returns the messages in the order yielded and the plan's return value.  This is the
    loop a runner implements (with the instrument in place of ``measure``).
    """
    messages: list[Message] = []
    reply: Any = None
    try:
        while True:
            msg = plan.send(reply)
            messages.append(msg)
            reply = measure(msg.pose) if isinstance(msg, Measure) else None
    except StopIteration as stop:
        return messages, stop.value


__all__ = [
    "BlindReason", "Order", "Plan", "Measured", "Context", "measure_batch", "measure_poses", "make_context",
    "split_batches", "stack_values", "run_offline", "instrument_blind_reason", "never_blind",
]
