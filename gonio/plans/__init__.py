"""Measurement plans: generators of :mod:`gonio.messages` that receive readings back.

A runner drives a plan as ``msg = next(gen)`` then ``msg = gen.send(reply)`` (the reading
for a ``Measure``, None otherwise) until ``StopIteration``, whose ``value`` is the
:class:`Measured` readings; :func:`run_offline` is that loop with a function in place of the
instrument.  Every plan takes the keyword options of :func:`measure_poses`:
``blind_reason`` (default the instrument's blind zones), ``order`` (e.g. a
:class:`gonio.schedule.Scheduler`; default plan order), ``start``, ``batch_size`` and
``calibrate``.

Plans: :func:`poses_plan`, :func:`grid_plan`, :func:`uniform_grid_plan`,
:func:`half_diff_plan` (MERL layout), :func:`in_plane_plan`, :func:`adaptive_plan`,
:func:`scene_plan`; reductions by :class:`Symmetry`.
"""

from gonio.plans.adaptive import adaptive_plan, in_plane_segments, split_pairs
from gonio.plans.core import (
    Context, Measured, instrument_blind_reason, make_context, measure_batch, measure_poses, never_blind, run_offline,
)
from gonio.plans.grids import (
    full_grid, half_diff_cells, half_diff_poses, in_plane_poses, phi_nodes, theta_nodes, uniform_grid,
)
from gonio.plans.scene_plan import Coverage, cover, resolution, scene_layout, scene_plan, scene_problems
from gonio.plans.standard import grid_plan, half_diff_plan, in_plane_plan, poses_plan, uniform_grid_plan
from gonio.plans.symmetry import (
    Symmetry, canonical_keys, canonical_poses, expected_count, reduce_poses, reduction_factor,
)

__all__ = [
    "Context", "Measured", "measure_batch", "measure_poses", "make_context", "run_offline", "instrument_blind_reason",
    "never_blind", "full_grid", "uniform_grid", "theta_nodes", "phi_nodes", "half_diff_cells", "half_diff_poses",
    "in_plane_poses", "poses_plan", "grid_plan", "uniform_grid_plan", "half_diff_plan", "in_plane_plan",
    "adaptive_plan", "in_plane_segments", "split_pairs", "scene_plan", "cover", "Coverage",
    "scene_layout", "scene_problems", "resolution",
    "Symmetry", "canonical_poses", "canonical_keys", "reduce_poses", "reduction_factor", "expected_count",
]
