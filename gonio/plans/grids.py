"""Pose sets of the standard plans: 4D grids, MERL-layout half/difference grids, in-plane scans.

All functions return float64 poses ``(N, 4)`` = (θi, φi, θo, φo) in radians with φ folded
into [0, 2π) (the stages' range), in a deterministic plan order.

References
----------
S. Rusinkiewicz, "A New Change of Variables for Efficient BRDF Representation", EGWR 1998.
W. Matusik, H. Pfister, M. Brand, L. McMillan, "A Data-Driven Reflectance Model",
SIGGRAPH 2003 (90 θh bins with the square-root warp, 90 θd, 180 φd over [0, π)).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gonio.errors import PlanError
from gonio.poses import HALF_PI, TWO_PI, fold_phi, from_directions
from sim.geometry import from_half_diff

Array = NDArray[np.float64]


def _count(name: str, n: object, lo: int = 1) -> int:
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < lo:
        raise PlanError(f"{name} must be an integer >= {lo}; got {n!r}")
    return int(n)


def theta_nodes(n: int, theta_max: float = HALF_PI) -> Array:
    """``n`` polar angles at the centres of equal cells over [0, θmax) (rad), shape (n,)."""
    n = _count("n_theta", n)
    if not 0.0 < theta_max <= HALF_PI:
        raise PlanError(f"theta_max must lie in (0, π/2] rad; got {theta_max!r}")
    return (np.arange(n) + 0.5) * (theta_max / n)


def phi_nodes(n: int) -> Array:
    """``n`` azimuths ``k 2π / n``, k = 0 .. n-1 (rad), shape (n,)."""
    return np.arange(_count("n_phi", n)) * (TWO_PI / n)


def _axis(name: str, values: ArrayLike, lo: float, hi: float) -> Array:
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if arr.size == 0 or not np.all(np.isfinite(arr)) or np.any(arr < lo) or np.any(arr > hi):
        raise PlanError(f"{name} must be a non-empty list of finite angles in [{lo:g}, {hi:g}] rad; got {arr}")
    return arr


def full_grid(theta_i: ArrayLike, phi_i: ArrayLike, theta_o: ArrayLike, phi_o: ArrayLike) -> Array:
    """The tensor grid of four axes (rad), ``(n_ti n_pi n_to n_po, 4)`` in C order (φo fastest)."""
    axes = (
        _axis("theta_i", theta_i, 0.0, HALF_PI), _axis("phi_i", phi_i, 0.0, TWO_PI),
        _axis("theta_o", theta_o, 0.0, HALF_PI), _axis("phi_o", phi_o, 0.0, TWO_PI),
    )
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 4)
    grid[:, 1] = fold_phi(grid[:, 1])
    grid[:, 3] = fold_phi(grid[:, 3])
    return grid


def uniform_grid(n_theta: int, n_phi: int) -> Array:
    """:func:`full_grid` of :func:`theta_nodes` ``(n_theta)`` and :func:`phi_nodes` ``(n_phi)``
    on both the light and the detector: ``(n_theta² n_phi², 4)``."""
    t, p = theta_nodes(n_theta), phi_nodes(n_phi)
    return full_grid(t, p, t, p)


def half_diff_cells(n_theta_h: int = 90, n_theta_d: int = 90, n_phi_d: int = 180,
                    reciprocal: bool = True) -> tuple[Array, Array, Array]:
    """Cell-centre angles (rad) of the isotropic half/difference grid (MERL layout by default).

    θh: ``n_theta_h`` cells in u = sqrt(θh / (π/2)) over [0, 1), i.e. θh = (π/2) ((i+½)/n)²;
    θd: cells over [0, π/2); φd: cells over [0, π) (reciprocity folds φd and φd + π), or
    over [0, 2π) with ``reciprocal=False``.  Returns the three 1-D node arrays (the same
    nodes as ``tables.param.halfdiff3``, or ``halfdiff3u`` without reciprocity).
    """
    u = (np.arange(_count("n_theta_h", n_theta_h)) + 0.5) / n_theta_h
    theta_d = (np.arange(_count("n_theta_d", n_theta_d)) + 0.5) * (HALF_PI / n_theta_d)
    span = np.pi if reciprocal else 2.0 * np.pi
    phi_d = (np.arange(_count("n_phi_d", n_phi_d)) + 0.5) * (span / n_phi_d)
    return HALF_PI * u * u, theta_d, phi_d


def half_diff_poses(
    n_theta_h: int = 90, n_theta_d: int = 90, n_phi_d: int = 180, *, bilateral: bool = False, reciprocal: bool = True
) -> tuple[Array, NDArray[np.intp]]:
    """Poses of the isotropic (θh, θd, φd) grid with both directions above the horizon.

    Each cell centre is turned into (wi, wo) by :func:`sim.geometry.from_half_diff` with
    φh = 0, then rotated about the normal so that φi = 0 (isotropy: the light φ stage stays
    put).  Cells with wi or wo below the horizon (f_r = 0 there) are left out.

    Parameters
    ----------
    n_theta_h, n_theta_d, n_phi_d : int
        Cell counts; the defaults are the MERL layout (1,458,000 cells).
    bilateral : bool
        Bilateral symmetry f(φd) = f(-φd) (with reciprocity also f(π - φd)): keep only the
        first half of the φd cells, [0, π/2) or without reciprocity [0, π) (``n_phi_d``
        must be even).
    reciprocal : bool
        False for samples that do not declare reciprocity (measured data): φd over [0, 2π).

    Returns
    -------
    poses : ndarray, shape (M, 4)
    cells : ndarray of int, shape (M, 3)
        (θh, θd, φd) cell index of each pose.
    """
    theta_h, theta_d, phi_d = half_diff_cells(n_theta_h, n_theta_d, n_phi_d, reciprocal)
    if bilateral:
        if n_phi_d % 2:
            raise PlanError(f"bilateral symmetry needs an even n_phi_d; got {n_phi_d}")
        phi_d = phi_d[: n_phi_d // 2]
    cells = np.stack(np.meshgrid(*(np.arange(len(a)) for a in (theta_h, theta_d, phi_d)), indexing="ij"), -1)
    cells = cells.reshape(-1, 3)
    wi, wo = from_half_diff(theta_h[cells[:, 0]], 0.0, theta_d[cells[:, 1]], phi_d[cells[:, 2]])
    keep = (wi[:, 2] > 0.0) & (wo[:, 2] > 0.0)
    poses = from_directions(wi[keep], wo[keep])
    poses[:, 3] = fold_phi(poses[:, 3] - poses[:, 1])
    poses[:, 1] = 0.0
    return poses, cells[keep]


def in_plane_poses(theta_i: ArrayLike, theta_o: ArrayLike) -> Array:
    """Scans in the plane of incidence (φi = 0), ``(n_i n_o, 4)``, θo fastest.

    Parameters
    ----------
    theta_i : array_like, shape (n_i,)
        Incidence angles in [0, π/2] (rad).
    theta_o : array_like, shape (n_o,)
        Signed detector angles in [-π/2, π/2] (rad): positive on the specular side
        (φo = π, so θo = θi is the mirror direction), negative on the light's side (φo = 0).
    """
    t_i = _axis("theta_i", theta_i, 0.0, HALF_PI)
    s_o = _axis("theta_o", theta_o, -HALF_PI, HALF_PI)
    ti, so = (a.reshape(-1) for a in np.meshgrid(t_i, s_o, indexing="ij"))
    return np.stack([ti, np.zeros_like(ti), np.abs(so), np.where(so > 0.0, np.pi, 0.0)], axis=-1)


__all__ = [
    "theta_nodes", "phi_nodes", "full_grid", "uniform_grid", "half_diff_cells", "half_diff_poses", "in_plane_poses",
]
