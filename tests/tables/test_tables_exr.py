"""OpenEXR export of slices, hemispheres and previews, read back through OpenEXR."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.brdf import Distribution, Lambertian, Microfacet
from sim.fresnel import Fresnel
from tables import ExportError, Table, halfdiff3, spherical4
from tables.exr import (
    channel_names, export_halfdiff_slices, export_hemisphere, export_preview, layer_image, read_exr, write_exr,
)

GOLD = Microfacet(Distribution("ggx", 0.3, 0.3), Fresnel.metal("Au"))


def test_halfdiff_slices_round_trip(tmp_path):
    t = Table.from_brdf(GOLD, halfdiff3(16, 12, 8))
    path = tmp_path / "slices.exr"
    layers = export_halfdiff_slices(path, t)
    assert layers == [f"phid_{j:03d}" for j in range(8)]
    channels, attrs = read_exr(path)
    assert attrs["kind"] == "halfdiff_slices" and len(channels) == 8 * 3
    for j in (0, 5):
        img = layer_image(channels, f"phid_{j:03d}", ["R", "G", "B"])
        np.testing.assert_array_equal(img, t.slice(phi_d=t.param.axes[2].nodes[j]).astype(np.float32))
        valid = t.mask[:, :, j]  # on valid nodes the slice is the table itself
        np.testing.assert_array_equal(img[valid], t.values[:, :, j][valid].astype(np.float32))


def test_hemisphere_and_preview_round_trip(tmp_path):
    lam = Lambertian([0.2, 0.4, 0.6])
    img = export_hemisphere(tmp_path / "h.exr", lam, np.array([0.0, 0.0, 1.0]), size=32)
    ch, attrs = read_exr(tmp_path / "h.exr")
    back = layer_image(ch, "", ["R", "G", "B"])
    np.testing.assert_array_equal(back, img.astype(np.float32))
    assert back[16, 16, 2] == pytest.approx(0.6 / math.pi, rel=1e-6) and back[0, 0, 0] == 0.0
    assert attrs["wi"] == "0,0,1"
    t = Table.from_brdf(GOLD, spherical4(6, 12, 6, 12))
    strip = export_preview(tmp_path / "p.exr", t, (0, 45), size=16)
    assert strip.shape == (16, 32, 3)
    ch, attrs = read_exr(tmp_path / "p.exr")
    np.testing.assert_array_equal(layer_image(ch, "", ["R", "G", "B"]), strip.astype(np.float32))
    assert attrs["theta_i_deg"] == "0,45"


def test_spectral_channel_names_and_errors(tmp_path):
    t = Table(halfdiff3(4, 4, 4), np.ones((4, 4, 4, 2)), wavelengths_nm=[450.0, 550.0])
    assert channel_names(t) == ["450nm", "550nm"]
    export_halfdiff_slices(tmp_path / "s.exr", t, [1])
    ch, _ = read_exr(tmp_path / "s.exr")
    assert sorted(ch) == ["phid_001.450nm", "phid_001.550nm"]
    with pytest.raises(ExportError, match="halfdiff3"):
        export_halfdiff_slices(tmp_path / "x.exr", Table.from_brdf(GOLD, spherical4(4, 4, 4, 4)))
    with pytest.raises(ExportError, match="must be"):
        write_exr(tmp_path / "x.exr", {"a": np.ones((2, 2))}, ["Y"])
    (tmp_path / "bad.exr").write_bytes(b"not an exr")
    with pytest.raises(ExportError, match="cannot read"):
        read_exr(tmp_path / "bad.exr")
    with pytest.raises(ExportError, match="missing"):
        layer_image({"a.R": np.ones((1, 1))}, "a", ["R", "G"])
