"""End-to-end campaigns through the pty mock: accuracy, instrument time, reductions, scenes, faults.

Every campaign here runs the real stack: plan -> runner -> Gonioreflectometer -> drivers ->
pty -> mock firmware -> simulated instrument, with the log in HDF5 and the table gridded.
Grids are small and the mock runs at time scale 0 so the module stays well under a minute.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import tables
from gonio.campaign import run_campaign
from gonio.campaign.plan import calibrated_rows, calibration_groups
from gonio.errors import CampaignFileError
from gonio.schedule.motion import MotionModel
from gonio.plans import Symmetry, cover, expected_count
from gonio.poses import directions
from gonio.scene import parse_scene
from gonio_campaign_helpers import GGX_GOLD, error_bound, make_campaign, watchdog  # noqa: F401
from sim.instrument import InstrumentConfig
from tables.metrics import cosine_weighted_rel_rmse
from tables.store import FLAG_BLIND, FLAG_CALIBRATION, CampaignReader


def _rows(path):
    with CampaignReader(path) as r:
        return r.readings()


def _calibration_rel(rows) -> float:
    from gonio.instrument import calibration_factor

    (group,) = calibration_groups(rows)
    factor, unc = calibration_factor(1.0, group["value"], group["uncertainty"])
    return float(np.max(unc / factor))


def _measured(rows, reference):
    meas = calibrated_rows(rows, reference)
    return meas[(meas["flags"] & FLAG_BLIND) == 0]


@pytest.fixture(scope="module")
def ggx_run(tmp_path_factory):
    """One isotropic half/difference campaign on a GGX gold conductor (shared by two tests)."""
    tmp = tmp_path_factory.mktemp("ggx")
    # A generous reply timeout: on a loaded machine a slow reply would otherwise make the
    # driver re-trigger a reading, which really costs instrument time but is not what the
    # time-accounting test below models.
    campaign = make_campaign(tmp, "ggx", plan={"kind": "half_diff", "n_theta_h": 6, "n_theta_d": 6, "n_phi_d": 6},
                             instrument={"timeout_s": 10.0})
    summary = run_campaign(campaign, progress=False)
    return campaign, summary, _rows(campaign.output)


def test_isotropic_ggx_conductor_error_within_noise_and_resolution(ggx_run):
    """The table's error against the sample's eval stays below a bound derived from the instrument.

    The half/difference plan measures exactly the table's cell centres (commanded poses ==
    nodes), so each valid cell holds one calibrated reading and its error is that reading's.
    Where the beam footprint fits in the detector's field of view (r_beam / cos θ <= r_fov
    for θi and, by reciprocity of the geometry, θo: θ <= 78° for 2 mm and 10 mm), a reading
    at commanded pose p differs from f(p) by at most (per channel, ``gonio_campaign_helpers.error_bound``)

        Δ(p) = 3 σ(p)                                   detector shot/read + monitor noise
             + ‖f(p + δ e_a) - f(p)‖_a                  pose error δ = tilt 0.02° + 3 x 0.01°
                                                        repeatability + 0.005° backlash + encoder
             + Σ_a |Δ²_a f| / 8 at r = 0.5° and 0.1°    mean over the aperture / beam cones
                                                        (uniform disk: E[x²] = r²/4 per axis)
             + (3 u_k + t) f(p)                         calibration: noise u_k, and the tilt t
                                                        seen by the reference at 0/45

    so every such cell is within Δ(p), and the cosine-weighted relative RMSE over them is at
    most E_max = ‖Δ cosθi‖ / ‖f cosθi‖.  For this sample E_max is well under 1 %, so a
    mis-mapped cell (a wrong θd or φd costs tens of percent) fails the test.  At grazing
    angles the footprint, r_beam / cos θ long, overfills the field of view (a pose-dependent
    systematic a real instrument has too): at least min(1, cos θ r_fov / r_beam) of it is
    seen along its long axis, per direction, so those cells may read low by up to
    1 - min(1, cos θi r_fov/r_beam) min(1, cos θo r_fov/r_beam) more.
    """
    campaign, summary, rows = ggx_run
    truth = campaign.sample
    cfg = InstrumentConfig()
    meas = _measured(rows, _reference(campaign))
    wi, wo = directions(meas["commanded"])
    f = truth.eval(wi, wo)
    bound = error_bound(truth, meas, _calibration_rel(rows))
    grazing = cfg.source.beam_radius / cfg.detector.fov_radius  # cos θ below which the footprint overfills
    inside = (wi[:, 2] >= grazing) & (wo[:, 2] >= grazing)
    w = wi[:, 2:3]
    err = cosine_weighted_rel_rmse(f[inside], meas["value"][inside], wi[inside, 2])
    e_max = float(np.sqrt(np.sum((bound[inside] * w[inside]) ** 2) / np.sum((f[inside] * w[inside]) ** 2)))
    assert np.count_nonzero(inside) > 0.8 * len(inside)
    assert np.all(np.abs(meas["value"] - f)[inside] <= bound[inside])
    assert err <= e_max, f"error {err:.4%} above the derived bound {e_max:.4%}"
    assert e_max < 0.01, f"bound {e_max:.3%} too loose to mean anything"
    seen = np.minimum(1, wi[:, 2:3] / grazing) * np.minimum(1, wo[:, 2:3] / grazing)  # footprint fraction in view
    assert np.all(np.abs(meas["value"] - f) <= (1 - seen) * f + bound)
    # the table holds exactly these readings at its nodes, and the summary's error is theirs
    table = tables.open(campaign.output)["measured"]
    assert summary.valid_cells == summary.readings - summary.blind.get("refused", 0)
    assert np.allclose(table.eval(wi, wo), meas["value"], rtol=1e-7, atol=0)  # stored as float32
    # the summary's error is against the sample at pairs drawn apart from the grid; at the
    # nodes (a labelled note) it is the readings' own, up to the float32 table's rounding
    from gonio.campaign.plan import sample_error

    assert summary.error == sample_error(table, truth, campaign.spec["seed"])
    at_nodes = cosine_weighted_rel_rmse(f, meas["value"], wi[:, 2])
    assert any(line.startswith("at the nodes") and f"{100 * at_nodes:.3f} %" in line for line in summary.notes)


def _reference(campaign):
    from gonio.mockrig import start_mock

    with start_mock(campaign.sample) as rig:
        return rig.reference_fr()


def test_instrument_time_is_modelled_move_settle_and_integration(ggx_run):
    """Summary instrument time = Σ modelled moves + settling + integrations between readings.

    Between consecutive readings k-1, k (calibration included) the instrument spends the
    move c(p_{k-1}, p_k) (concurrent trapezoidal axes plus settling, ``gonio.schedule.motion``) and
    reading k-1's integration, read-out and range changes; the summary runs from the first
    reading's start to the end of the last integration.
    """
    campaign, summary, rows = ggx_run
    cfg = InstrumentConfig()
    det = cfg.detector
    live = rows[np.isfinite(rows["value"][:, 0])]  # every reading taken (calibration included)
    steps = np.round(live["commanded"] * 1e6) / 1e6  # the controller moves in whole µrad steps
    moves = MotionModel.from_config(cfg).move_times(steps[:-1], steps[1:])
    tau = campaign.spec["detector"]["integration_time_s"]
    ranges = np.abs(np.diff(live["range"].astype(float))) * det.range_change_time
    expected = moves.sum() + (len(live) - 1) * (tau + det.readout_time) + ranges.sum() + tau
    assert summary.instrument_time_s == pytest.approx(expected, rel=1e-6, abs=1e-6)
    gaps = np.diff(live["t_instrument"])
    assert np.allclose(gaps, moves + tau + det.readout_time + ranges, rtol=1e-9, atol=1e-9)


def _cell_bound(campaign, a, b, delta: float) -> np.ndarray:
    """|a - b| allowed per valid cell of two tables of the same sample: 4 σ of the difference,
    twice the effect of a pose error ``delta`` (rad) and both calibrations' 3 u_k noise."""
    from gonio.poses import from_directions
    from gonio_campaign_helpers import perturbation

    mask = np.asarray(a.mask)
    wi, wo = a.param.directions(a.param.node_coords())
    d_pose, _ = perturbation(campaign.sample, from_directions(wi[mask], wo[mask]), delta)
    sa, sb = np.asarray(a.uncertainty)[mask], np.asarray(b.uncertainty)[mask]
    return 4 * np.sqrt(sa**2 + sb**2) + 2 * d_pose


