"""Plans: message streams, blind poses, batching, grids, reductions and in-plane scans."""

from __future__ import annotations

import math
from itertools import product

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gonio.errors import GonioError, PlanError
from gonio.messages import Blind, Calibrate, Checkpoint, Measure, Move, reading_value
from gonio.plans import (
    Symmetry, canonical_keys, canonical_poses, expected_count, grid_plan, half_diff_cells, half_diff_plan,
    half_diff_poses, in_plane_plan, in_plane_poses, measure_poses, never_blind, poses_plan, reduce_poses,
    reduction_factor, run_offline, uniform_grid, uniform_grid_plan,
)
from gonio.poses import Pose, directions, pose_distance
from sim.geometry import reflect, to_half_diff

D = math.pi / 180.0


def test_list_of_a_plan_is_its_message_stream():
    plan = grid_plan([0.5], [0.0], [0.5, 0.7], [3.0], blind_reason=never_blind)
    a, b = Pose(0.5, 0.0, 0.5, 3.0), Pose(0.5, 0.0, 0.7, 3.0)
    assert list(plan) == [Calibrate(), Move(a), Measure(a, 0), Move(b), Measure(b, 1), Checkpoint(0, 2)]


def test_runner_protocol_next_and_send_returns_the_readings():
    gen = poses_plan([[0.1, 0.0, 0.2, 1.0], [0.3, 0.0, 0.4, 2.0]], blind_reason=never_blind, calibrate=False)
    seen, msg = [], next(gen)
    with pytest.raises(StopIteration) as stop:
        while True:
            seen.append(msg)
            msg = gen.send([len(seen), 2.0 * len(seen)] if isinstance(msg, Measure) else None)
    measured = stop.value.value
    assert measured.values.tolist() == [[2.0, 4.0], [4.0, 8.0]]
    assert measured.poses.tolist() == [[0.1, 0.0, 0.2, 1.0], [0.3, 0.0, 0.4, 2.0]]


def test_blind_poses_are_skipped_with_their_reason():
    poses = [[0.2, 0.0, 0.2, 0.0], [0.2, 0.0, 0.3, math.pi], [1.5, 0.0, 0.3, math.pi]]
    msgs, measured = run_offline(measure_poses(poses, calibrate=False), lambda p: [1.0])
    blind = [m for m in msgs if isinstance(m, Blind)]
    assert [b.reason for b in blind] == ["arm_collision", "grazing_light"]
    assert [m.pose for m in msgs if isinstance(m, Measure)] == [Pose.of(poses[1])]
    assert measured.source.tolist() == [1]


def test_blind_reason_is_injectable_and_checked():
    def reasons(p):
        return np.where(p[:, 2] > 0.25, "", "too_low")

    msgs = list(poses_plan([[0.1, 0, 0.2, 1], [0.1, 0, 0.3, 1]], blind_reason=reasons, calibrate=False))
    assert msgs[0] == Blind(Pose(0.1, 0.0, 0.2, 1.0), "too_low")
    with pytest.raises(PlanError, match="one string per pose"):
        list(poses_plan([[0.1, 0, 0.2, 1]], blind_reason=lambda p: ["", ""]))


def test_batches_checkpoint_and_schedule_from_the_last_pose():
    calls = []

    def reverse(p, start):
        calls.append((len(p), start))
        return np.arange(len(p))[::-1]

    poses = [[0.1 * k, 0.0, 0.5, 1.0] for k in range(1, 6)]
    msgs = list(poses_plan(poses, blind_reason=never_blind, order=reverse, batch_size=2, calibrate=False))
    checkpoints = [m for m in msgs if isinstance(m, Checkpoint)]
    assert checkpoints == [Checkpoint(0, 2), Checkpoint(1, 4), Checkpoint(2, 5)]
    assert [m.index for m in msgs if isinstance(m, Measure)] == [0, 1, 2, 3, 4]
    thetas = [round(m.pose.theta_i, 6) for m in msgs if isinstance(m, Move)]
    assert thetas == [0.2, 0.1, 0.4, 0.3, 0.5]
    assert [c[1] for c in calls] == [None, Pose.of(poses[0])]  # batch 3 has one pose: no call


