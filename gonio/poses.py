"""Instrument poses: the four stage angles (θi, φi, θo, φo) of the gonio-reflectometer.

A pose is the light source's polar angle and azimuth followed by the detector's, in radians,
in the instrument frame (z the sample normal, x the anisotropy axis): ``wi`` points toward
the light and ``wo`` toward the detector (``shared/DESIGN.md``).  Arrays of poses are plain
float64 arrays of shape ``(..., 4)``; a single pose carried by a message is a :class:`Pose`
(a named tuple, hence hashable and comparable, so ``list(plan) == expected`` works).

The stages take θ in [0, π/2] and φ in [0, 2π] (soft limits, no wrap-around: the φ stages
have a cable wrap), so every pose a plan yields has φ folded into [0, 2π).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gonio.errors import PlanError
from sim.geometry import cartesian_to_spherical, spherical_to_cartesian

Array = NDArray[np.float64]
TWO_PI = 2.0 * math.pi
HALF_PI = 0.5 * math.pi


class Pose(NamedTuple):
    """One pose: light (θi, φi) and detector (θo, φo) stage angles in radians."""

    theta_i: float
    phi_i: float
    theta_o: float
    phi_o: float

    @classmethod
    def of(cls, values: ArrayLike) -> "Pose":
        """A :class:`Pose` of plain Python floats from any 4-sequence (radians)."""
        t_i, p_i, t_o, p_o = (float(v) for v in np.asarray(values, dtype=np.float64).reshape(4))
        return cls(t_i, p_i, t_o, p_o)

    @classmethod
    def from_degrees(cls, theta_i: float, phi_i: float, theta_o: float, phi_o: float) -> "Pose":
        """A pose from angles in degrees."""
        return cls.of(np.radians([theta_i, phi_i, theta_o, phi_o]))

    def degrees(self) -> tuple[float, float, float, float]:
        """The four angles in degrees."""
        return tuple(math.degrees(v) for v in self)  # type: ignore[return-value]


def as_poses(poses: ArrayLike, name: str = "poses") -> Array:
    """Validate poses and return them as a float64 array of shape ``(N, 4)``.

    Raises
    ------
    PlanError
        If the last axis is not 4 long or a value is not finite.
    """
    arr = np.asarray(poses, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != 4:
        raise PlanError(f"{name} must have shape (..., 4) = (θi, φi, θo, φo) in radians; got shape {arr.shape}")
    arr = arr.reshape(-1, 4)
    bad = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
    if bad.size:
        raise PlanError(f"{name}[{bad[0]}] is not finite: {arr[bad[0]].tolist()}")
    return arr


def fold_phi(phi: ArrayLike) -> Array:
    """Azimuths folded into [0, 2π) (radians), any shape; values within 1e-12 of 2π give 0."""
    phi = np.mod(np.asarray(phi, dtype=np.float64), TWO_PI)
    return np.where(phi >= TWO_PI - 1e-12, 0.0, phi)


def directions(poses: ArrayLike) -> tuple[Array, Array]:
    """Unit vectors ``(wi, wo)``, each ``(..., 3)``, of poses ``(..., 4)``."""
    p = np.asarray(poses, dtype=np.float64)
    return spherical_to_cartesian(p[..., 0], p[..., 1]), spherical_to_cartesian(p[..., 2], p[..., 3])


def from_directions(wi: ArrayLike, wo: ArrayLike) -> Array:
    """Poses ``(..., 4)`` of direction pairs ``(..., 3)`` (φ in [0, 2π); 0 on the pole)."""
    t_i, p_i = cartesian_to_spherical(wi)
    t_o, p_o = cartesian_to_spherical(wo)
    return np.stack(np.broadcast_arrays(t_i, p_i, t_o, p_o), axis=-1)


def pose_keys(poses: ArrayLike, resolution: float = 1e-9) -> NDArray[np.int64]:
    """Integer keys (N, 4) that two poses share when they are the same pose: the angles in
    units of ``resolution`` (rad), φ folded into [0, 2π) and 0 on a pole (θ = 0)."""
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 4)
    key = np.rint(p / resolution).astype(np.int64)
    turn = int(round(TWO_PI / resolution))
    for t, f in ((0, 1), (2, 3)):
        key[:, f] = np.where(key[:, t] == 0, 0, key[:, f] % turn)
    return key


def unique_poses(poses: ArrayLike, resolution: float = 1e-9) -> tuple[Array, NDArray[np.intp]]:
    """The distinct poses of ``poses`` (N, 4), in order of first occurrence, and each row's one.

    Poses are the same when their angles agree to ``resolution`` (rad) after folding φ into
    [0, 2π), with φ ignored on a pole (θ = 0: one direction whatever its azimuth).

    Returns
    -------
    unique : ndarray, shape (M, 4)
    inverse : ndarray of int, shape (N,)
        ``unique[inverse] == poses`` up to the pole's azimuth.
    """
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 4)
    _, first, inverse = np.unique(pose_keys(p, resolution), axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return p[first[order]], rank[inverse.reshape(-1)]


def angle_between(a: ArrayLike, b: ArrayLike) -> Array:
    """Angle (rad) between unit vectors ``(..., 3)``, as atan2(|a × b|, a·b) (exact near 0)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    return np.arctan2(cross, np.einsum("...i,...i->...", a, b))


def pose_distance(a: ArrayLike, b: ArrayLike) -> Array:
    """Angular distance of poses: max(∠(wi, wi'), ∠(wo, wo')) in radians, ``(..., 4) -> (...)``.

    It is the distance used by the tolerances of scene-driven plans: a pose answers a query
    within τ when both its directions are within τ of the query's.
    """
    wi_a, wo_a = directions(a)
    wi_b, wo_b = directions(b)
    return np.maximum(angle_between(wi_a, wi_b), angle_between(wo_a, wo_b))


def above_horizon(poses: ArrayLike) -> NDArray[np.bool_]:
    """True where both θ lie in [0, π/2] (the BRDF's domain), ``(..., 4) -> (...)``."""
    p = np.asarray(poses, dtype=np.float64)
    return (p[..., 0] >= 0.0) & (p[..., 0] <= HALF_PI) & (p[..., 2] >= 0.0) & (p[..., 2] <= HALF_PI)


__all__ = [
    "Pose", "as_poses", "fold_phi", "directions", "from_directions", "angle_between", "pose_distance",
    "above_horizon", "TWO_PI", "HALF_PI",
]
