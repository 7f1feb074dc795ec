"""Motion scheduling: order a plan's poses to minimise the instrument's motion time.

The metric is the stages' own (:mod:`gonio.schedule.motion`: concurrent axes, trapezoidal profiles,
settling, optional backlash compensation).  Orders offered:

* :func:`plan_order` - as planned (the baseline every campaign would get unscheduled);
* :func:`serpentine` - boustrophedon over binned axes, outer axis θi (the usual manual order);
* :func:`optimize` - nearest neighbour, then 2-opt + Or-opt over k-nearest-neighbour
  candidate lists (:mod:`gonio.schedule.tour`) until a local optimum or the wall-time budget.

:func:`lower_bound` is the weight of the minimum spanning tree of the start and the poses
under s = min(c(p, q), c(q, p)): every path from the start through all poses is a spanning
tree, so its s-length is at least the tree's weight, and its time (c-length) is at least
its s-length because c >= s edge by edge.  The bound therefore holds for the asymmetric
backlash-compensated metric too.  :class:`Scheduler` is the ``order`` callable plans take;
adaptive plans call it once per batch, starting from the last measured pose.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gonio.schedule import tour
from gonio.errors import PlanError
from gonio.schedule.motion import MotionModel
from gonio.poses import Pose, as_poses

Array = NDArray[np.float64]
Index = NDArray[np.intp]


def _with_start(poses: ArrayLike, model: MotionModel, start: Pose | None) -> Array:
    first = np.asarray(model.home if start is None else start, dtype=np.float64).reshape(1, 4)
    return np.ascontiguousarray(np.concatenate([first, as_poses(poses)]))


def sweep_axis(P: Array, model: MotionModel) -> int:
    """The axis whose span takes longest to cross: the kernels' pruning axis."""
    return int(np.argmax((P.max(axis=0) - P.min(axis=0)) / model.speed))


def plan_order(poses: ArrayLike) -> Index:
    """The identity permutation, shape (N,)."""
    return np.arange(len(as_poses(poses)))


def _bins(x: Array, max_bins: int) -> NDArray[np.int64]:
    """Bin index of each value: its rank among the unique values if there are at most
    max(``max_bins``, sqrt N) of them (a grid axis), else one of ``max_bins`` equal-width bins."""
    values, inverse = np.unique(np.round(x, 9), return_inverse=True)
    if len(values) <= max(max_bins, int(np.sqrt(len(x)))):
        return inverse.reshape(-1)
    lo, hi = x.min(), x.max()
    return np.minimum(((x - lo) / (hi - lo) * max_bins).astype(np.int64), max_bins - 1)


def serpentine(poses: ArrayLike, bins: int | None = None) -> Index:
    """Boustrophedon order: θi outermost, then φi, θo (each binned), φo swept back and forth.

    Each level reverses direction whenever the enclosing levels advance, so consecutive
    rows join end to end.  ``bins`` per binned axis defaults to round(N^(1/4)); an axis
    with at most max(bins, sqrt N) distinct values (a grid axis) keeps them.  Returns the permutation (N,).
    """
    p = as_poses(poses)
    if len(p) < 2:
        return np.arange(len(p))
    b = max(1, round(len(p) ** 0.25)) if bins is None else bins
    if not isinstance(b, (int, np.integer)) or b < 1:
        raise PlanError(f"bins must be an integer >= 1; got {bins!r}")
    row = np.zeros(len(p), dtype=np.int64)
    for axis in range(3):
        k = _bins(p[:, axis], int(b))
        size = int(k.max()) + 1
        k = np.where(row % 2 == 0, k, size - 1 - k)
        row = row * size + k
    inner = np.where(row % 2 == 0, p[:, 3], -p[:, 3])
    return np.lexsort((inner, row))


def optimize(
    poses: ArrayLike, model: MotionModel | None = None, start: Pose | None = None,
    budget_s: float | None = 5.0, k: int = 10,
) -> tuple[Index, int]:
    """Nearest neighbour + 2-opt/Or-opt order from ``start`` (default the home pose).

    Parameters
    ----------
    poses : array_like, shape (N, 4)
    model : MotionModel, optional
        Default :meth:`MotionModel.from_config` of the default instrument.
    budget_s : float or None
        Wall-time budget of the local search (s); it stops earlier at a local optimum.
        None runs to the local optimum: the order is then a deterministic function of the
        poses and the start (what an exact replay on resume needs; with a budget the
        order can depend on the machine's speed when the budget cuts the search).
    k : int
        Candidate neighbours per pose.

    Returns
    -------
    order : ndarray of int, shape (N,)
    moves : int
        Improving moves made.
    """
    m = model or MotionModel.from_config()
    P = _with_start(poses, m, start)
    n = len(P)
    if n <= 2:
        return np.arange(n - 1), 0
    if (budget_s is not None and not budget_s >= 0.0) or not isinstance(k, int) or k < 1:
        raise PlanError(f"budget_s must be None or >= 0 s and k an integer >= 1; got {budget_s!r}, {k!r}")
    axis = sweep_axis(P, m)
    neigh = candidates(P, m, min(k, n - 1))
    path = tour.nearest_neighbour(P, neigh, axis, *m.params)
    pos = np.empty_like(path)
    pos[path] = np.arange(n)
    queue, inq, state = path.copy(), np.ones(n, dtype=np.bool_), np.array([0, n], dtype=np.int64)
    moves, deadline = 0, time.perf_counter() + (np.inf if budget_s is None else budget_s)
    while state[1] > 0 and time.perf_counter() < deadline:
        _, done = tour.improve(P, neigh, path, pos, queue, inq, state, *m.params, 2000)
        moves += int(done)
    return path[1:] - 1, moves


