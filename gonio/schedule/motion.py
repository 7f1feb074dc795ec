"""Motion time of the four concurrent stages between poses: the scheduling metric.

Every axis runs a rest-to-rest trapezoidal profile (:func:`sim.instrument.motion.trapezoid_time`):

    T(D) = D/v + v/a        if D >= v²/a      (cruise speed reached)
    T(D) = 2 sqrt(D/a)      otherwise

and the axes move concurrently, so a move from pose p to pose q takes

    c(p, q) = max over axes that move of [T_a(|q_a - p_a|) + settle_a]      (0 if none moves).

This is exactly the ``ready`` time of :func:`sim.instrument.motion.plan_moves`, whose
motors reach their targets and whose backlash shows only as a load lag.  A controller that
compensates backlash by always approaching from the positive side
(``compensate_backlash=True``) overshoots a negative move by the backlash b and comes back:
T_a(D + b) + T_a(b) instead of T_a(D).  c is then **asymmetric**; the lower bounds of
:mod:`gonio.schedule` use the symmetric s(p, q) = min(c(p, q), c(q, p)) <= c(p, q), so a
bound on the s-length of a path bounds its c-length too.

References
----------
L. Biagiotti and C. Melchiorri, *Trajectory Planning for Automatic Machines and Robots*,
Springer 2008, Sec. 3.2 (trapezoidal velocity profiles).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gonio.errors import PlanError
from gonio.poses import Pose, as_poses
from sim.instrument.config import AXES, InstrumentConfig
from sim.instrument.motion import trapezoid_time
from sim.numerics import JIT, njit

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class MotionModel:
    """Per-axis figures (pose order θi, φi, θo, φo) of the scheduling metric.

    Parameters
    ----------
    speed : array_like, shape (4,)
        Cruise speeds (rad/s).
    accel : array_like, shape (4,)
        Accelerations (rad/s²).
    settle : array_like, shape (4,)
        Settling time after a move of the axis (s).
    backlash : array_like, shape (4,)
        Lost motion (rad); costs time only with ``compensate_backlash``.
    compensate_backlash : bool
        Approach every target from the positive side (see the module docstring).
    home : Pose
        Where the stages are after homing: the default start of a schedule.
    """

    speed: Array
    accel: Array
    settle: Array
    backlash: Array
    compensate_backlash: bool = False
    home: Pose = Pose(0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name, lo in (("speed", 0.0), ("accel", 0.0), ("settle", -1.0), ("backlash", -1.0)):
            arr = np.ascontiguousarray(np.asarray(getattr(self, name), dtype=np.float64))
            if arr.shape != (4,) or not np.all(np.isfinite(arr)) or np.any(arr <= lo) or (lo < 0 and np.any(arr < 0)):
                bound = "> 0" if lo == 0.0 else ">= 0"
                raise PlanError(f"MotionModel.{name} must be 4 finite values {bound} (one per axis); got {arr}")
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "home", Pose.of(self.home))

    @classmethod
    def from_config(cls, config: InstrumentConfig | None = None, compensate_backlash: bool = False) -> "MotionModel":
        """The model of an instrument's four :class:`~sim.instrument.config.StageConfig`."""
        cfg = config if config is not None else InstrumentConfig()
        stages = [cfg.stage(a) for a in AXES]

        def pick(name: str) -> list[float]:
            return [getattr(s, name) for s in stages]

        return cls(pick("max_speed"), pick("acceleration"), pick("settle_time"), pick("backlash"),
                   compensate_backlash, Pose.of(pick("home_position")))

    @property
    def params(self) -> tuple[Array, Array, Array, Array, bool]:
        """(speed, accel, settle, backlash, compensate) as the kernels take them."""
        return self.speed, self.accel, self.settle, self.backlash, bool(self.compensate_backlash)

    def move_times(self, src: ArrayLike, dst: ArrayLike) -> Array:
        """c(src, dst) (s) for pose arrays ``(N, 4)`` each: ``-> (N,)``."""
        a, b = as_poses(src, "src"), as_poses(dst, "dst")
        if a.shape != b.shape:
            raise PlanError(f"src and dst must have the same shape; got {a.shape} and {b.shape}")
        return pair_times(a, b, *self.params)

    def path_time(self, poses: ArrayLike, start: Pose | None = None) -> float:
        """Total motion time (s) of visiting ``poses`` ``(N, 4)`` in order from ``start``.

        ``start`` defaults to :attr:`home`.
        """
        p = as_poses(poses)
        first = np.asarray(self.home if start is None else start, dtype=np.float64).reshape(1, 4)
        seq = np.concatenate([first, p])
        return float(pair_times(seq[:-1], seq[1:], *self.params).sum())


@njit(**JIT)
def move_time(p, i, q, j, speed, accel, settle, backlash, comp) -> float:
    """c(p[i], q[j]) (s) between rows of pose arrays ``(·, 4)`` (see the module docstring)."""
    t = 0.0
    for a in range(4):
        delta = q[j, a] - p[i, a]
        if delta != 0.0:
            if comp and delta < 0.0:
                ta = trapezoid_time(-delta + backlash[a], speed[a], accel[a])
                ta += trapezoid_time(backlash[a], speed[a], accel[a])
            else:
                ta = trapezoid_time(abs(delta), speed[a], accel[a])
            t = max(t, ta + settle[a])
    return t


@njit(**JIT)
def sym_time(p, i, j, speed, accel, settle, backlash, comp) -> float:
    """s(p[i], p[j]) = min(c(p[i], p[j]), c(p[j], p[i])) (s): the symmetric part."""
    t = move_time(p, i, p, j, speed, accel, settle, backlash, comp)
    if comp:
        t = min(t, move_time(p, j, p, i, speed, accel, settle, backlash, comp))
    return t


@njit(**JIT)
def pair_times(src, dst, speed, accel, settle, backlash, comp):
    """c(src[k], dst[k]) (s) for pose arrays ``(N, 4)``: ``-> (N,)``."""
    out = np.empty(src.shape[0])
    for k in range(src.shape[0]):
        out[k] = move_time(src, k, dst, k, speed, accel, settle, backlash, comp)
    return out


__all__ = ["MotionModel", "move_time", "sym_time", "pair_times"]