def test_reductions_drop_readings_by_the_burnside_factor(tmp_path):
    """Reciprocity + isotropy: planned poses drop from (n_t n_φ)² to the orbit count, error stays.

    The reduced table fills every cell of an orbit with its one reading; it matches the full
    table cell by cell within the noise of two readings and twice the pose error of the
    stages *including* the sample tilt (a tilted sample is not exactly isotropic: rotating a
    pose about the instrument's axis moves it by up to 2 x tilt relative to the sample).
    """
    n_t, n_p = 3, 6
    grid = {"kind": "grid", "n_theta": n_t, "n_phi": n_p}
    full_c = make_campaign(tmp_path, "full", plan=grid)
    full = run_campaign(full_c, progress=False)
    red_c = make_campaign(tmp_path, "red", plan={**grid, "reciprocal": True, "isotropic": True})
    red = run_campaign(red_c, progress=False)
    planned = lambda s: s.readings + sum(v for k, v in s.blind.items() if k != "refused")  # noqa: E731
    orbits = expected_count(n_t, n_p, Symmetry(reciprocal=True, isotropic=True))
    assert planned(full) == (n_t * n_p) ** 2
    assert planned(red) == orbits
    assert red.readings < full.readings / 10
    assert red.valid_cells >= full.valid_cells  # symmetric images fill the cells left out
    a, b = tables.open(full_c.output)["measured"], tables.open(red_c.output)["measured"]
    mask = np.asarray(a.mask)
    assert np.all(np.asarray(b.mask)[mask])
    cfg = InstrumentConfig()
    stage = cfg.light_theta
    delta = 2 * cfg.sample_tilt + 3 * stage.repeatability + stage.backlash + stage.encoder_resolution
    allowed = _cell_bound(full_c, a, b, delta)
    u = _calibration_rel(_rows(full_c.output)) + _calibration_rel(_rows(red_c.output))
    va, vb = np.asarray(a.values)[mask], np.asarray(b.values)[mask]
    allowed = allowed + 3 * u * np.abs(va)
    assert np.all(np.abs(va - vb) <= allowed), np.max(np.abs(va - vb) / allowed)
    wi, _ = a.param.directions(a.param.node_coords())
    slack = float(np.linalg.norm(allowed * wi[mask][:, 2:3]) / np.linalg.norm(va * wi[mask][:, 2:3]))
    assert red.error <= full.error + slack, (red.error, full.error, slack)


