"""Scene-driven plans: measure exactly the table nodes a scene's queries interpolate from.

A scene (:mod:`gonio.scene`) asks a BRDF for a finite set of (wi, wo) pairs.  The answer
will come from a table (:class:`tables.Table`, multilinear in grid coordinates), so what a
scene needs is not "a reading near each query" but the 2^D corner nodes of the cell each
query falls in, in the table's own layout (:func:`tables.support.corner_cells`).  The plan
measures those nodes and nothing else; the table gridded from the readings
(:func:`gonio.campaign.plan.grid_readings`, aligned: a reading fills its own node only) is
valid at exactly those nodes, masked elsewhere, and :func:`tables.support.support` reports
a query elsewhere as unsupported.

Layout (:func:`scene_layout`): the half/difference layout the scene's declared symmetries
allow (:func:`tables.param.layout_for`: ``halfdiff3`` for isotropic and reciprocal,
``halfdiff3u`` for isotropic only, ``halfdiff4`` otherwise), at a resolution taken from the
tolerance τ (:func:`resolution`): every axis has a physical node spacing <= τ, the
square-root-warped θh included (dθh/du = π u <= π, so n_θh = ceil(π/τ)).  ``shape`` fixes
the cell counts instead.

Nodes below the horizon are never measured (the table masks them); nodes the instrument
cannot reach come out of the plan as ``Blind`` and stay masked too.  A scene whose own
pairs the instrument cannot take at all is refused by :func:`scene_problems`, which
``gonio run --check`` reports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from gonio.plans.core import BlindReason, Plan, instrument_blind_reason, measure_poses
from gonio.plans.symmetry import canonical_poses
from gonio.poses import HALF_PI, TWO_PI, directions, from_directions
from tables.param import Parameterization, halfdiff3, halfdiff3u, halfdiff4
from tables.support import corner_cells
import gonio.scene as scenes  # a module import: gonio.scene imports gonio.plans.symmetry

Array = NDArray[np.float64]


def resolution(tolerance: float, kind: str) -> list[int]:
    """Cell counts of layout ``kind`` whose physical node spacing is <= ``tolerance`` (rad).

    Parameters
    ----------
    tolerance : float
        τ in (0, 0.5] rad.
    kind : {"halfdiff3", "halfdiff3u", "halfdiff4"}

    Returns
    -------
    list of int
        The shape, in the layout's axis order.
    """
    if not 0.0 < tolerance <= 0.5:
        raise ValueError(f"tolerance must lie in (0, 0.5] rad; got {tolerance!r}")
    n_h, n_d = math.ceil(math.pi / tolerance), math.ceil(HALF_PI / tolerance)
    n_pi, n_2pi = math.ceil(math.pi / tolerance), math.ceil(TWO_PI / tolerance)
    shapes = {"halfdiff3": [n_h, n_d, n_pi], "halfdiff3u": [n_h, n_d, n_2pi], "halfdiff4": [n_h, n_2pi, n_d, n_2pi]}
    return shapes[kind]


def scene_layout(scene: "scenes.Scene", shape: Sequence[int] | None = None) -> Parameterization:
    """The table layout of a scene plan: symmetry picks the kind, τ (or ``shape``) the size."""
    sym = scene.symmetry
    kind = ("halfdiff3" if sym.reciprocal else "halfdiff3u") if sym.isotropic else "halfdiff4"
    builders = {"halfdiff3": halfdiff3, "halfdiff3u": halfdiff3u, "halfdiff4": halfdiff4}
    size = list(shape) if shape else resolution(scene.tolerance, kind)
    if len(size) != (4 if kind == "halfdiff4" else 3):
        raise ValueError(f"{kind} has {4 if kind == 'halfdiff4' else 3} axes; got shape {size}")
    return builders[kind](*size)


@dataclass(frozen=True)
class Coverage:
    """The nodes a scene's queries interpolate from, and the poses that measure them.

    Attributes
    ----------
    queries : ndarray, shape (Q, 4)
        The scene's queries, canonical under the scene's symmetry (rad).
    param : Parameterization
        The table layout (:func:`scene_layout`).
    cells : ndarray of int64, shape (M,)
        Flat indices (C order, ``param.shape``) of the nodes to measure: every corner of
        every query's cell that lies above the horizon.
    poses : ndarray, shape (M, 4)
        The pose of each node (rad), canonical under the scene's symmetry.
    corners : ndarray of intp, shape (Q, 2^D)
        Row of ``poses`` of each query's corner; -1 for a corner below the horizon.
    full_count : int
        Nodes of the layout above the horizon: what a full table of the same layout measures.
    """

    queries: Array
    param: Parameterization
    cells: NDArray[np.int64]
    poses: Array
    corners: NDArray[np.intp]
    full_count: int

    @property
    def fraction(self) -> float:
        """Measured nodes over the full layout's."""
        return len(self.poses) / self.full_count


