"""The refine plan kind: the plan offline, bad input, --check, campaigns, pause/resume, query and info."""

from __future__ import annotations

import math
import threading
from collections import Counter

import numpy as np
import pytest

from gonio.campaign import run_campaign
from gonio.campaign.log import pose_key
from gonio.cli import main
from gonio.errors import CampaignFileError, PlanError
from gonio.messages import Calibrate, Measure
from gonio.plans import never_blind, run_offline
from gonio.plans.refine_plan import refine_plan
from gonio.poses import directions, pose_keys
from gonio.study.acquire import acquire
from gonio_campaign_helpers import GGX_GOLD, StopAfter, make_campaign, watchdog  # noqa: F401
from sim.brdf import from_spec
from tables.refined.store import load_refined
from tables.metrics import cosine_weighted_rel_rmse, sample_pairs
from tables.refined import FILLED, MEASURED, RefinedTable
from tables.refined.layout import RefinedLayout
from tables.store import FLAG_CALIBRATION, CampaignReader

DEG = math.pi / 180.0
SMALL = {"kind": "refine", "bilateral": True, "base": [2, 2, 2], "max_level": 3, "target": 0.1}
ANISO = {"model": "microfacet", "distribution": "ggx", "alpha": [0.4, 0.15], "fresnel": {"none": {}}}


def sampler(spec):
    m = from_spec(spec)

    def measure(pose):
        wi, wo = directions(np.asarray(pose))
        return m.eval(wi, wo)
    return m, measure


def offline(spec=GGX_GOLD, **kw):
    truth, measure = sampler(spec)
    opts = dict(layout=RefinedLayout("iso3", 80 * DEG), base=(3, 3, 3), target=0.05, max_level=4,
                blind_reason=never_blind)
    opts.update(kw)
    msgs, result = run_offline(refine_plan(**opts), measure)
    return truth, msgs, result


def test_refine_plan_meets_its_target_against_the_sample_and_measures_each_pose_once():
    truth, msgs, result = offline()
    assert isinstance(msgs[0], Calibrate) and result.stopped == "target"
    assert result.estimates[-1] <= 0.05 and len(result.estimates) >= 3
    assert result.readings == sorted(result.readings)
    poses = [m.pose for m in msgs if isinstance(m, Measure)]
    keys = pose_keys(np.asarray(poses))  # physically the same pose: φ ignored on a pole, folded mod 2π
    assert len(np.unique(keys, axis=0)) == len(poses)
    assert np.any(keys[:, 2] == 0)  # the tree has pole nodes (θo = 0), each measured once for every φd
    table = result.table
    assert np.all(table.status == MEASURED) and len(poses) == result.readings[-1]
    # every node holds the sample's value at its own pose
    wi, wo = directions(table.poses_of(np.arange(len(table.lattice))))
    np.testing.assert_allclose(table.values, truth.eval(wi, wo), rtol=1e-12)
    # the table's error against the sample itself, away from the nodes (θ < 80°)
    wi, wo = sample_pairs(1 << 14, seed=5)
    err = cosine_weighted_rel_rmse(truth.eval(wi, wo), table.eval(wi, wo), wi[:, 2])
    assert err < 0.05 and err > result.estimates[-1] / 3  # the estimate is neither blind nor wildly pessimistic
    # the refinement concentrates where gold's lobe is: its deepest leaves lie near θi = θo, φd = π
    c = table.counts()
    assert c["depth"] == 4 and c["leaves"] < 0.1 * (3 * 2 ** 4) ** 3


def test_an_anisotropic_sample_refines_in_four_dimensions_and_stays_anisotropic():
    wide = {**ANISO, "alpha": [0.5, 0.25]}
    truth, msgs, result = offline(wide, layout=RefinedLayout("aniso4", 80 * DEG), base=(2, 4, 2, 4), target=0.2,
                                  max_level=2)
    t = result.table
    assert result.stopped == "target" and t.layout.ndim == 4 and not t.is_isotropic
    wi, wo = sample_pairs(1 << 13, seed=3)
    err = cosine_weighted_rel_rmse(truth.eval(wi, wo), t.eval(wi, wo), wi[:, 2])
    assert err < 0.3 and 0.5 < result.estimates[-1] / err < 2.0

    def turn(w, a):
        return np.stack([np.cos(a) * w[:, 0] - np.sin(a) * w[:, 1], np.sin(a) * w[:, 0] + np.cos(a) * w[:, 1],
                         w[:, 2]], axis=-1)
    moved = np.abs(t.eval(turn(wi, 0.7), turn(wo, 0.7)) - t.eval(wi, wo)).max()
    assert moved > 0.01 * np.abs(truth.eval(wi, wo)).max()  # a turn about the normal changes it