def test_scene_plan_measures_the_corners_of_every_query_through_the_pty(tmp_path):
    """Through the pty drivers a scene campaign measures the interpolation corners of its
    queries (those the instrument can take), and its table is valid exactly there."""
    from sim.instrument import reachable
    from tables.support import support

    scene = {"tolerance_deg": 8.0, "isotropic": True, "reciprocal": True, "camera": {"position": [0.0, 0.0, 5.0]},
             "lights": [{"position": [3.0, 0.0, 4.0]}], "objects": [{"shape": "sphere", "samples": 300}]}
    campaign = make_campaign(tmp_path, "scene", plan={"kind": "scene", "scene": scene})
    coverage = cover(parse_scene(scene))
    assert coverage.fraction < 0.1
    summary = run_campaign(campaign, progress=False)
    ok = reachable(coverage.poses)
    assert summary.readings == int(ok.sum())
    table = tables.open(campaign.output)["measured"]
    assert table.param.shape == coverage.param.shape
    np.testing.assert_array_equal(np.flatnonzero(np.asarray(table.mask).reshape(-1)), np.sort(coverage.cells[ok]))
    wi, wo = directions(coverage.queries)
    full = np.all(coverage.corners >= 0, axis=1) & np.all(ok[np.maximum(coverage.corners, 0)], axis=1)
    np.testing.assert_array_equal(support(table, wi, wo).measured, full)
    f, g = campaign.sample.eval(wi, wo), table.eval(wi, wo)
    assert cosine_weighted_rel_rmse(f[full], g[full], wi[full, 2]) < 0.02
    assert summary.reading_error < 0.02


