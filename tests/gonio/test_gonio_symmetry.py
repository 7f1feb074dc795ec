"""A half/difference campaign folds φd by reciprocity only when its sample declares it."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest

from gonio.campaign.file import check_campaign
from gonio.campaign.plan import build_plan, symmetry_of, table_param
from gonio.errors import CampaignFileError
from gonio.plans import half_diff_poses

RGL = pathlib.Path(__file__).resolve().parents[3] / "shared" / "data" / "measured" / "rgl" / "paper_white_rgb.bsdf"
GOLD = {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "fresnel": {"conductor": {"material": "Au"}}}


def _doc(sample, **plan):
    doc = {"name": "t", "plan": {"kind": "half_diff", "n_theta_h": 3, "n_theta_d": 3, "n_phi_d": 4, **plan},
           "output": {"file": "t.h5"}}
    if sample is not None:
        doc["sample"] = sample
    return doc


def test_a_reciprocal_model_keeps_the_merl_fold():
    c = check_campaign(_doc(GOLD))
    assert c.spec["plan"]["reciprocal"] is True and symmetry_of(c.spec["plan"]).reciprocal
    assert table_param(c.spec["plan"], c.spec["output"]).kind == "halfdiff3"


def test_without_a_sample_nothing_is_declared_so_phi_d_is_not_folded():
    doc = _doc(None)
    doc["instrument"] = {"ports": {"motion": "/dev/null", "detector": "/dev/null", "lamp": "/dev/null"}}
    doc["calibration"] = {"reference": "spectralon", "reference_fr": [0.99 / np.pi]}
    c = check_campaign(doc)
    assert c.spec["plan"]["reciprocal"] is False
    assert table_param(c.spec["plan"], c.spec["output"]).kind == "halfdiff3u"


@pytest.mark.skipif(not RGL.exists(), reason="shared RGL data not present")
def test_a_measured_sample_is_measured_unfolded_and_a_forced_fold_is_refused():
    c = check_campaign(_doc({"rgl": str(RGL)}))
    assert c.spec["plan"]["reciprocal"] is False
    with pytest.raises(CampaignFileError, match="plan.reciprocal: the sample does not declare reciprocity"):
        check_campaign(_doc({"rgl": str(RGL)}, reciprocal=True))
    assert check_campaign(_doc(GOLD, reciprocal=False)).spec["plan"]["reciprocal"] is False


def test_unfolded_poses_cover_phi_d_over_the_full_turn():
    folded, cells_f = half_diff_poses(4, 4, 8)
    unfolded, cells_u = half_diff_poses(4, 4, 8, reciprocal=False)
    assert cells_u[:, 2].max() == 7 and len(unfolded) > len(folded) * 0.9
    # the unfolded grid holds both (wi, wo) and its swap: light and detector θ exchanged
    pairs = {tuple(np.round(p[[0, 2]], 9)) for p in unfolded}
    assert sum((b, a) in pairs for a, b in pairs) == len(pairs)
    bilateral, _ = half_diff_poses(4, 4, 8, reciprocal=False, bilateral=True)
    assert len(bilateral) * 2 == len(unfolded)


def test_the_campaign_plan_measures_the_unfolded_poses():
    c = check_campaign(_doc(GOLD, reciprocal=False))
    moves = [m for m in build_plan(c.spec["plan"]) if type(m).__name__ == "Measure"]
    poses, _ = half_diff_poses(3, 3, 4, reciprocal=False)
    assert len(moves) == len(poses)
