"""The campaign-file schema checker and the sample builder of `gonio`."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest

from gonio.samples import sample_from_spec
from gonio.schema import Field, Table, check
from sim.errors import SpecError

ROOT = pathlib.Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "data" / "measured"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason="shared/data is not beside the checkout")

SCHEMA = {
    "name": Field(str),
    "seed": Field(int, default=0, lo=0),
    "plan": Table({"kind": Field(str, choices=("grid4", "halfdiff3")), "step_deg": Field(float, default=5.0, lo=0.1, hi=90)}),
    "detector": Table({"integration_s": Field(float, default=0.1, lo=1e-6)}, required=False),
    "sample": Table(open=True),
    "angles": Field(list, default=[], items=float, lo=0.0, hi=90.0),
}


def test_valid_document_gets_defaults():
    doc, problems = check({"name": "x", "plan": {"kind": "grid4"}, "sample": {"model": "lambertian"}}, SCHEMA, "campaign")
    assert problems == []
    assert doc["seed"] == 0 and doc["plan"]["step_deg"] == 5.0
    assert doc["detector"] == {"integration_s": 0.1}
    assert doc["sample"] == {"model": "lambertian"}


def test_every_problem_is_reported_with_its_key_path():
    bad = {"seed": -3, "plan": {"kind": "spiral", "step_deg": "five", "extra": 1},
           "sample": 5, "angles": [10, 100, "x"], "colour": "red"}
    _, problems = check(bad, SCHEMA, "campaign")
    text = "\n".join(problems)
    for fragment in ("campaign.colour: unknown key", "campaign.seed: must be >= 0; got -3", "campaign.name: is required",
                     "campaign.plan.kind: must be one of", "campaign.plan.step_deg: must be a number",
                     "campaign.plan.extra: unknown key", "campaign.sample: must be a table",
                     "campaign.angles[1]: must be <= 90", "campaign.angles[2]: must be a number"):
        assert fragment in text, (fragment, text)
    assert len(problems) == 9


def test_booleans_are_not_numbers():
    _, problems = check({"name": "x", "seed": True, "plan": {"kind": "grid4"}, "sample": {}}, SCHEMA, "c")
    assert problems == ["c.seed: must be an integer; got bool True"]


def test_analytic_sample():
    brdf = sample_from_spec({"model": "lambertian", "albedo": 0.5})
    np.testing.assert_allclose(brdf.eval([0, 0, 1.0], [0, 0, 1.0]), [0.5 / np.pi])


@pytest.mark.parametrize("spec, fragment", [
    ({}, "exactly one of"),
    ({"model": "lambertian", "rgl": "x.bsdf"}, "exactly one of"),
    ({"rgl": "no/such/file.bsdf"}, "file not found"),
    ({"rgl": 3}, "must be a file path"),
    ("lambertian", "must be a table"),
])
def test_bad_sample_specs(spec, fragment, tmp_path):
    with pytest.raises(SpecError, match=fragment):
        sample_from_spec(spec, tmp_path)


@needs_data
def test_measured_samples_resolve_relative_paths():
    paper = sample_from_spec({"rgl": "rgl/paper_white_rgb.bsdf"}, DATA)
    f = paper.eval([0, 0, 1.0], [0, 0, 1.0])
    assert f.shape == (3,) and np.all((f > 0.2) & (f < 0.4))  # white paper: albedo ~0.9 -> ~0.29/sr
    cayman = sample_from_spec({"astm": "cornell_astm/cayman.astm", "resolution": [8, 8, 8]}, DATA)
    assert cayman.channels == 31
    with pytest.raises(SpecError, match="unknown key"):
        sample_from_spec({"rgl": "rgl/paper_white_rgb.bsdf", "method": "cubic"}, DATA)


def test_table_file_sample(tmp_path):
    import tables
    from sim.brdf import Lambertian

    param = tables.halfdiff3(4, 4, 4)
    values = np.full(param.shape + (1,), 0.3 / np.pi)
    tables.save(tmp_path / "t.h5", {"flat": tables.Table(param, values)})
    brdf = sample_from_spec({"table": "t.h5"}, tmp_path)
    np.testing.assert_allclose(brdf.eval([0, 0, 1.0], [0, 0, 1.0]), Lambertian(0.3).eval([0, 0, 1.0], [0, 0, 1.0]))
    with pytest.raises(SpecError, match="no table 'other'"):
        sample_from_spec({"table": "t.h5", "name": "other"}, tmp_path)