def test_bad_order_and_batch_size_are_plan_errors():
    with pytest.raises(PlanError, match="permutation"):
        list(poses_plan([[0.1, 0, 0.2, 1]] * 3, blind_reason=never_blind, order=lambda p, s: [0, 0, 1]))
    with pytest.raises(PlanError, match="batch_size"):
        list(poses_plan([[0.1, 0, 0.2, 1]], batch_size=0))
    with pytest.raises(PlanError, match=r"shape \(\.\.\., 4\)"):
        list(poses_plan([[0.1, 0, 0.2]]))
    assert issubclass(PlanError, GonioError) and issubclass(PlanError, ValueError)


def test_reading_value_accepts_arrays_objects_and_dry_runs():
    class R:
        value = np.array([1.0, 2.0, 3.0])

    assert reading_value(R()).tolist() == [1.0, 2.0, 3.0]
    assert reading_value(0.5).tolist() == [0.5]
    assert np.isnan(reading_value(None)).all()
    with pytest.raises(PlanError, match="index 7"):
        reading_value([np.inf], 7)


def test_messages_are_immutable():
    m = Move(Pose(0.0, 0.0, 0.1, 0.2))
    with pytest.raises(AttributeError):
        m.pose = Pose(1, 1, 1, 1)  # type: ignore[misc]
    assert hash(m) == hash(Move(Pose(0.0, 0.0, 0.1, 0.2)))


# --- reductions ---------------------------------------------------------------------------------

@pytest.mark.parametrize("n_theta, n_phi", [(3, 4), (4, 6)])
@pytest.mark.parametrize("flags", list(product((False, True), repeat=3)))
def test_reduction_count_matches_burnside(n_theta, n_phi, flags):
    sym = Symmetry(*flags)
    grid = uniform_grid(n_theta, n_phi)
    assert len(reduce_poses(grid, sym)) == expected_count(n_theta, n_phi, sym)


def test_reduction_factors_reference_values():
    grid = uniform_grid(6, 12)
    assert reduction_factor(grid, Symmetry(isotropic=True)) == 12.0
    # isotropy + reciprocity: (nt² nφ + 2 nt) / 2 = (432 + 12) / 2 = 222 orbits of 5184 poses
    assert reduction_factor(grid, Symmetry(reciprocal=True, isotropic=True)) == pytest.approx(5184 / 222)
    assert expected_count(6, 12, Symmetry(True, True, True)) == 7 * 21


def _ggx():
    from sim.brdf import from_spec

    return from_spec({"model": "microfacet", "distribution": "ggx", "alpha": 0.3,
                      "fresnel": {"schlick": {"f0": [0.9, 0.6, 0.3]}}})


def test_every_left_out_pose_has_the_value_of_a_measured_one():
    """Isotropic, reciprocal, bilateral GGX: f at each grid pose equals f at its orbit's kept pose."""
    brdf, sym = _ggx(), Symmetry(True, True, True)
    grid = uniform_grid(5, 8)
    keep = reduce_poses(grid, sym)
    keys = canonical_keys(grid, sym)
    kept = {tuple(k): i for k, i in zip(keys[keep], keep)}
    rep = np.array([kept[tuple(k)] for k in keys])
    f = brdf.eval(*directions(grid))
    np.testing.assert_allclose(f, f[rep], rtol=1e-9, atol=1e-12)
    assert len(keep) * 4 > len(grid) / 16  # not everything collapsed


def test_anisotropic_material_is_not_reduced_by_isotropy():
    """The test above can fail: an anisotropic GGX differs across a φi rotation."""
    from sim.brdf import from_spec

    brdf = from_spec({"model": "microfacet", "distribution": "ggx", "alpha": [0.4, 0.05], "fresnel": {"none": {}}})
    p = np.array([[0.6, 0.0, 0.5, 2.0], [0.6, 1.0, 0.5, 3.0]])  # same orbit under isotropy
    assert len(set(map(tuple, canonical_keys(p, Symmetry(isotropic=True))))) == 1
    f = brdf.eval(*directions(p))
    assert abs(f[0, 0] - f[1, 0]) > 1e-3 * f[0, 0]


