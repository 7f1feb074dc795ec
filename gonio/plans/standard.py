"""The standard plans: full 4D grids, half/difference grids, in-plane scans, any pose list.

Every plan is a generator of :mod:`gonio.messages` built on
:func:`~gonio.plans.core.measure_poses`; keyword ``options`` are passed to it
(``blind_reason``, ``order``, ``start``, ``batch_size``, ``calibrate``).  The generator's
return value is the :class:`~gonio.plans.core.Measured` readings.

Example
-------
>>> from gonio.plans import grid_plan, never_blind
>>> msgs = list(grid_plan([0.5], [0.0], [0.5], [3.0], blind_reason=never_blind, calibrate=False))
>>> [type(m).__name__ for m in msgs]
['Move', 'Measure', 'Checkpoint']
"""

from __future__ import annotations

from typing import Any

from numpy.typing import ArrayLike

from gonio.plans.core import Plan, measure_poses
from gonio.plans.grids import full_grid, half_diff_poses, in_plane_poses, uniform_grid
from gonio.plans.symmetry import Symmetry, reduce_poses
from gonio.poses import as_poses


def poses_plan(poses: ArrayLike, *, symmetry: Symmetry | None = None, **options: Any) -> Plan:
    """Measure a given pose list ``(N, 4)`` (rad), reduced by ``symmetry`` if given."""
    p = as_poses(poses)
    if symmetry is not None:
        p = p[reduce_poses(p, symmetry)]
    return (yield from measure_poses(p, **options))


def grid_plan(
    theta_i: ArrayLike, phi_i: ArrayLike, theta_o: ArrayLike, phi_o: ArrayLike,
    *, symmetry: Symmetry | None = None, **options: Any,
) -> Plan:
    """Full 4D tensor grid of the four axes (rad; see :func:`~gonio.plans.grids.full_grid`).

    With ``symmetry`` the grid is reduced to one pose per orbit
    (:func:`~gonio.plans.symmetry.reduce_poses`); the factor for a uniform grid is
    :func:`~gonio.plans.symmetry.expected_count`.
    """
    return (yield from poses_plan(full_grid(theta_i, phi_i, theta_o, phi_o), symmetry=symmetry, **options))


def uniform_grid_plan(n_theta: int, n_phi: int, *, symmetry: Symmetry | None = None, **options: Any) -> Plan:
    """:func:`grid_plan` on :func:`~gonio.plans.grids.uniform_grid` ``(n_theta, n_phi)``."""
    return (yield from poses_plan(uniform_grid(n_theta, n_phi), symmetry=symmetry, **options))


def half_diff_plan(
    n_theta_h: int = 90, n_theta_d: int = 90, n_phi_d: int = 180, *, bilateral: bool = False,
    reciprocal: bool = True, **options: Any
) -> Plan:
    """Isotropic (θh, θd, φd) grid, MERL layout by default (reciprocity and isotropy built in).

    See :func:`~gonio.plans.grids.half_diff_poses`; ``bilateral=True`` halves φd;
    ``reciprocal=False`` measures φd over [0, 2π) (samples that do not declare reciprocity).
    """
    poses, _ = half_diff_poses(n_theta_h, n_theta_d, n_phi_d, bilateral=bilateral, reciprocal=reciprocal)
    return (yield from measure_poses(poses, **options))


def in_plane_plan(theta_i: ArrayLike, theta_o: ArrayLike, **options: Any) -> Plan:
    """In-plane scans: θo (signed, + on the specular side) for each θi (rad)."""
    return (yield from measure_poses(in_plane_poses(theta_i, theta_o), **options))


__all__ = ["poses_plan", "grid_plan", "uniform_grid_plan", "half_diff_plan", "in_plane_plan"]