def _node_directions(param: Parameterization, cells: NDArray[np.int64]) -> tuple[Array, Array]:
    coords = param.node_coords().reshape(-1, param.ndim)[cells]
    return param.directions(coords)


def cover(scene: "scenes.Scene", shape: Sequence[int] | None = None) -> Coverage:
    """The :class:`Coverage` of a scene's queries in :func:`scene_layout` ``(scene, shape)``."""
    param = scene_layout(scene, shape)
    raw = scenes.queries(scene) if len(scene.points) else np.zeros((0, 4))
    wi, wo = directions(raw)
    corner = corner_cells(param, param.coords(wi, wo)) if len(raw) else np.zeros((0, 1 << param.ndim), np.int64)
    cells, inverse = np.unique(corner.reshape(-1), return_inverse=True)
    node_wi, node_wo = _node_directions(param, cells)
    up = (node_wi[:, 2] > 0.0) & (node_wo[:, 2] > 0.0)
    row = np.where(up, np.cumsum(up) - 1, -1)
    all_wi, all_wo = param.directions(param.node_coords().reshape(-1, param.ndim))
    full = int(np.count_nonzero((all_wi[:, 2] > 0.0) & (all_wo[:, 2] > 0.0)))
    poses = canonical_poses(from_directions(node_wi[up], node_wo[up]), scene.symmetry)
    return Coverage(canonical_poses(raw, scene.symmetry), param, cells[up], poses,
                    row[inverse].reshape(corner.shape), full)


def _parsed(scene: "scenes.Scene | Mapping[str, Any]") -> "scenes.Scene":
    return scene if isinstance(scene, scenes.Scene) else scenes.parse_scene(scene)


def scene_problems(scene: "scenes.Scene | Mapping[str, Any]", blind_reason: BlindReason | None = None,
                   where: str = "scene") -> list[str]:
    """Why a scene plan could not answer its scene at all ([] when it can).

    A scene with no query (no visible point lit), or whose every query is a pose the
    instrument cannot take (``blind_reason``, default the instrument's): its table would
    hold only neighbours' values at its own pairs, never a measurement there.
    """
    parsed = _parsed(scene)
    q = scenes.queries(parsed) if len(parsed.points) else np.zeros((0, 4))
    if not len(q):
        return [f"{where}: no shading point is both seen by the camera and lit by a light; "
                f"the scene asks the BRDF for nothing"]
    reasons = np.asarray((blind_reason or instrument_blind_reason)(q)).astype(str)
    if np.all(reasons != ""):
        kinds, counts = np.unique(reasons, return_counts=True)
        why = ", ".join(f"{k} {c}" for k, c in zip(kinds, counts))
        return [f"{where}: the instrument's blind spots hide every one of the scene's {len(q)} (wi, wo) "
                f"pairs ({why}); no reading could answer the scene (move the camera or the lights "
                f"apart: see sim.instrument.blind_reason)"]
    return []


def scene_plan(scene: "scenes.Scene | Mapping[str, Any]", *, shape: Sequence[int] | None = None,
               **options: Any) -> Plan:
    """Measure the nodes a scene's queries interpolate from (:func:`cover`); ``scene`` may be
    its TOML table; other keyword arguments go to :func:`gonio.plans.core.measure_poses`."""
    return (yield from measure_poses(cover(_parsed(scene), shape).poses, **options))


__all__ = ["Coverage", "cover", "resolution", "scene_layout", "scene_plan", "scene_problems"]
