"""``gonio study``: the small preset's artefacts, the Pareto front, and consistent metrics."""

from __future__ import annotations

import csv
import json
import math
import pathlib
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gonio.cli import main
from gonio_study_helpers import tiny_spec
from gonio.study import campaign_plan, run_study
from gonio.study.plots import pareto_front
from gonio.study.spec import PRESETS, SAMPLE_PRESETS, StudyError, check_study, sample_spec

ROOT = pathlib.Path(__file__).resolve().parents[2]
RGL = ROOT.parent / "shared" / "data" / "measured" / "rgl"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FILES = ("study.csv", "study.md", "error_vs_instrument_time.png", "error_vs_bytes.png", "study_spec.json")


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """The small preset on the GGX gold sample, run once through the command line (on its default,
    an embedded local cluster, of 2 worker processes whatever the machine's size)."""
    out = tmp_path_factory.mktemp("study")
    start = time.perf_counter()
    status = main(["study", "--sample", "gold-ggx", "--out", str(out), "--small", "--quiet", "--workers", "2"])
    wall = time.perf_counter() - start
    with open(out / "study.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return status, wall, out, rows


def _f(row, key):
    return float(row[key])


def _select(rows, **fixed):
    return [r for r in rows if all(r[k] == str(v) for k, v in fixed.items())]


def test_small_study_runs_quickly_and_writes_every_artefact(small):
    status, wall, out, rows = small
    assert status == 0
    assert wall < 120.0, f"small study took {wall:.0f} s (CI budget 2 min)"
    for name in FILES:
        assert (out / name).stat().st_size > 0, name
    for name in FILES[2:4]:
        assert (out / name).read_bytes()[:8] == PNG_MAGIC
    ran = json.loads((out / "study_spec.json").read_text())
    assert ran["preset"] == "small" and ran["queries"] == PRESETS["small"]["queries"]
    md = (out / "study.md").read_text()
    assert md.startswith("# Study: gold-ggx") and "| plan |" in md and "yes" in md


def test_csv_has_one_row_per_point_and_every_column(small):
    _, _, _, rows = small
    spec = check_study({"sample": "gold-ggx"})
    # grid tables: every grid codec x method; a refine tree: one point; a warped table: itself and its codes
    grid_codecs = [c for c in spec["codecs"] if c["codec"] != "warped-codes"]
    per_plan = {"refine": 1, "warped": 1 + len(spec["codecs"]) - len(grid_codecs)}
    per_grid = sum(1 if c["codec"] == "fit" else len(spec["methods"]) for c in grid_codecs) + len(spec["methods"])
    runs = len(spec["resolutions"]) * len(spec["integration_s"])
    assert len(rows) == runs * sum(per_plan.get(p, per_grid) for p in spec["plans"])
    for col in ("instrument_s", "acquire_wall_s", "encode_wall_s", "query_wall_s", "queries_timed",
                "query_s_per_1e6", "bytes", "cos_rel_rmse", "log_rmse", "max_rel_error", "albedo_error",
                "scene_cos_rel_rmse", "pareto_time", "pareto_bytes"):
        assert col in rows[0], col
    assert all(int(r["queries_timed"]) == PRESETS["small"]["queries"] for r in rows)
    assert any(r["pareto_time"] == "True" for r in rows) and any(r["pareto_bytes"] == "True" for r in rows)


def test_lossless_error_equals_the_uncompressed_error(small):
    rows = small[3]
    for r in _select(rows, codec="lossless"):
        base = _select(rows, plan=r["plan"], resolution=r["resolution"], integration_s=r["integration_s"],
                       method=r["method"], codec="none")
        assert len(base) == 1
        for metric in ("cos_rel_rmse", "log_rmse", "max_rel_error", "albedo_error"):
            assert _f(r, metric) == _f(base[0], metric)
        assert int(r["bytes"]) < int(base[0]["bytes"])


def test_more_readings_lower_error_and_noise_does_not_move_it(small):
    rows = small[3]
    for plan in ("full", "reduced"):
        for t in PRESETS["small"]["integration_s"]:
            coarse, fine = (_select(rows, plan=plan, resolution=n, integration_s=t, codec="none", method="linear")[0]
                            for n in (4, 8))
            assert int(fine["readings"]) > int(coarse["readings"])
            assert _f(fine, "cos_rel_rmse") < _f(coarse, "cos_rel_rmse")
        # lower noise (longer integration) never raises the error beyond the noise (~1e-4 relative)
        short, long_ = (_select(rows, plan=plan, resolution=8, integration_s=t, codec="none", method="linear")[0]
                        for t in PRESETS["small"]["integration_s"])
        assert _f(long_, "cos_rel_rmse") <= _f(short, "cos_rel_rmse") + 1e-3


def test_reduced_plan_halves_the_readings_at_the_same_error(small):
    rows = small[3]
    full, reduced = (_select(rows, plan=p, resolution=8, integration_s=0.01, codec="none", method="linear")[0]
                     for p in ("full", "reduced"))
    assert int(reduced["readings"]) * 2 == int(full["readings"])
    assert _f(reduced, "instrument_s") < 0.6 * _f(full, "instrument_s")
    assert math.isclose(_f(reduced, "cos_rel_rmse"), _f(full, "cos_rel_rmse"), rel_tol=0.02)


def test_instrument_time_covers_motion_and_integration(small):
    for r in small[3]:
        t_int, n = _f(r, "integration_s"), int(r["readings"])
        assert _f(r, "instrument_s") >= _f(r, "motion_s") + n * t_int
        assert math.isclose(_f(r, "instrument_h") * 3600.0, _f(r, "instrument_s"))


def test_pareto_front_on_hand_made_points():
    cost = [1.0, 2.0, 3.0, 2.0, 4.0, 1.0, 5.0, np.nan, 3.0]
    error = [0.9, 0.5, 0.5, 0.6, 0.1, 0.95, 0.1, 0.0, 0.2]
    # (1, .9) front; (2, .5) front; (3, .5) dominated by (2, .5); (2, .6) dominated; (4, .1) front;
    # (1, .95) dominated by (1, .9); (5, .1) dominated by (4, .1); NaN never; (3, .2) front
    assert pareto_front(cost, error).tolist() == [True, True, False, False, True, False, False, False, True]
    assert pareto_front([1.0, 1.0], [0.5, 0.5]).tolist() == [True, True]  # exact duplicates both kept
    assert pareto_front([], []).tolist() == []


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 20), st.integers(0, 20)), min_size=1, max_size=30))
def test_pareto_front_is_exactly_the_undominated_points(points):
    c, e = (np.array(v, dtype=float) for v in zip(*points))
    front = pareto_front(c, e)
    for k in range(len(c)):
        dominated = np.any((c <= c[k]) & (e <= e[k]) & ((c < c[k]) | (e < e[k])))
        assert front[k] == (not dominated)
    assert front.any()  # a finite set always has a front


