"""Adaptive refinement around a specular peak, and the scene parser (coverage: test_gonio_scene_plan.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gonio.errors import PlanError, SceneError
from gonio.messages import Blind, Checkpoint, Measure
from gonio.plans import adaptive_plan, in_plane_segments, never_blind, run_offline
from gonio.poses import directions
from gonio.scene import parse_scene
from sim.geometry import reflect

D = math.pi / 180.0
WIDTH = 0.5 * D


def lobe(pose):
    """A sharp specular lobe (σ = 0.5°) on a small diffuse floor, RGB (1/sr)."""
    wi, wo = directions(np.asarray(pose))
    angle = math.acos(min(1.0, float(np.dot(reflect(wi), wo))))
    f = 0.05 + 40.0 * math.exp(-0.5 * (angle / WIDTH) ** 2)
    return [f, 0.9 * f, 0.8 * f]


def _specular_side(measured):
    side = measured.poses[:, 3] > 1.0
    return np.sort(measured.poses[side, 2])


def test_adaptive_plan_refines_around_the_specular_peak():
    plan = adaptive_plan(in_plane_segments([30 * D]), n_initial=9, threshold=0.2, min_step=0.2 * D,
                         blind_reason=never_blind)
    msgs, measured = run_offline(plan, lobe)
    theta = _specular_side(measured)
    step = np.diff(theta)
    centre = np.abs(0.5 * (theta[1:] + theta[:-1]) - 30 * D)
    assert step[centre < 3 * WIDTH].max() < 1.0 * D  # fine on the peak's flanks
    assert step[centre > 15 * D].min() > 5.0 * D  # coarse far away
    # each round is a batch: one Checkpoint per round
    rounds = sum(isinstance(m, Checkpoint) for m in msgs)
    assert 3 <= rounds <= 9
    assert [m.index for m in msgs if isinstance(m, Measure)] == list(range(len(measured.poses)))


def test_adaptive_result_satisfies_the_stopping_rule():
    plan = adaptive_plan(in_plane_segments([45 * D]), n_initial=5, threshold=0.3, min_step=0.3 * D,
                         max_rounds=30, blind_reason=never_blind)
    _, measured = run_offline(plan, lobe)
    theta = _specular_side(measured)
    values = np.array([lobe([45 * D, 0.0, t, math.pi]) for t in theta])
    a, b = values[:-1, 0], values[1:, 0]
    rel = np.abs(a - b) / np.maximum(a, b)
    assert np.all((rel <= 0.3) | (np.diff(theta) <= 0.3 * D + 1e-12))


def test_adaptive_needs_several_times_fewer_poses_than_uniform_for_the_same_error():
    plan = adaptive_plan(in_plane_segments([20 * D]), n_initial=9, threshold=0.1, floor=0.5, min_step=0.05 * D,
                         max_rounds=12, blind_reason=never_blind)
    _, measured = run_offline(plan, lobe)
    theta = _specular_side(measured)
    fine = np.linspace(0, 85 * D, 4001)
    truth = np.array([lobe([20 * D, 0.0, t, math.pi])[0] for t in fine])

    def err(nodes):
        vals = np.array([lobe([20 * D, 0.0, t, math.pi])[0] for t in nodes])
        return np.abs(np.interp(fine, nodes, vals) - truth).max()

    assert err(theta) < 0.02 * 40.0  # 2 % of the peak
    assert err(np.linspace(0, 85 * D, 4 * len(theta))) > err(theta)


def test_adaptive_dry_run_and_blind_points():
    segs = in_plane_segments([30 * D])
    assert sum(isinstance(m, Measure) for m in adaptive_plan(segs, n_initial=7)) < 14  # round 0 only, some blind
    msgs, _ = run_offline(adaptive_plan(segs, n_initial=7), lobe)
    assert any(isinstance(m, Blind) and m.reason == "arm_collision" for m in msgs)
    with pytest.raises(PlanError, match="threshold"):
        list(adaptive_plan(segs, threshold=0.0))
    with pytest.raises(PlanError, match="unknown options"):
        list(adaptive_plan(segs, batch_size=3))


SCENE = {
    "tolerance_deg": 2.0,
    "camera": {"position": [0.0, -1.0, 6.0]},
    "lights": [{"position": [4.0, 0.0, 5.0]}, {"position": [-3.0, 2.0, 4.0]}],
    "objects": [
        {"shape": "sphere", "center": [0.0, 0.0, 0.0], "radius": 1.0, "samples": 4000},
        {"shape": "plane", "center": [0.0, 0.0, -1.0], "size": [8.0, 8.0], "samples": [30, 30]},
        {"shape": "points", "positions": [[2.0, 2.0, 0.0]], "normals": [[0.0, 0.0, 2.0]]},
    ],
}


def test_scene_parser_reports_every_problem_with_its_key_path():
    bad = {
        "tolerance_deg": 100,
        "camera": {"position": [0, 0]},
        "lights": [{"position": [1, 2, 3], "colour": 1}],
        "objects": [{"shape": "cube"}, {"shape": "sphere", "radius": -1}, {"shape": "plane", "normal": [0, 0, 0]}],
    }
    with pytest.raises(SceneError) as info:
        parse_scene(bad)
    text = str(info.value)
    for path in ("scene.tolerance_deg", "scene.camera.position", "scene.lights[0].colour",
                 "scene.objects[0].shape", "scene.objects[1].radius", "scene.objects[2].normal"):
        assert path in text
    assert len(info.value.problems) == 6
    with pytest.raises(SceneError, match=r"scene.lights: must be a non-empty list"):
        parse_scene(dict(SCENE, lights=[]))
    with pytest.raises(SceneError, match=r"scene.camera: is required"):
        parse_scene({k: v for k, v in SCENE.items() if k != "camera"})


@pytest.mark.parametrize("module", ["gonio.scene", "gonio.plans", "gonio.schedule"])
def test_modules_import_on_their_own(module):
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