def test_faults_campaign_completes_and_matches_fault_free(tmp_path):
    """With line, device and detector faults injected the table equals the fault-free one within noise.

    Both runs use the same seed, but a fault-free run and a faulty one draw different noise
    (retries take readings and moves of their own) and re-homing re-draws the stages'
    positioning errors.  Each cell of the two tables may thus differ by 4 σ of the
    difference of two readings, twice the effect of the stages' random pose error
    (3 x repeatability + backlash + encoder step; the sample tilt is common) and both
    calibrations' 3 u_k noise; the cone averaging and everything systematic is common.
    """
    plan = {"kind": "half_diff", "n_theta_h": 4, "n_theta_d": 4, "n_phi_d": 4}
    clean_c = make_campaign(tmp_path, "clean", plan=plan)
    faults = {"motion": {"drop": 0.03, "corrupt": 0.02, "stall": 0.03, "reset": 0.005, "seed": 1},
              "detector": {"drop": 0.03, "corrupt": 0.02, "saturate": 0.05, "reset": 0.01, "seed": 2},
              "lamp": {"drop": 0.05, "seed": 3}}
    faulty_c = make_campaign(tmp_path, "faulty", plan=plan,
                             instrument={"timeout_s": 0.2, "mock": {"faults": faults}})
    clean = run_campaign(clean_c, progress=False)
    faulty = run_campaign(faulty_c, progress=False)
    assert faulty.recoveries, "no fault was injected"
    assert faulty.readings == clean.readings and faulty.valid_cells == clean.valid_cells
    a, b = tables.open(clean_c.output)["measured"], tables.open(faulty_c.output)["measured"]
    assert np.array_equal(np.asarray(a.mask), np.asarray(b.mask))
    mask = np.asarray(a.mask)
    va, vb = np.asarray(a.values)[mask], np.asarray(b.values)[mask]
    stage = InstrumentConfig().light_theta
    u = _calibration_rel(_rows(clean_c.output)) + _calibration_rel(_rows(faulty_c.output))
    delta = 3 * stage.repeatability + stage.backlash + stage.encoder_resolution
    allowed = _cell_bound(clean_c, a, b, delta) + 3 * u * np.abs(va)
    assert np.all(np.abs(va - vb) <= allowed), np.max(np.abs(va - vb) / allowed)
    assert np.max(np.abs(va - vb) / np.abs(va)) < 0.01


def test_campaign_on_named_ports_as_on_hardware(tmp_path):
    """``[instrument] ports`` drives whatever serves them (here a mock, as ``gonio mock`` would)."""
    from drivers.mock import serve
    from gonio.campaign.file import check_campaign
    from sim.brdf import from_spec
    from gonio_campaign_helpers import GGX_GOLD

    with serve(from_spec(GGX_GOLD), seed=4) as server:
        doc = {"instrument": {"ports": {k: server.ports[k] for k in ("motion", "detector", "lamp")}},
               "sample": GGX_GOLD,
               "plan": {"kind": "in_plane", "theta_i_deg": [30.0], "theta_o_deg": [10.0, 30.0, 50.0]},
               "calibration": {"reference": "none"}, "output": {"file": "ports.h5"}}
        campaign = check_campaign(doc, tmp_path / "ports.toml")
        assert not campaign.uses_mock
        summary = run_campaign(campaign, progress=False)
        assert not server.errors
    assert summary.readings == 3 and not summary.blind
    # uncalibrated: the detector's 2 % responsivity error shows, nothing else
    assert summary.reading_error == pytest.approx(0.02, abs=0.01)


def test_the_mock_takes_the_campaigns_cones(tmp_path):
    """[instrument.mock] divergence_deg / aperture_deg set the mock's cones: on a sharp lobe
    narrower cones smear the readings less (noise-free instrument: the smear alone)."""
    from gonio.mockrig import mock_config

    sharp = {**GGX_GOLD, "alpha": 0.05}
    errors = {}
    for label, cones in (("default", {}), ("narrow", {"divergence_deg": 0.05, "aperture_deg": 0.25})):
        camp = make_campaign(tmp_path, label, sample=sharp, instrument={"mock": {"ideal": True, **cones}})
        errors[label] = run_campaign(camp, progress=False).reading_error
    assert 0.0 < errors["narrow"] < 0.5 * errors["default"]
    cfg = mock_config({"aperture_deg": 0.25})
    assert cfg.detector.aperture_half_angle == pytest.approx(math.radians(0.25))
    assert cfg.source.divergence == mock_config({}).source.divergence
    with pytest.raises(CampaignFileError, match="aperture_deg"):
        make_campaign(tmp_path, "bad", instrument={"mock": {"aperture_deg": -1.0}})
