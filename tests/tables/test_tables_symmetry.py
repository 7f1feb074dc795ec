"""Tables fold only the symmetries a sample declares (issue 13, sec. 2)."""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest

import tables
from sim.brdf import from_spec
from tables.errors import GridError
from tables.metrics import compare

RGL = pathlib.Path(__file__).resolve().parents[3] / "shared" / "data" / "measured" / "rgl"
GOLD = {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "fresnel": {"conductor": {"material": "Au"}}}


class Skewed:
    """A non-reciprocal isotropic test BRDF: f = (1 + 0.5 (cosθi - cosθo)) / π."""

    channels, wavelengths_nm, is_reciprocal, is_isotropic, is_delta = 1, None, False, True, False

    def eval(self, wi, wo):
        wi, wo = np.asarray(wi, float), np.asarray(wo, float)
        up = (wi[..., 2] > 0) & (wo[..., 2] > 0)
        return np.where(up, (1.0 + 0.5 * (wi[..., 2] - wo[..., 2])) / math.pi, 0.0)[..., None]


def test_unfolded_layout_keeps_the_two_halves_of_phi_d_apart():
    p = tables.halfdiff3u(4, 4, 8)
    assert (p.kind, p.reciprocal, p.isotropic, p.shape) == ("halfdiff3u", False, True, (4, 4, 8))
    wi = np.array([[0.6, 0.0, 0.8]])
    wo = np.array([[-0.3, 0.2, math.sqrt(1 - 0.13)]])
    a, b = p.coords(wi, wo), p.coords(wo, wi)
    assert abs(abs(a[0, 2] - b[0, 2]) - math.pi) < 1e-12  # swapping sends φd to φd + π
    assert np.all((a[:, 2] >= 0) & (a[:, 2] < 2 * math.pi))
    wi2, wo2 = p.directions(a)
    np.testing.assert_allclose(p.coords(wi2, wo2), a, atol=1e-12)


def test_layout_for_follows_the_declarations():
    gold = from_spec(GOLD)
    assert tables.layout_for(gold, 8, 8, 16).kind == "halfdiff3"
    assert tables.layout_for(Skewed(), 8, 8, 16).shape == (8, 8, 32)
    aniso = from_spec({**GOLD, "alpha": [0.3, 0.1]})
    assert tables.layout_for(aniso, 8, 8, 16).kind == "halfdiff4"


def test_a_fold_the_sample_does_not_declare_is_refused_unless_assumed():
    with pytest.raises(GridError, match="reciprocal"):
        tables.Table.from_brdf(Skewed(), tables.halfdiff3(6, 6, 8))
    aniso = from_spec({**GOLD, "alpha": [0.3, 0.1]})
    with pytest.raises(GridError, match="isotropic"):
        tables.Table.from_brdf(aniso, tables.halfdiff3u(6, 6, 8))
    folded = tables.Table.from_brdf(Skewed(), tables.halfdiff3(12, 12, 16), assume=("reciprocal",))
    unfolded = tables.Table.from_brdf(Skewed(), tables.halfdiff3u(12, 12, 32))
    err_folded = compare(Skewed(), folded, n=1 << 14, albedo=False)["cos_rel_rmse"]
    err_unfolded = compare(Skewed(), unfolded, n=1 << 14, albedo=False)["cos_rel_rmse"]
    assert err_unfolded < 0.02 < err_folded  # the fold averaged f(wi, wo) and f(wo, wi) away


def test_declarations_of_the_models():
    assert from_spec({"model": "lambertian", "albedo": [0.5]}).is_isotropic
    assert from_spec(GOLD).is_isotropic and not from_spec({**GOLD, "alpha": [0.3, 0.1]}).is_isotropic
    mix = from_spec({"model": "mix", "components": [{"weight": 0.5, "brdf": GOLD},
                                                    {"weight": 0.5, "brdf": {**GOLD, "alpha": [0.3, 0.1]}}]})
    assert not mix.is_isotropic and mix.is_reciprocal
    assert tables.Table(tables.halfdiff3u(2, 2, 4), np.ones((2, 2, 4, 1))).is_reciprocal is False


@pytest.mark.skipif(not RGL.is_dir(), reason="shared RGL data not present")
def test_measured_rgl_material_declares_isotropy_never_reciprocity_and_unfolds_better():
    from tables.formats.rgl import read_rgl

    paper = read_rgl(RGL / "paper_white_rgb.bsdf")
    assert paper.is_isotropic and not paper.is_reciprocal
    layout = tables.layout_for(paper, 30, 30, 60)
    assert layout.kind == "halfdiff3u"
    unfolded = compare(paper, tables.Table.from_brdf(paper, layout), n=1 << 14, albedo=False)["cos_rel_rmse"]
    folded = compare(paper, tables.Table.from_brdf(paper, tables.halfdiff3(30, 30, 60), assume=("reciprocal",)),
                     n=1 << 14, albedo=False)["cos_rel_rmse"]
    assert unfolded < 0.5 * folded
