"""Scene plans answer their own scene (issue 14, section 3): every interpolation corner of
every query is measured, the table is masked elsewhere and says so, the error at the
scene's pairs against the sample itself is small, and a hidden scene is refused."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gonio.campaign.file import check_campaign, checked_plan
from gonio.cli import main
from gonio.errors import CampaignFileError
from gonio.plans import cover, never_blind, resolution, run_offline, scene_layout, scene_plan
from gonio.poses import directions
from gonio.scene import parse_scene, queries
from gonio_campaign_helpers import GGX_GOLD, to_toml
from sim.instrument import blind_reason
from tables.metrics import cosine_weighted_rel_rmse, sample_pairs
from tables.support import corner_cells, support

D = math.pi / 180.0
SPHERE = {"tolerance_deg": 5.0, "isotropic": True, "reciprocal": True, "camera": {"position": [0.0, 0.0, 5.0]},
          "lights": [{"position": [3.0, 0.0, 4.0]}], "objects": [{"shape": "sphere", "samples": 400}]}
TWO_LIGHTS = {
    "tolerance_deg": 6.0, "camera": {"position": [0.0, -1.0, 6.0]},
    "lights": [{"position": [4.0, 0.0, 5.0]}, {"position": [-3.0, 2.0, 4.0]}],
    "objects": [{"shape": "sphere", "samples": 600},
                {"shape": "plane", "center": [0.0, 0.0, -1.0], "size": [8.0, 8.0], "samples": [10, 10]}],
}


def _node_cells(param, poses):
    """Flat cell of the node each pose sits on (poses measured at nodes land on them exactly)."""
    wi, wo = directions(poses)
    c = param.coords(wi, wo)
    idx = [np.argmin(np.abs(a.nodes[None, :] - c[:, d, None]), axis=1) for d, a in enumerate(param.axes)]
    return np.ravel_multi_index(tuple(idx), param.shape)


@pytest.mark.parametrize("spec", [SPHERE, TWO_LIGHTS, dict(TWO_LIGHTS, isotropic=False, tolerance_deg=10.0)])
def test_the_plan_measures_exactly_the_interpolation_corners_of_every_query(spec):
    scene = parse_scene(spec)
    cov = cover(scene)
    wi, wo = directions(queries(scene))
    corners = corner_cells(cov.param, cov.param.coords(wi, wo))
    node_wi, node_wo = cov.param.directions(cov.param.node_coords().reshape(-1, cov.param.ndim))
    up = (node_wi[:, 2] > 0) & (node_wo[:, 2] > 0)
    need = np.unique(corners[up[corners]])
    np.testing.assert_array_equal(cov.cells, need)  # every corner above the horizon, nothing else
    assert np.all((cov.corners >= 0) == up[corners])
    _, measured = run_offline(scene_plan(spec, blind_reason=never_blind), lambda p: [1.0])
    np.testing.assert_array_equal(np.sort(_node_cells(cov.param, measured.poses)), need)
    assert cov.fraction < 0.2


@settings(max_examples=30, deadline=None)
@given(st.floats(0.5, 25.0), st.sampled_from(["halfdiff3", "halfdiff3u", "halfdiff4"]))
def test_the_resolution_keeps_every_physical_node_spacing_within_the_tolerance(tol_deg, kind):
    spec = dict(SPHERE, tolerance_deg=tol_deg, reciprocal=kind == "halfdiff3", isotropic=kind != "halfdiff4")
    param = scene_layout(parse_scene(spec))
    assert param.kind == kind and list(param.shape) == resolution(tol_deg * D, kind)
    for a in param.axes:
        edges = a.to_physical(np.concatenate([a.nodes, [a.nodes[-1] + (a.nodes[-1] - a.nodes[-2])]]))
        steps = np.diff(edges) if not a.period else np.diff(a.to_physical(np.append(a.nodes, a.nodes[0] + a.period)))
        assert steps.max() <= tol_deg * D * (1 + 1e-9), a.name


def test_the_scene_table_answers_its_pairs_from_measured_nodes_within_one_percent():
    """Acquired on the virtual instrument (noise, cones, blind spots) and gridded as a campaign
    grids it: the old plan's table missed its own scene by ~10 %."""
    from gonio.samples import sample_from_spec
    from gonio.study.acquire import acquire

    truth = sample_from_spec(GGX_GOLD)
    plan = checked_plan({"kind": "scene", "scene": SPHERE})
    got = acquire(truth, plan, {"param": "auto", "shape": [], "pose": "commanded", "table": "t"}, 0.05, seed=1)
    cov = cover(parse_scene(SPHERE))
    table = got.table
    assert table.param.shape == cov.param.shape
    reachable = blind_reason(cov.poses) == ""
    assert got.readings == int(reachable.sum())
    np.testing.assert_array_equal(np.flatnonzero(table.mask.reshape(-1)), np.sort(cov.cells[reachable]))
    wi, wo = directions(queries(parse_scene(SPHERE)))
    sup = support(table, wi, wo)
    ok = np.all(cov.corners >= 0, axis=1) & np.all(reachable[np.maximum(cov.corners, 0)], axis=1)
    np.testing.assert_array_equal(sup.measured, ok)
    assert ok.mean() > 0.7
    f, g = truth.eval(wi, wo), table.eval(wi, wo)
    assert cosine_weighted_rel_rmse(f[ok], g[ok], wi[ok, 2]) < 0.01
    far_wi, far_wo = sample_pairs(512, seed=3)
    assert support(table, far_wi, far_wo).measured.mean() < 0.05  # elsewhere: unsupported, and said so