angles = st.tuples(st.floats(0.01, 1.5), st.floats(0, 6.28), st.floats(0.01, 1.5), st.floats(0, 6.28))


@settings(max_examples=60, deadline=None)
@given(angles, st.floats(0.0, 6.28))
def test_canonical_key_is_invariant_under_the_group(pose, alpha):
    p = np.array([pose])
    rot = p.copy()
    rot[:, [1, 3]] = np.mod(rot[:, [1, 3]] + alpha, 2 * math.pi)
    swap = p[:, [2, 3, 0, 1]]
    mirror = p.copy()
    mirror[:, [1, 3]] = np.mod(-mirror[:, [1, 3]], 2 * math.pi)
    sym = Symmetry(True, True, True)
    base = canonical_poses(p, sym)
    for image in (rot, swap, mirror):
        assert pose_distance(canonical_poses(image, sym), base)[0] < 1e-7
    assert canonical_poses(p, sym)[0, 1] == 0.0


# --- grids --------------------------------------------------------------------------------------

def test_half_diff_poses_sit_on_the_merl_cell_centres():
    n = (12, 10, 20)
    poses, cells = half_diff_poses(*n)
    th, td, pd = half_diff_cells(*n)
    t_h, _, t_d, p_d = to_half_diff(*directions(poses))
    np.testing.assert_allclose(t_h, th[cells[:, 0]], atol=1e-9)
    np.testing.assert_allclose(t_d, td[cells[:, 1]], atol=1e-9)
    np.testing.assert_allclose(np.mod(p_d, math.pi), pd[cells[:, 2]], atol=1e-9)
    assert np.all(poses[:, 1] == 0.0) and np.all(poses[:, [0, 2]] <= math.pi / 2)
    # θh node is (π/2) u² at the cell centre u = (i + 1/2)/n: the square-root warp
    assert th[0] == pytest.approx(math.pi / 2 * (0.5 / 12) ** 2)


def test_merl_layout_sizes_and_bilateral_halving():
    poses, cells = half_diff_poses(30, 30, 60)
    half, _ = half_diff_poses(30, 30, 60, bilateral=True)
    assert cells.max(axis=0).tolist() == [29, 29, 59]
    assert len(half) * 2 == len(poses)
    assert 0.5 * 30 * 30 * 60 < len(poses) < 30 * 30 * 60  # some cells are below the horizon
    with pytest.raises(PlanError, match="even n_phi_d"):
        half_diff_poses(4, 4, 5, bilateral=True)


def test_half_diff_plan_measures_only_reachable_above_horizon_cells():
    msgs, measured = run_offline(half_diff_plan(6, 6, 12), lambda p: [1.0])
    n_blind = sum(isinstance(m, Blind) for m in msgs)
    assert len(measured.poses) + n_blind == len(half_diff_poses(6, 6, 12)[0])
    assert len(measured.poses) > 0.8 * (len(measured.poses) + n_blind)


def test_in_plane_specular_side_holds_the_mirror_direction():
    poses = in_plane_poses([30 * D], [-40 * D, 30 * D])
    wi, wo = directions(poses)
    np.testing.assert_allclose(wo[1], reflect(wi[1]), atol=1e-12)
    assert poses[0, 3] == 0.0 and poses[1, 3] == math.pi
    assert len(list(in_plane_plan([0.3], np.linspace(-1, 1, 5), blind_reason=never_blind))) == 1 + 10 + 1


def test_grid_arguments_are_validated_by_name():
    with pytest.raises(PlanError, match="theta_i"):
        list(grid_plan([2.0], [0.0], [0.5], [0.0]))
    with pytest.raises(PlanError, match="n_phi"):
        uniform_grid(3, 0)
    assert len(list(uniform_grid_plan(2, 4, symmetry=Symmetry(isotropic=True), blind_reason=never_blind,
                                      calibrate=False))) == 2 * expected_count(2, 4, Symmetry(isotropic=True)) + 1
