"""Scene-driven plans: measure only the cells of pose space a scene queries.

Each hemisphere is cut into a ring grid (:class:`RingGrid`) of spacing Δθ <= τ: ring k has
its centre at θ_k = k Δθ (ring 0 is the polar cap) and n_k = ceil(2π sin θ_k⁺ / Δθ) cells
centred at φ = j 2π / n_k, where θ_k⁺ = min(θ_k + Δθ/2, π/2) is the ring's outer edge.  A
direction (θ, φ) of the cell is reached from the centre by a meridian step of at most Δθ/2
and a parallel step of at most sin θ_k⁺ · π / n_k <= Δθ/2, so the centre is within Δθ <= τ.
A pose cell is a pair of such cells (light, detector); with isotropy the queries are first
rotated to φi = 0 (and swapped with reciprocity, :func:`~gonio.plans.symmetry.canonical_poses`),
so the light's cell is always a φ = 0 cell.  The plan measures the centres of the occupied
pose cells, a small fraction of the full grid of the same resolution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray

from gonio.errors import PlanError
from gonio.plans.core import Plan, measure_poses
from gonio.plans.symmetry import canonical_poses
from gonio.poses import HALF_PI, TWO_PI
import gonio.scene as scenes  # a module import: gonio.scene imports gonio.plans.symmetry

Array = NDArray[np.float64]


@dataclass(frozen=True)
class RingGrid:
    """Ring grid of the upper hemisphere with spacing Δθ <= ``tolerance`` (rad)."""

    tolerance: float

    def __post_init__(self) -> None:
        if not 0.0 < self.tolerance <= 0.5:
            raise PlanError(f"tolerance must lie in (0, 0.5] rad; got {self.tolerance!r}")

    @property
    def rings(self) -> int:
        """Number of rings K + 1, with K = ceil(π / (2τ) - 1/2)."""
        return math.ceil(HALF_PI / self.tolerance - 0.5) + 1

    @property
    def step(self) -> float:
        """Δθ = (π/2) / (K + 1/2): the last ring's outer edge is the horizon (rad)."""
        return HALF_PI / (self.rings - 0.5)

    def counts(self) -> NDArray[np.int64]:
        """Cells per ring, shape (K + 1,)."""
        k = np.arange(self.rings)
        outer = np.minimum((k + 0.5) * self.step, HALF_PI)
        n = np.ceil(TWO_PI * np.sin(outer) / self.step).astype(np.int64)
        n[0] = 1
        return n

    def cells(self, theta: Array, phi: Array) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """(ring, cell) of directions ``(...)`` with θ in [0, π/2] (rad)."""
        ring = np.clip(np.rint(theta / self.step), 0, self.rings - 1).astype(np.int64)
        n = self.counts()[ring]
        return ring, np.mod(np.rint(phi * n / TWO_PI), n).astype(np.int64)

    def centres(self, ring: NDArray[np.int64], cell: NDArray[np.int64]) -> tuple[Array, Array]:
        """θ, φ (rad) of cell centres."""
        return ring * self.step, cell * (TWO_PI / self.counts()[ring])


@dataclass(frozen=True)
class Coverage:
    """The poses a scene needs and how they answer its queries.

    Attributes
    ----------
    queries : ndarray, shape (Q, 4)
        The scene's queries, canonical under the scene's symmetry (rad).
    poses : ndarray, shape (M, 4)
        Poses to measure: the occupied cell centres (rad).
    answer : ndarray of int, shape (Q,)
        Row of ``poses`` that answers each query.
    full_count : int
        Poses of the full grid of the same resolution (φi = 0 only when isotropic).
    tolerance : float
        τ (rad).
    """

    queries: Array
    poses: Array
    answer: NDArray[np.intp]
    full_count: int
    tolerance: float

    @property
    def fraction(self) -> float:
        """Measured poses over the full grid's."""
        return len(self.poses) / self.full_count


def cover(scene: "scenes.Scene", tolerance: float | None = None) -> Coverage:
    """The :class:`Coverage` of a scene's queries at ``tolerance`` (rad; default the scene's)."""
    grid = RingGrid(scene.tolerance if tolerance is None else tolerance)
    q = canonical_poses(scenes.queries(scene), scene.symmetry) if len(scene.points) else np.zeros((0, 4))
    ri, ci = grid.cells(q[:, 0], q[:, 1])
    ro, co = grid.cells(q[:, 2], q[:, 3])
    keys = np.stack([ri, ci, ro, co], axis=1)
    uniq, answer = np.unique(keys, axis=0, return_inverse=True)
    ti, pi_ = grid.centres(uniq[:, 0], uniq[:, 1])
    to, po = grid.centres(uniq[:, 2], uniq[:, 3])
    per_hemisphere = int(grid.counts().sum())
    full = (grid.rings if scene.symmetry.isotropic else per_hemisphere) * per_hemisphere
    return Coverage(q, np.stack([ti, pi_, to, po], axis=1), answer.reshape(-1), full, grid.tolerance)


def scene_plan(scene: "scenes.Scene | Mapping[str, Any]", *, tolerance: float | None = None, **options: Any) -> Plan:
    """Measure the poses a scene needs (:func:`cover`); ``scene`` may be its TOML table."""
    parsed = scene if isinstance(scene, scenes.Scene) else scenes.parse_scene(scene)
    return (yield from measure_poses(cover(parsed, tolerance).poses, **options))


__all__ = ["RingGrid", "Coverage", "cover", "scene_plan"]