HIDDEN = dict(SPHERE, lights=[{"position": [0.01, 0.0, 5.0]}])  # light beside the camera: retro-reflection


def test_a_scene_the_blind_spots_hide_entirely_is_refused_by_check(tmp_path, capsys):
    doc = {"sample": GGX_GOLD, "plan": {"kind": "scene", "scene": HIDDEN}, "output": {"file": "h.h5"}}
    with pytest.raises(CampaignFileError, match=r"blind spots hide every one of the scene's \d+ \(wi, wo\) pairs"):
        check_campaign(doc, tmp_path / "h.toml")
    path = tmp_path / "h.toml"
    path.write_text(to_toml(doc))
    assert main(["run", "--check", str(path)]) == 2
    err = capsys.readouterr().err
    assert "campaign.plan.scene: the instrument's blind spots hide" in err and "arm_collision" in err
    unlit = dict(SPHERE, lights=[{"position": [0.0, 0.0, -5.0]}])
    with pytest.raises(CampaignFileError, match="asks the BRDF for nothing"):
        check_campaign(dict(doc, plan={"kind": "scene", "scene": unlit}), tmp_path / "u.toml")
    with pytest.raises(CampaignFileError, match=r"plan.shape: halfdiff3 has 3 axes"):
        check_campaign(dict(doc, plan={"kind": "scene", "scene": SPHERE, "shape": [8, 8]}), tmp_path / "s.toml")
    with pytest.raises(CampaignFileError, match=r"output.param: a scene plan measures the nodes of its own"):
        check_campaign(dict(doc, plan={"kind": "scene", "scene": SPHERE},
                            output={"file": "h.h5", "param": "halfdiff3", "shape": [8, 8, 8]}), tmp_path / "p.toml")


def test_a_scene_campaign_reports_its_scene_and_renders_it_beside_the_truth(tmp_path):
    from gonio.campaign import run_campaign
    from gonio.campaign.scene_report import RENDER_SIZE, perspective_pairs, scene_pairs
    from gonio.samples import sample_from_spec
    from tables import open as open_tables
    from tables.exr import read_exr

    doc = {"seed": 3, "sample": GGX_GOLD, "plan": {"kind": "scene", "scene": SPHERE},
           "output": {"file": "s.h5", "scene_exr": "render.exr"}}
    summary = run_campaign(check_campaign(doc, tmp_path / "s.toml"), progress=False)
    line = next(n for n in summary.notes if n.startswith("scene pairs"))
    with open_tables(tmp_path / "s.h5") as tf:
        table = tf["measured"]
    truth = sample_from_spec(GGX_GOLD)
    wi, wo, seen = scene_pairs(SPHERE)
    err = cosine_weighted_rel_rmse(truth.eval(wi[seen], wo[seen]), table.eval(wi[seen], wo[seen]), wi[seen, 2])
    assert f"{100 * err:.3f} % at the {int(seen.sum())} of {len(wi)} pairs" in line and err < 0.01
    data, _ = read_exr(tmp_path / "render.exr")
    assert set(data) == {"measured.Y", "truth.Y", "supported.Y"}
    assert data["truth.Y"].shape == (RENDER_SIZE, RENDER_SIZE)
    # the truth layer is the sample under the scene's light, seen by its camera
    inside, pwi, pwo, scale = perspective_pairs(SPHERE, RENDER_SIZE)
    np.testing.assert_allclose(data["truth.Y"][inside], truth.eval(pwi, pwo)[:, 0] * scale, rtol=1e-6, atol=1e-9)
    lit = scale > 0
    assert lit.sum() > 0.5 * inside.sum() and np.all(data["truth.Y"][~inside] == 0)
    # where only measured nodes answer, the render from the table is within a few % of the truth's
    sup = data["supported.Y"][inside] == 1
    assert sup.sum() > 100
    m, t = data["measured.Y"][inside][sup], data["truth.Y"][inside][sup]
    assert np.sqrt(np.mean((m - t) ** 2) / np.mean(t ** 2)) < 0.05
    with pytest.raises(CampaignFileError, match="output.scene_exr: renders a scene plan's scene"):
        check_campaign(dict(doc, plan={"kind": "half_diff"}), tmp_path / "h.toml")
    plane = dict(SPHERE, objects=[{"shape": "plane", "size": [2.0, 2.0], "samples": [8, 8]}])
    with pytest.raises(CampaignFileError, match="output.scene_exr renders the scene's first sphere; the scene has none"):
        check_campaign(dict(doc, plan={"kind": "scene", "scene": plane}), tmp_path / "p.toml")
    inside = dict(SPHERE, camera={"position": [0.0, 0.0, 0.5]})
    with pytest.raises(CampaignFileError, match="camera is inside"):
        check_campaign(dict(doc, plan={"kind": "scene", "scene": inside}), tmp_path / "i.toml")
