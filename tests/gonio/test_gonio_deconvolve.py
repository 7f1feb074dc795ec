"""``[output] deconvolve`` and the study's ``deconvolve`` key: the cones divided out of campaign tables."""

from __future__ import annotations

import h5py
import pytest

from gonio.campaign import run_campaign
from gonio.errors import CampaignFileError
from gonio.study import run_study
from gonio.study.spec import StudyError, check_study
from gonio_campaign_helpers import make_campaign
from tables.deconvolve import HOW
from tables.refined.store import load_refined
from tables import read_table

SMALL = {"kind": "refine", "bilateral": True, "base": [2, 2, 2], "max_level": 3, "target": 0.1}
WIDE = {"mock": {"divergence_deg": 1.0, "aperture_deg": 3.0}}


def test_a_refine_campaign_stores_its_deconvolved_tree_and_says_how(tmp_path):
    raw = run_campaign(make_campaign(tmp_path, "raw", plan=SMALL, instrument=WIDE), progress=False)
    camp = make_campaign(tmp_path, "dec", plan=SMALL, instrument=WIDE, output={"file": "dec.h5", "deconvolve": True})
    got = run_campaign(camp, progress=False)
    assert got.readings == raw.readings  # the same plan; only the stored values differ
    line = next(n for n in got.notes if n.startswith("deconvolution"))
    assert "cones 1° / 3°" in line and "error against the sample" in line
    assert got.error < raw.error, (got.error, raw.error)
    prov = load_refined(camp.output).provenance["deconvolution"]
    assert prov["how"] == HOW and prov["aperture_deg"] == pytest.approx(3.0) and prov["iterations"] == 1


def test_a_gridded_campaign_is_deconvolved_too(tmp_path):
    camp = make_campaign(tmp_path, instrument=WIDE, output={"file": "c.h5", "deconvolve": True})
    got = run_campaign(camp, progress=False)
    assert any(n.startswith("deconvolution") for n in got.notes)
    with h5py.File(camp.output, "r") as f:
        table = read_table(f, "measured")
    assert table.provenance["deconvolution"]["beam_deg"] == pytest.approx(1.0)


@pytest.mark.parametrize("plan, output, message", [
    (SMALL, {"deconvolve": 1}, "campaign.output.deconvolve"),
    ({"kind": "adaptive", "theta_i_deg": [30.0]}, {"deconvolve": True},
     "campaign.output.deconvolve: the 'adaptive' plan's table is not made of its readings"),
    ({"kind": "half_diff", "n_theta_h": 4, "n_theta_d": 4, "n_phi_d": 4}, {"deconvolve": True, "param": "spherical4"},
     "kernel-gridded"),
])
def test_deconvolve_where_it_cannot_apply_is_refused_before_any_reading(tmp_path, plan, output, message):
    with pytest.raises(CampaignFileError, match=message):
        make_campaign(tmp_path, plan=plan, output={"file": "c.h5", **output})


def test_the_study_shows_each_table_with_and_without_the_deconvolution(tmp_path):
    result = run_study({"sample": "gold-ggx", "out": str(tmp_path), "resolutions": [4],
                        "plans": ["reduced", "adaptive"], "integration_s": [0.01], "apertures_deg": [3.0],
                        "deconvolve": [False, True], "codecs": [{"codec": "lossless"}], "methods": ["linear"],
                        "queries": 1000})
    seen = {(r["plan"], r["deconvolved"]) for r in result.rows}
    assert seen == {("reduced", False), ("reduced", True), ("adaptive", False)}  # adaptive: kernel-gridded
    by = {r["deconvolved"]: r for r in result.rows if r["plan"] == "reduced" and r["codec"] == "none"}
    assert by[True]["deconvolve_wall_s"] > 0.0 == by[False]["deconvolve_wall_s"]
    assert by[True]["readings"] == by[False]["readings"] and by[True]["cos_rel_rmse"] != by[False]["cos_rel_rmse"]
    assert "deconvolved" in (tmp_path / "study.csv").read_text().splitlines()[0]
    with pytest.raises(StudyError, match=r"study\.deconvolve\[1\]: must be true or false"):
        check_study({"sample": "gold-ggx", "deconvolve": [False, "yes"]})
    assert check_study({"sample": "gold-ggx"})["deconvolve"] == [False]
