"""The retro_ndf and warped plan kinds: plans, bad input at --check, campaigns, export, resume."""

from __future__ import annotations

import math
import threading
from collections import Counter

import numpy as np
import pytest

from gonio.campaign import run_campaign
from gonio.campaign.log import pose_key
from gonio.cli import main
from gonio.errors import NDFRecoveryError, NoLobeError
from gonio.messages import Blind, Calibrate, Checkpoint, Measure
from gonio.plans import never_blind, run_offline
from gonio.plans.warped_plan import blind_cone, retro_ndf_plan, retro_poses, warped_plan, warped_poses
from gonio.poses import directions
from gonio_campaign_helpers import GGX_GOLD, StopAfter, make_campaign, to_toml, watchdog  # noqa: F401
from sim.brdf import from_spec
from tables.formats.rgl import read_rgl
from tables.h5warped import load_ndf, load_warped
from tables.metrics import sample_pairs
from tables.retro import ndf_error
from tables.store import FLAG_CALIBRATION, CampaignReader

DEG = math.pi / 180.0
SMALL = {"kind": "warped", "n_theta_h": 16, "n_theta_i": 3, "theta_max_deg": 60.0, "resolution": 5,
         "vndf_resolution": 32, "batch_size": 20}
LAMBERTIAN = {"model": "lambertian", "albedo": [0.8]}


def sampler(spec):
    m = from_spec(spec)

    def measure(pose):
        wi, wo = directions(np.asarray(pose))
        return m.eval(wi, wo)
    return m, measure


def test_blind_cone_of_the_default_instrument():
    # the detector head (25 mm + the 2.5 mm beam radius... on the 0.3 m arm) shadows the beam
    assert math.degrees(blind_cone()) == pytest.approx(5.16, abs=0.01)


def test_retro_plan_messages_and_half_vectors():
    msgs = list(retro_ndf_plan(8, blind_reason=never_blind))
    assert isinstance(msgs[0], Calibrate) and isinstance(msgs[-1], Checkpoint)
    measures = [m for m in msgs if isinstance(m, Measure)]
    assert len(measures) == 8 and [m.index for m in measures] == list(range(8))
    poses, source, w, wi, wo = retro_poses((2, 8), 6 * DEG)
    pwi, pwo = directions(np.array([m.pose for m in measures]))
    h = (pwi + pwo) / np.linalg.norm(pwi + pwo, axis=-1, keepdims=True)
    np.testing.assert_allclose(h, w, atol=1e-9)
    # with the instrument's blind zones the grazing node is skipped, not measured
    msgs = list(retro_ndf_plan(8))
    assert sum(isinstance(m, Blind) for m in msgs) == 1


def test_warped_plan_offline_crowds_into_the_lobe_and_continues_indices():
    m, measure = sampler(GGX_GOLD)
    msgs, res = run_offline(warped_plan(np.radians([0.0, 30.0, 60.0]), 6, n_theta_h=16, vndf_resolution=32), measure)
    idx = [x.index for x in msgs if isinstance(x, Measure)]
    assert idx == list(range(len(idx)))  # one measuring context across both passes
    assert ndf_error(res.retro.ndf.ndf, m.distribution) < 0.03
    poses, flat, pose_of, up = warped_poses(res.grid)
    n_retro = len(retro_poses((2, 16), 6 * DEG)[0])
    blind = sum(isinstance(x, Blind) for x in msgs) - 1  # one grazing retro node
    assert len(idx) - (n_retro - 1) + blind == len(poses) < up.sum()  # each distinct pose once
    assert np.array_equal(res.measured.reshape(-1)[flat], np.isin(pose_of, np.flatnonzero(
        np.array([pose_key(p) in {pose_key(x.pose) for x in msgs if isinstance(x, Measure)} for p in poses]))))
    wi, wo, _ = res.grid.nodes()
    h = wi[0, 1] + wo[0, 1]
    cos_h = (h / np.linalg.norm(h, axis=-1, keepdims=True))[..., 2]
    # α = 0.3: half the nodes within the GGX median atan(α) = 16.7° of the normal (a uniform θh grid: 45°)
    assert np.median(np.degrees(np.arccos(cos_h))) < 20.0
    assert len(list(warped_plan([0.3], 4, n_theta_h=8))) == len(list(retro_ndf_plan(8)))  # dry run: retro only