def test_refine_plan_is_deterministic_and_stops_on_budget_and_depth():
    _, m1, r1 = offline(target=0.02)
    _, m2, r2 = offline(target=0.02)
    assert [getattr(m, "pose", None) for m in m1] == [getattr(m, "pose", None) for m in m2]
    np.testing.assert_array_equal(r1.table.values, r2.table.values)
    _, _, budget = offline(target=0.001, budget_readings=200)
    assert budget.stopped == "budget" and 200 <= budget.readings[-1] < r1.readings[-1]
    _, _, flat = offline(target=0.001, max_level=0)
    assert flat.stopped == "max_level" and flat.estimates == [] and len(flat.table.lattice) == 4 ** 3


def test_refine_plan_fills_blind_nodes_and_marks_them():
    blind_low = lambda p: np.where(p[:, 2] > 70 * DEG, "arm_collision", "")  # noqa: E731
    truth, msgs, result = offline(blind_reason=blind_low, target=0.08)
    t = result.table
    filled = t.status == FILLED
    assert filled.any() and (t.status == MEASURED).any()
    assert np.all(t.coords_of(np.flatnonzero(filled))[:, 1] > 70 * DEG)
    assert np.all(np.isfinite(t.values)) and np.all(t.values >= 0)
    poses = np.array([m.pose for m in msgs if isinstance(m, Measure)])
    assert np.all(poses[:, 2] <= 70 * DEG)


@pytest.mark.parametrize("kw, message", [
    ({"target": 0.0}, "target"), ({"target": float("nan")}, "target"), ({"safety": 2.0}, "safety"),
    ({"budget_readings": -1}, "budget_readings"), ({"budget_readings": True}, "budget_readings"),
    ({"layout": "iso4"}, "layout"), ({"base": (2, 2)}, "base"), ({"max_level": 40}, "max_level"),
])
def test_refine_plan_refuses_bad_arguments(kw, message):
    with pytest.raises(PlanError, match=message):
        next(refine_plan(**{"layout": "iso3", **kw}))


def test_refused_readings_after_the_base_grid_are_filled_not_fatal():
    """The runner sends None for a pose the instrument refuses; a whole refused round once
    set the table's channel count to 1 and ended the campaign."""
    truth = from_spec({**GGX_GOLD, "fresnel": {"conductor": {"material": "Au"}}})  # 3 channels
    assert truth.channels == 3
    layout = RefinedLayout("iso3", 85 * DEG)
    plan = refine_plan(layout, (2, 2, 2), target=0.05, max_level=3, blind_reason=never_blind, calibrate=False)
    grid = RefinedTable.empty(layout, (2, 2, 2), 3)
    base = {tuple(k) for k in pose_keys(grid.poses_of(np.arange(len(grid.lattice)))).tolist()}
    reply = None
    try:
        while True:  # the base grid's poses answered, every later one refused
            msg = plan.send(reply)
            reply = None
            if isinstance(msg, Measure):
                known = tuple(pose_keys(np.asarray(msg.pose))[0].tolist()) in base
                reply = truth.eval(*directions(np.asarray(msg.pose))) if known else None
    except StopIteration as stop:
        result = stop.value
    t = result.table
    assert t.channels == 3 and np.all(t.status[:27] == MEASURED) and np.any(t.status == FILLED)
    # a later node is measured only where it is a pose of the base grid (a pole node of another φd)
    later = pose_keys(t.poses_of(np.arange(27, len(t.lattice)))).tolist()
    assert np.array_equal(t.status[27:] == MEASURED, [tuple(k) in base for k in later])
    assert np.all(np.isfinite(t.values))


def test_refine_plan_with_every_base_pose_blind_says_so():
    with pytest.raises(PlanError, match="no reachable pose"):
        run_offline(refine_plan("iso3", blind_reason=lambda p: np.full(len(p), "arm_collision"),
                                calibrate=False), lambda p: [1.0])