#: Above this many poses the candidate lists come from a KD-tree instead of the exact sweep.
EXACT_NEIGHBOURS_MAX = 20_000


def candidates(P: Array, model: MotionModel, k: int) -> NDArray[np.int64]:
    """Candidate neighbour lists ``(n, k)`` for the local search, nearest first under s.

    Exact (:func:`gonio.schedule.tour.neighbours`) up to :data:`EXACT_NEIGHBOURS_MAX` rows; beyond,
    the 2k nearest in the Chebyshev distance of the coordinates divided by the axis speeds
    (a KD-tree; the same order as s when all axes have equal figures), re-ranked by s.
    """
    if len(P) <= EXACT_NEIGHBOURS_MAX:
        return tour.neighbours(P, k, sweep_axis(P, model), *model.params)
    from scipy.spatial import cKDTree

    scaled = P / model.speed
    _, near = cKDTree(scaled).query(scaled, k=min(2 * k + 1, len(P)), p=np.inf)
    return tour.rerank(P, np.ascontiguousarray(near, dtype=np.int64), k, *model.params)


def lower_bound(poses: ArrayLike, model: MotionModel | None = None, start: Pose | None = None) -> float:
    """Minimum-spanning-tree bound (s) on the motion time of any order (module docstring)."""
    m = model or MotionModel.from_config()
    P = _with_start(poses, m, start)
    weight, _ = tour.mst_weight(P, sweep_axis(P, m), *m.params)
    return float(weight)


@dataclass(frozen=True)
class Schedule:
    """An order and what it costs.

    Attributes
    ----------
    order : ndarray of int, shape (N,)
    time_s : float
        Motion time of the order (s, the true directed metric).
    plan_order_s, serpentine_s : float
        The same for the two baselines (s).
    lower_bound_s : float
        :func:`lower_bound` (s).
    wall_s : float
        Wall time the optimization took (s).
    moves : int
        Improving local-search moves.
    """

    order: Index
    time_s: float
    plan_order_s: float
    serpentine_s: float
    lower_bound_s: float
    wall_s: float
    moves: int

    @property
    def gap(self) -> float:
        """time / bound - 1: how far the order can be from optimal at most."""
        return self.time_s / self.lower_bound_s - 1.0 if self.lower_bound_s > 0 else 0.0

    def summary(self) -> str:
        """One line per figure, times in seconds."""
        return "\n".join([
            f"plan order      {self.plan_order_s:12.1f} s",
            f"serpentine      {self.serpentine_s:12.1f} s",
            f"scheduled       {self.time_s:12.1f} s   ({self.moves} moves, {self.wall_s:.2f} s wall)",
            f"lower bound     {self.lower_bound_s:12.1f} s   (MST; scheduled is within {100 * self.gap:.1f} %)",
        ])


def schedule(
    poses: ArrayLike, model: MotionModel | None = None, start: Pose | None = None,
    budget_s: float | None = 5.0, k: int = 10, bound: bool = True,
) -> Schedule:
    """Optimize the order of ``poses`` and report it against the baselines and the bound."""
    m = model or MotionModel.from_config()
    p = as_poses(poses)
    t0 = time.perf_counter()
    order, moves = optimize(p, m, start, budget_s, k)
    wall = time.perf_counter() - t0
    return Schedule(
        order, m.path_time(p[order], start), m.path_time(p, start), m.path_time(p[serpentine(p)], start),
        lower_bound(p, m, start) if bound else float("nan"), wall, moves,
    )


@dataclass(frozen=True)
class Scheduler:
    """The ``order`` callable of plans: ``Scheduler(model)(poses, start) -> permutation``.

    ``budget_s`` and ``k`` as for :func:`optimize` (``budget_s=None``: deterministic).
    """

    model: MotionModel | None = None
    budget_s: float | None = 2.0
    k: int = 10

    def __call__(self, poses: Array, start: Pose | None = None) -> Index:
        """The measuring order (N,) of ``poses`` ``(N, 4)`` from ``start`` (default home)."""
        return optimize(poses, self.model, start, self.budget_s, self.k)[0]


__all__ = ["plan_order", "serpentine", "candidates", "optimize", "lower_bound", "schedule", "Schedule", "Scheduler"]
