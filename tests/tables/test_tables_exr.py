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
    layers = export_halfdiff_slices(path, t).data
    assert layers == [f"phid_{j:03d}" for j in range(8)]
    channels, attrs = read_exr(path)
    assert attrs["kind"] == "halfdiff_slices" and len(channels) == 8 * (3 + 1)  # RGB + coverage
    for j in (0, 5):
        img = layer_image(channels, f"phid_{j:03d}", ["R", "G", "B"])
        np.testing.assert_array_equal(img, t.slice(phi_d=t.param.axes[2].nodes[j]).astype(np.float32))
        valid = t.mask[:, :, j]  # on valid nodes the slice is the table itself
        np.testing.assert_array_equal(img[valid], t.values[:, :, j][valid].astype(np.float32))


def test_hemisphere_and_preview_round_trip(tmp_path):
    lam = Lambertian([0.2, 0.4, 0.6])
    img = export_hemisphere(tmp_path / "h.exr", lam, np.array([0.0, 0.0, 1.0]), size=32).data
    ch, attrs = read_exr(tmp_path / "h.exr")
    assert "coverage" not in ch  # an analytic model covers every direction
    back = layer_image(ch, "", ["R", "G", "B"])
    np.testing.assert_array_equal(back, img.astype(np.float32))
    assert back[16, 16, 2] == pytest.approx(0.6 / math.pi, rel=1e-6) and back[0, 0, 0] == 0.0
    assert attrs["wi"] == "0,0,1"
    t = Table.from_brdf(GOLD, spherical4(6, 12, 6, 12))
    strip = export_preview(tmp_path / "p.exr", t, (0, 45), size=16).data
    assert strip.shape == (16, 32, 3)
    ch, attrs = read_exr(tmp_path / "p.exr")
    np.testing.assert_array_equal(layer_image(ch, "", ["R", "G", "B"]), strip.astype(np.float32))
    assert attrs["theta_i_deg"] == "0,45"


def test_spectral_channel_names_and_errors(tmp_path):
    t = Table(halfdiff3(4, 4, 4), np.ones((4, 4, 4, 2)), wavelengths_nm=[450.0, 550.0])
    assert channel_names(t) == ["450nm", "550nm"]
    export_halfdiff_slices(tmp_path / "s.exr", t, [1])
    ch, _ = read_exr(tmp_path / "s.exr")
    assert sorted(ch) == ["phid_001.450nm", "phid_001.550nm", "phid_001.coverage"]
    with pytest.raises(ExportError, match="halfdiff3"):
        export_halfdiff_slices(tmp_path / "x.exr", Table.from_brdf(GOLD, spherical4(4, 4, 4, 4)))
    with pytest.raises(ExportError, match="must be"):
        write_exr(tmp_path / "x.exr", {"a": np.ones((2, 2))}, ["Y"])
    (tmp_path / "bad.exr").write_bytes(b"not an exr")
    with pytest.raises(ExportError, match="cannot read"):
        read_exr(tmp_path / "bad.exr")
    with pytest.raises(ExportError, match="missing"):
        layer_image({"a.R": np.ones((1, 1))}, "a", ["R", "G"])


def _holed_table() -> Table:
    """A halfdiff3 table with its θd > 45° cells masked (blind poses never measured)."""
    t = Table.from_brdf(GOLD, halfdiff3(8, 8, 4))
    mask = np.ones(t.param.shape, dtype=bool)
    mask[:, 4:, :] = False
    return Table(t.param, np.asarray(t.values), mask)


def test_table_images_carry_a_coverage_channel_and_count_the_filled_pixels(tmp_path):
    """Issue 17: slices and hemispheres filled blind cells with nearest-valid values, unmarked."""
    t = _holed_table()
    out = export_halfdiff_slices(tmp_path / "s.exr", t)
    ch, attrs = read_exr(tmp_path / "s.exr")
    cov = ch["phid_000.coverage"]
    assert cov.shape == (8, 8) and np.all(cov[:, :4] == 1.0) and np.all(cov[:, 4:] == 0.0)
    assert out.filled == 8 * 4 * 4 and out.pixels == 8 * 8 * 4 and attrs["filled"] == out.filled
    hem = export_hemisphere(tmp_path / "h.exr", t, np.array([math.sin(1.0), 0.0, math.cos(1.0)]), size=32)
    ch, attrs = read_exr(tmp_path / "h.exr")
    cov = ch["coverage"]
    assert set(np.unique(cov)) >= {0.0, 1.0} and np.all((cov >= 0.0) & (cov <= 1.0))
    assert 0 < hem.filled < hem.pixels and hem.filled == int(np.count_nonzero(cov[_disk_mask(32)] == 0.0))
    full = export_preview(tmp_path / "p.exr", Table(t.param, np.asarray(t.values)), size=16)  # every cell valid
    assert full.filled == 0 and read_exr(tmp_path / "p.exr")[0]["coverage"].max() == 1.0


def _disk_mask(size: int) -> np.ndarray:
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    x, y = np.meshgrid(c, -c)
    return x * x + y * y < 1.0


def test_export_into_a_missing_folder_is_an_export_error(tmp_path):
    """Issue 17: a RuntimeError traceback from the OpenEXR binding."""
    with pytest.raises(ExportError, match="does not exist"):
        export_preview(tmp_path / "no" / "p.exr", Lambertian(0.5), size=8)
