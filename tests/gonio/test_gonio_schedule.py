"""Scheduling: the motion metric against the stage model, bounds, orders, and plans driven by it."""

from __future__ import annotations

import math
from itertools import permutations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import minimum_spanning_tree

from gonio.schedule import tour
from gonio.errors import PlanError
from gonio.messages import Move
from gonio.schedule.motion import MotionModel
from gonio.plans import adaptive_plan, in_plane_segments, never_blind, poses_plan, run_offline, uniform_grid
from gonio.poses import Pose
from gonio.schedule import Scheduler, lower_bound, optimize, plan_order, schedule, serpentine
from sim.instrument.config import InstrumentConfig
from sim.instrument.motion import plan_moves

D = math.pi / 180.0
HI = np.array([math.pi / 2, 2 * math.pi, math.pi / 2, 2 * math.pi])


def random_poses(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, HI, (n, 4))


def test_move_time_reference_values():
    m = MotionModel.from_config()  # 25 °/s, 60 °/s², 0.1 s settle on every axis
    a = np.array([[0.0, 0.0, 0.0, 0.0]] * 4)
    b = np.array([[10 * D, 0, 0, 0], [90 * D, 0, 0, 0], [10 * D, 0, 0, 90 * D], [0, 0, 0, 0]])
    expected = [2 * math.sqrt(10 / 60) + 0.1, 90 / 25 + 25 / 60 + 0.1, 90 / 25 + 25 / 60 + 0.1, 0.0]
    np.testing.assert_allclose(m.move_times(a, b), expected, rtol=1e-12)


def test_path_time_equals_the_instrument_stage_model():
    cfg = InstrumentConfig()
    m = MotionModel.from_config(cfg)
    poses = random_poses(50, seed=3)
    motor, side, eps = np.array(m.home, dtype=float), np.ones(4), np.zeros(4)
    load, motion, ready = np.zeros((50, 4)), np.zeros(50), np.zeros(50)
    plan_moves(motor, side, eps, poses, m.speed, m.accel, m.settle, m.backlash, np.zeros(4), 1, 0, load, motion, ready)
    assert m.path_time(poses) == pytest.approx(ready.sum(), rel=1e-12)
    assert m.home == Pose(0.0, 0.0, 30 * D, 180 * D)


def test_backlash_compensation_makes_the_metric_asymmetric():
    m = MotionModel(speed=[0.4] * 4, accel=[1.0] * 4, settle=[0.0] * 4, backlash=[0.01] * 4, compensate_backlash=True)
    up = m.move_times([[0.2, 0, 0, 0]], [[0.5, 0, 0, 0]])[0]
    down = m.move_times([[0.5, 0, 0, 0]], [[0.2, 0, 0, 0]])[0]
    assert up == pytest.approx(0.3 / 0.4 + 0.4)
    assert down == pytest.approx((0.31 / 0.4 + 0.4) + 2 * math.sqrt(0.01))
    with pytest.raises(PlanError, match="MotionModel.speed"):
        MotionModel(speed=[0.0] * 4, accel=[1.0] * 4, settle=[0.0] * 4, backlash=[0.0] * 4)


def _full_matrix(P, m):
    """c(P[i], P[j]) for all pairs, (n, n)."""
    n = len(P)
    return m.move_times(np.repeat(P, n, axis=0), np.tile(P, (n, 1))).reshape(n, n)


def test_mst_weight_equals_scipy_and_neighbours_are_exact():
    m = MotionModel.from_config(compensate_backlash=True)
    P = random_poses(120, seed=5)
    c = _full_matrix(P, m)
    s = np.minimum(c, c.T)
    weight, degree = tour.mst_weight(P, 3, *m.params)
    assert weight == pytest.approx(minimum_spanning_tree(s).sum(), rel=1e-12)
    assert degree.sum() == 2 * (len(P) - 1)
    neigh = tour.neighbours(P, 7, 1, *m.params)
    np.fill_diagonal(s, np.inf)
    np.testing.assert_allclose(s[np.arange(len(P))[:, None], neigh], np.sort(s, axis=1)[:, :7], rtol=1e-12)


@pytest.mark.parametrize("compensate", [False, True])
def test_bound_is_below_the_optimum_and_optimize_reaches_it_on_tiny_instances(compensate):
    m = MotionModel.from_config(compensate_backlash=compensate)
    P = random_poses(7, seed=11)
    c = _full_matrix(np.concatenate([np.array([m.home]), P]), m)
    perms = np.array(list(permutations(range(1, 8))))
    paths = np.concatenate([np.zeros((len(perms), 1), dtype=int), perms], axis=1)
    best = c[paths[:, :-1], paths[:, 1:]].sum(axis=1).min()
    order, _ = optimize(P, m, k=6)
    assert lower_bound(P, m) <= best + 1e-12
    assert m.path_time(P[order]) <= 1.08 * best