@pytest.mark.parametrize("spec, key", [
    ({"sample": "gold-ggx", "resolutions": [4, 1]}, "study.resolutions[1]"),
    ({"sample": "gold-ggx", "plans": ["full", "spiral"]}, "study.plans[1]"),
    ({"sample": "gold-ggx", "integration_s": []}, "study.integration_s"),
    ({"sample": "gold-ggx", "codecs": [{"codec": "zip"}]}, "study.codecs[0]"),
    ({"sample": "gold-ggx", "methods": ["spline"]}, "study.methods[0]"),
    ({"sample": "gold-ggx", "preset": "huge"}, "study.preset"),
    ({"sample": "gold-ggx", "resolution": [4]}, "study.resolution"),
    ({"sample": "no-such-material"}, "study.sample"),
    ({}, "study.sample"),
])
def test_bad_spec_names_the_key(spec, key, tmp_path):
    with pytest.raises(StudyError, match=key.replace("[", r"\[").replace("]", r"\]")):
        run_study({"out": str(tmp_path), **spec})


def test_cli_help_and_exit_statuses(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["study", "--help"])
    assert exc.value.code == 0 and "usage: gonio study" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text('[study]\nsample = "gold-ggx"\nplans = ["full", "nope"]\n')
    assert main(["study", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "study.plans[1]" in capsys.readouterr().err
    assert main(["study", "--sample", "no-such-material", "--out", str(tmp_path / "o")]) == 2


def test_every_plan_kind_builds_a_campaign_plan():
    for kind in PRESETS["small"]["plans"]:
        if kind in ("refine", "warped"):
            continue
        plan, output = campaign_plan(kind, 4)
        shape = plan["shape"] if kind == "scene" else output["shape"]  # a scene plan measures its own layout
        assert plan["kind"] in ("half_diff", "adaptive", "scene") and shape == [4, 4, 8]
    plan, _ = campaign_plan("refine", 16)
    assert plan["kind"] == "refine" and plan["target"] == pytest.approx(0.02) and plan["layout"] == "iso3"
    assert campaign_plan("refine", 8, reciprocal=False, isotropic=False)[0]["layout"] == "aniso4"
    plan, _ = campaign_plan("warped", 8)
    assert (plan["kind"], plan["resolution"], plan["n_theta_i"], plan["theta_max_deg"]) == ("warped", 8, 4, 80.0)
    plan, output = campaign_plan("grid4", 6, reciprocal=False)
    assert (plan["kind"], plan["n_theta"], plan["n_phi"], plan["reciprocal"], plan["isotropic"]) == (
        "grid", 6, 24, False, True) and output["param"] == "auto"


def test_small_study_sweeps_the_refine_plan_and_summarizes_hours(small):
    _, _, out, rows = small
    refine = [r for r in rows if r["plan"] == "refine"]
    assert refine and {r["codec"] for r in refine} == {"none"} and all(r["method"] == "-" for r in refine)
    by_n = {int(r["resolution"]): float(r["cos_rel_rmse"]) for r in refine}
    assert by_n[8] < by_n[4] < 0.1  # targets 8 % and 4 %: the finer target gives the smaller error
    md = (out / "study.md").read_text()
    assert "5 %, tables only (no analytic fit): best" in md and "reduced grid" in md
    warped = [r for r in rows if r["plan"] == "warped"]
    assert {r["codec"] for r in warped} == {"none", "warped-codes step=0.0625"}
    for n in (4, 8):  # the codes cost a few hundred bytes, against tens of KB of float32 VNDF and values
        raw, codes = (next(r for r in warped if r["resolution"] == str(n) and r["codec"] == c)
                      for c in ("none", "warped-codes step=0.0625"))
        assert int(codes["bytes"]) < int(raw["bytes"]) / 20
        assert abs(float(codes["cos_rel_rmse"]) - float(raw["cos_rel_rmse"])) < 0.02


@pytest.mark.skipif(not (RGL / "colodur_napoli_4f_rgb.bsdf").is_file(), reason="RGL data not present")
def test_measured_rgl_paint_is_a_first_class_sample(tmp_path):
    result = run_study(tiny_spec(tmp_path, sample="colodur_napoli_4f_rgb"))
    assert [r["codec"] for r in result.rows] == ["none", "lossless"]
    assert result.rows[0]["cos_rel_rmse"] == result.rows[1]["cos_rel_rmse"] < 1.0
    assert all(p.is_file() for p in result.files.values())


def test_csv_round_trip_cheapest_point_and_front_comparison(small, tmp_path):
    from gonio.study.plots import cheapest, main as plots_main, read_csv

    rows = read_csv(small[2] / "study.csv")
    assert len(rows) == len(small[3]) and isinstance(rows[0]["cos_rel_rmse"], float)
    best = cheapest(rows, 0.2)
    assert best is not None and best["cos_rel_rmse"] <= 0.2
    assert all(r["instrument_s"] >= best["instrument_s"] for r in rows if r["cos_rel_rmse"] <= 0.2)
    assert cheapest(rows, -1.0) is None
    out = tmp_path / "fronts.png"
    assert plots_main([str(small[2] / "study.csv"), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == PNG_MAGIC


@pytest.mark.parametrize("name", sorted(SAMPLE_PRESETS))
def test_every_sample_preset_builds_and_evaluates(name):
    from sim.brdf import from_spec

    brdf = from_spec(sample_spec(name))
    f = brdf.eval([0.0, 0.6, 0.8], [0.0, -0.6, 0.8])
    assert f.shape == (brdf.channels,) and np.all(np.isfinite(f)) and np.all(f > 0)


def test_a_warped_plan_on_a_diffuse_sample_is_skipped_and_said_so(tmp_path):
    said = []
    result = run_study(tiny_spec(tmp_path, sample="lambertian", plans=["reduced", "warped"]), progress=said.append)
    assert {r["plan"] for r in result.rows} == {"reduced"}
    assert any(line.startswith("warped n=4") and "skipped" in line and "no usable lobe" in line for line in said)


def test_the_detector_aperture_is_swept_and_named_in_every_point(tmp_path):
    result = run_study(tiny_spec(tmp_path, apertures_deg=[0.0, 0.25]))
    by = {r["aperture_deg"]: r for r in result.rows if r["codec"] == "none"}
    assert sorted(by) == pytest.approx([0.25, 0.5])
    assert by[min(by)]["readings"] == by[max(by)]["readings"]  # the same plan, another instrument
    assert by[min(by)]["cos_rel_rmse"] != by[max(by)]["cos_rel_rmse"]
    with pytest.raises(StudyError, match=r"apertures_deg\[0\]: must be a number in \[0, 10\] deg"):
        check_study({"sample": "gold-ggx", "apertures_deg": [-1.0]})