def test_a_diffuse_sample_stops_before_the_warped_pass():
    _, measure = sampler(LAMBERTIAN)
    plan = warped_plan([0.3, 0.6], 4, n_theta_h=8)
    seen = []
    with pytest.raises(NoLobeError, match="no usable lobe"):
        reply = None
        while True:
            msg = plan.send(reply)
            seen.append(msg)
            reply = measure(msg.pose) if isinstance(msg, Measure) else None
    assert sum(isinstance(x, Measure) for x in seen) == 7  # the retro pass only (one node blind)
    with pytest.raises(NDFRecoveryError, match="did not converge"):
        run_offline(retro_ndf_plan(16, iterations=2), sampler(GGX_GOLD)[1])


@pytest.mark.parametrize("sample, plan, message", [
    (LAMBERTIAN, {}, "no usable lobe"),
    (GGX_GOLD, {"offset_deg": 3.0}, "inside the instrument's blind cone"),
    (GGX_GOLD, {"ndf_iterations": 1}, "did not converge"),
    (GGX_GOLD, {"budget_h": 0.001}, "too small for the coarsest pass"),
    (GGX_GOLD, {"budget_h": 0.02}, "the warped pass about"),
])
def test_bad_input_is_refused_at_check_before_any_reading(tmp_path, capsys, sample, plan, message):
    doc = {"sample": sample, "plan": {**SMALL, **plan}, "output": {"file": "bad.h5"}}
    toml = tmp_path / "bad.toml"
    toml.write_text(to_toml(doc))
    assert main(["run", "--check", str(toml)]) == 2
    assert message in capsys.readouterr().err
    assert main(["run", str(toml), "--no-progress"]) == 2
    assert not (tmp_path / "bad.h5").exists()


def test_retro_campaign_reports_the_ndf_error_and_the_offset_bias(tmp_path):
    c = make_campaign(tmp_path, "retro", plan={"kind": "retro_ndf", "n_theta_h": 16})
    s = run_campaign(c, progress=False)
    assert s.group == "ndf" and s.cells == 16 and s.valid_cells == 15 and s.filled_cells == 1
    assert 0.0 < s.ndf_error < 0.025 and s.offset_bias < 1e-3
    text = s.format()
    assert "/ndf/measured" in text and "offset bias" in text and "NDF vs sample" in text
    assert np.array_equal(load_ndf(c.output).ndf.shape, (2, 16))


def test_warped_campaign_pauses_resumes_stores_and_exports(tmp_path, capsys):
    clean = make_campaign(tmp_path, "clean", plan=SMALL)
    ref = run_campaign(clean, progress=False)
    table = load_warped(clean.output)
    assert ref.group == "warped" and table.valid.sum() == ref.valid_cells and table.filled.sum() == ref.filled_cells
    assert ref.filled_cells > 0 and ref.error < 0.12  # 3 incidences over [0, 60°], 5 x 5 nodes, against θ < 80°
    assert not np.any(table.valid & table.filled)

    camp = make_campaign(tmp_path, "paused", plan=SMALL)
    stop = threading.Event()
    first = run_campaign(camp, stop=stop, progress=StopAfter(stop, 30))  # inside the warped pass
    assert first.paused and first.readings == 30
    second = run_campaign(camp, resume=True, progress=False)
    assert not second.paused and second.replayed == 30 and second.readings == ref.readings
    with CampaignReader(str(camp.output)) as r:
        rows = r.readings()
    meas = rows[(rows["flags"] & FLAG_CALIBRATION) == 0]
    assert max(Counter(pose_key(p) for p in meas["commanded"]).values()) == 1  # none measured twice
    back = load_warped(camp.output)
    wi, wo = sample_pairs(4096)
    np.testing.assert_allclose(back.eval(wi, wo), table.eval(wi, wo), rtol=1e-12, atol=0.0)
    assert np.array_equal(back.valid, table.valid) and np.array_equal(back.filled, table.filled)

    out = tmp_path / "w.bsdf"
    assert main(["export", str(camp.output), str(out)]) == 0
    assert "filled" in capsys.readouterr().out
    rgl = read_rgl(str(out))
    f_rgl, f_tab = rgl.eval(wi, wo), back.eval(wi, wo)
    assert rgl.channels == 3
    np.testing.assert_allclose(f_rgl, np.repeat(f_tab, 3, axis=1), rtol=1e-5, atol=1e-6 * f_tab.max())
    assert main(["info", str(camp.output)]) == 0
    assert "warped measured 3 θi x 1 φi incidences, 5x5 nodes each" in capsys.readouterr().out
    assert main(["query", str(camp.output), "--wi-deg", "30,0", "--wo-deg", "30,180"]) == 0
    printed = float(capsys.readouterr().out.split(":")[1].split()[0])
    wi, wo = directions(np.array([30 * DEG, 0.0, 30 * DEG, math.pi]))
    assert printed == pytest.approx(float(np.ravel(back.eval(wi, wo))[0]), rel=1e-5)