@settings(max_examples=25, deadline=None)
@given(st.integers(3, 60), st.integers(0, 10**6))
def test_optimize_returns_a_permutation_no_worse_than_nearest_neighbour(n, seed):
    m = MotionModel.from_config()
    P = random_poses(n, seed)
    order, _ = optimize(P, m, k=min(8, n))
    assert sorted(order.tolist()) == list(range(n))
    Q = np.concatenate([np.array([m.home]), P])
    nn = tour.nearest_neighbour(Q, tour.neighbours(Q, min(8, n), 3, *m.params), 3, *m.params)
    assert tour.path_length(Q, np.concatenate([[0], order + 1]), *m.params) <= tour.path_length(Q, nn, *m.params) + 1e-9
    assert m.path_time(P[order]) >= lower_bound(P, m) - 1e-9


def test_serpentine_on_a_grid_moves_one_axis_one_step_at_a_time():
    grid = uniform_grid(3, 4)
    p = grid[serpentine(grid)]
    steps = np.abs(np.diff(p, axis=0))
    moved = steps > 1e-12
    assert np.all(moved.sum(axis=1) == 1)
    assert np.allclose(steps[moved[:, 1] | moved[:, 3]].max(), 90 * D)  # one φ step, never a wrap
    assert np.allclose(steps[moved[:, 0] | moved[:, 2]].max(), 30 * D)
    assert sorted(serpentine(grid).tolist()) == list(range(len(grid)))
    np.testing.assert_array_equal(plan_order(grid), np.arange(len(grid)))


def test_schedule_on_2000_random_poses_is_within_25_percent_of_the_bound():
    P = random_poses(2000, seed=2)
    s = schedule(P, budget_s=5.0)
    assert s.time_s <= 1.25 * s.lower_bound_s
    assert s.time_s < 0.5 * s.serpentine_s < 0.5 * s.plan_order_s
    assert "lower bound" in s.summary()


def test_scheduler_orders_each_batch_from_the_last_pose():
    P = random_poses(40, seed=8)
    order = Scheduler(budget_s=1.0)
    msgs = list(poses_plan(P, blind_reason=never_blind, order=order, batch_size=20, calibrate=False))
    moved = np.array([m.pose for m in msgs if isinstance(m, Move)])
    m = MotionModel.from_config()
    assert m.path_time(moved) < m.path_time(P)
    first = optimize(P[:20], m, None, 1.0)[0]
    np.testing.assert_allclose(moved[:20], P[:20][first])
    second = optimize(P[20:], m, Pose.of(moved[19]), 1.0)[0]
    np.testing.assert_allclose(moved[20:], P[20:][second])


def test_adaptive_plan_is_scheduled_per_batch():
    segs = in_plane_segments([20 * D, 50 * D])
    plain = run_offline(adaptive_plan(segs, blind_reason=never_blind), lambda p: [1.0 + 50 * (abs(p[2] - p[0]) < 0.05)])
    sched = run_offline(adaptive_plan(segs, blind_reason=never_blind, order=Scheduler(budget_s=0.5)),
                        lambda p: [1.0 + 50 * (abs(p[2] - p[0]) < 0.05)])
    m = MotionModel.from_config()
    assert sorted(map(tuple, sched[1].poses)) == sorted(map(tuple, plain[1].poses))
    assert m.path_time(sched[1].poses) < m.path_time(plain[1].poses)


def test_kd_tree_candidates_match_the_exact_lists_for_equal_axes(monkeypatch):
    import gonio.schedule.scheduler as sched

    m = MotionModel.from_config()
    P = random_poses(400, seed=9)
    exact = sched.candidates(P, m, 6)
    monkeypatch.setattr(sched, "EXACT_NEIGHBOURS_MAX", 100)
    approx = sched.candidates(P, m, 6)
    c = _full_matrix(P, m)
    rows = np.arange(len(P))[:, None]
    np.testing.assert_allclose(c[rows, approx], c[rows, exact], rtol=1e-12)


def test_unbudgeted_schedule_is_deterministic_and_a_local_optimum():
    P = random_poses(500, seed=4)
    a = Scheduler(budget_s=None)(P)
    b = Scheduler(budget_s=None)(P[::-1].copy())
    m = MotionModel.from_config()
    assert m.path_time(P[a]) == pytest.approx(m.path_time(P[::-1][b]), rel=0.03)  # same quality either way
    np.testing.assert_array_equal(a, Scheduler(budget_s=None)(P))
    with pytest.raises(PlanError, match="budget_s"):
        optimize(P, m, budget_s=-1.0)