def test_check_resolves_the_layout_from_the_sample_and_refuses_a_wrong_one(tmp_path):
    assert make_campaign(tmp_path, plan=SMALL).spec["plan"]["layout"] == "iso3"
    assert make_campaign(tmp_path, plan={"kind": "refine"}).spec["plan"]["layout"] == "iso3u"
    assert make_campaign(tmp_path, plan={"kind": "refine"}, sample=ANISO).spec["plan"]["layout"] == "aniso4"
    cases = [({"kind": "refine", "layout": "iso3"}, ANISO, "assumes an isotropic sample"),
             ({"kind": "refine", "layout": "aniso4", "bilateral": True}, GGX_GOLD, "only the iso3 layout"),
             ({"kind": "refine", "base": [2, 2]}, GGX_GOLD, "has 3 axes"),
             ({"kind": "refine", "layout": "iso5"}, GGX_GOLD, "layout"),
             ({"kind": "refine", "layout": "aniso4", "base": [16, 16, 16, 16], "max_level": 12}, ANISO,
              "more lattice nodes than int64 keys hold"),
             ({"kind": "refine", "layout": "aniso4", "base": [64, 64, 64, 64], "max_level": 0}, ANISO,
              "16,777,216 root cells; at most"),
             ({"kind": "refine", "target": -1.0}, GGX_GOLD, "target")]
    for plan, sample, message in cases:
        with pytest.raises(CampaignFileError, match=message):
            make_campaign(tmp_path, plan=plan, sample=sample)


def test_refine_campaign_pauses_resumes_stores_and_queries(tmp_path, capsys):
    clean = make_campaign(tmp_path, "clean", plan=SMALL)
    ref = run_campaign(clean, progress=False)
    table = load_refined(clean.output)
    assert ref.group == "refined" and isinstance(table, RefinedTable) and table.layout.name == "iso3"
    assert ref.error < 0.1 and ref.valid_cells == int(np.sum(table.status == MEASURED))
    assert any("estimated error" in n for n in ref.notes)

    camp = make_campaign(tmp_path, "paused", plan=SMALL)
    stop = threading.Event()
    first = run_campaign(camp, stop=stop, progress=StopAfter(stop, 100))  # inside a refinement round
    assert first.paused and 100 <= first.readings < ref.readings
    second = run_campaign(camp, resume=True, progress=False)
    assert not second.paused and second.replayed == first.readings and second.readings == ref.readings
    with CampaignReader(str(camp.output)) as r:
        rows = r.readings()
    meas = rows[(rows["flags"] & FLAG_CALIBRATION) == 0]
    assert max(Counter(pose_key(p) for p in meas["commanded"]).values()) == 1
    back = load_refined(camp.output)
    for key in ("lattice", "status", "child", "split", "corners"):
        np.testing.assert_array_equal(getattr(back, key), getattr(table, key))
    wi, wo = sample_pairs(4096)
    np.testing.assert_allclose(back.eval(wi, wo), table.eval(wi, wo), rtol=1e-12, atol=0.0)

    capsys.readouterr()
    assert main(["query", str(camp.output), "--wi-deg", "30,0", "--wo-deg", "30,180"]) == 0
    printed = float(capsys.readouterr().out.split(":")[1].split()[0])
    wi, wo = directions(np.array([30 * DEG, 0.0, 30 * DEG, math.pi]))
    assert printed == pytest.approx(float(back.eval(wi, wo)[0]), rel=1e-5)
    assert main(["info", str(camp.output)]) == 0
    assert "refined measured iso3 tree" in capsys.readouterr().out
    assert main(["query", str(camp.output), "--wi-deg", "30,0", "--wo-deg", "30,180", "--method", "linear"]) == 2
    assert "--method" in capsys.readouterr().err


def test_study_acquire_returns_the_refined_table():
    truth = from_spec(GGX_GOLD)
    plan = {**SMALL, "layout": "iso3", "safety": 0.8, "budget_readings": 0, "theta_max_deg": 84.0,
            "order": "plan", "batch_size": 64}
    got = acquire(truth, plan, {"table": "measured"}, 0.05, seed=1)
    assert isinstance(got.table, RefinedTable) and got.readings > 8 and got.instrument_s > got.motion_s > 0
    wi, wo = sample_pairs(4096, seed=2)
    assert cosine_weighted_rel_rmse(truth.eval(wi, wo), got.table.eval(wi, wo), wi[:, 2]) < 0.12
