"""tables.formats.rgl.write_rgl: WarpedTables as RGL tensor files, and the shipped files rewritten."""

from __future__ import annotations

import math
import os
import pathlib

import numpy as np
import pytest

from sim.brdf import from_spec
from tables import FormatError, Table, halfdiff3
from tables.formats.rgl import read_rgl, read_tensor_file, write_rgl
from tables.formats.rgl_write import tensor_bytes
from tables.metrics import sample_pairs
from tables.warped import WarpedTable

DATA = pathlib.Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "measured" / "rgl"
RGL = sorted(DATA.glob("*.bsdf"))
needs_rgl = pytest.mark.skipif(not RGL, reason=f"RGL data not found under {DATA}")
THETA_I = np.radians([0.0, 20.0, 40.0, 60.0, 80.0])


@pytest.fixture(scope="module")
def ggx():
    m = from_spec({"model": "microfacet", "distribution": "ggx", "alpha": 0.2,
                   "fresnel": {"conductor": {"material": "Au"}}})
    return WarpedTable.from_brdf(m, theta_i=THETA_I, resolution=12, vndf_resolution=48,
                                 description="GGX α = 0.2 over gold")


def _same_to_float32(a, b):
    np.testing.assert_array_equal(np.asarray(b), np.asarray(a, dtype=np.float32).astype(np.float64))


def test_round_trip_equals_to_float32(tmp_path, ggx):
    back = read_rgl(write_rgl(tmp_path / "ggx.bsdf", ggx))
    for name in ("theta_i", "phi_i", "ndf", "sigma", "vndf"):
        _same_to_float32(getattr(ggx.grid, name), getattr(back.grid, name))
    _same_to_float32(ggx.values, back.values)
    _same_to_float32(ggx.luminance, back.luminance)
    np.testing.assert_array_equal(back.valid, ggx.valid)
    assert back.jacobian and back.description == "GGX α = 0.2 over gold" and back.channels == 3
    assert back.grid.resolution == ggx.grid.resolution and back.isotropic
    wi, wo = sample_pairs(4096, seed=2)
    a, b = ggx.eval(wi, wo), back.eval(wi, wo)
    np.testing.assert_allclose(b, a, rtol=2e-6, atol=1e-7 * a.max())
    assert not np.array_equal(a, b)  # float32 rounding is visible, so the comparison can fail
    fields = list(read_tensor_file(tmp_path / "ggx.bsdf"))
    assert fields == ["version", "description", "phi_i", "theta_i", "sigma", "ndf", "vndf", "luminance", "rgb",
                      "jacobian", "valid"]
    assert ggx.nbytes < os.path.getsize(tmp_path / "ggx.bsdf") < ggx.nbytes + 1024


def test_spectral_round_trip_without_jacobian(tmp_path, ggx):
    wi, wo, _ = ggx.grid.nodes()
    # readings must be a function of the direction pair: nodes on the square's u_x = 0 edge
    # all map to h = n, and at normal incidence every azimuth is one pair
    readings = np.stack([1.0 + k * wo[..., 2] + 0.2 * wi[..., 2] for k in range(4)], axis=-1)
    nm = (450.0, 520.0, 580.0, 650.0)
    t = WarpedTable.from_readings(ggx.grid, readings, jacobian=False, wavelengths_nm=nm, description="")
    back = read_rgl(write_rgl(tmp_path / "s.bsdf", t))
    assert back.wavelengths_nm == nm and not back.jacobian and back.channels == 4
    assert "spectra" in back.fields and "wavelengths" in back.fields and "rgb" not in back.fields
    _same_to_float32(t.values, back.values)
    _same_to_float32(t.luminance, back.luminance)
    up = wo[..., 2] > 1e-3
    np.testing.assert_allclose(back.eval(wi[up], wo[up]), readings[up], rtol=1e-5)


@needs_rgl
@pytest.mark.parametrize("path", RGL, ids=[p.stem for p in RGL])
def test_shipped_files_rewrite_byte_for_byte(tmp_path, path):
    m = read_rgl(path)
    out = write_rgl(tmp_path / path.name, m, allow_negative=True)
    assert pathlib.Path(out).read_bytes() == path.read_bytes()
    back = read_rgl(out)
    wi, wo = sample_pairs(2048, seed=4)
    np.testing.assert_array_equal(back.eval(wi, wo), m.eval(wi, wo))
    if np.any(m.values < 0.0):  # saturated colours: the database's RGB has negative components
        with pytest.raises(FormatError, match="'rgb'.*negative"):
            write_rgl(tmp_path / "strict.bsdf", m)
        assert not (tmp_path / "strict.bsdf").exists()
    else:
        write_rgl(tmp_path / "strict.bsdf", m)


def test_refuses_bad_values(tmp_path, ggx):
    p = tmp_path / "bad.bsdf"
    for value, match in ((np.nan, "not finite"), (np.inf, "not finite"), (-1e-3, "negative")):
        t = WarpedTable(ggx.grid, ggx.values)
        t.values[0, 2, 1, 3, 4] = value  # arrays stay mutable after construction
        with pytest.raises(FormatError, match=f"'rgb'.*{match}"):
            write_rgl(p, t)
        assert not p.exists() and not list(tmp_path.iterdir())
    t = WarpedTable(ggx.grid, ggx.values)
    t.luminance[0, 0, 0, 0] = np.nan
    with pytest.raises(FormatError, match="'luminance'.*not finite"):
        write_rgl(p, t)
    one = WarpedTable(ggx.grid, ggx.values[:, :, :1])
    with pytest.raises(FormatError, match="1 channels without wavelengths"):
        write_rgl(p, one)
    with pytest.raises(FormatError, match="WarpedTable"):
        write_rgl(p, Table(halfdiff3(4, 4, 8), np.ones((4, 4, 8, 3))))
    with pytest.raises(FormatError, match="cannot write"):
        write_rgl(tmp_path / "no" / "such" / "dir.bsdf", ggx)


def test_tensor_container_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    arrays = [("f16", rng.normal(size=(3, 2)).astype(np.float16)), ("i8", np.array([-3, 4], np.int8)),
              ("u64", np.array([2**63 + 5], np.uint64)), ("f64", rng.normal(size=(2, 1, 3))),
              ("empty", np.zeros((0,), np.float32)), ("i32", np.arange(7, dtype=">i4"))]
    p = tmp_path / "t.bsdf"
    p.write_bytes(tensor_bytes(arrays))
    back = read_tensor_file(p)
    assert list(back) == [n for n, _ in arrays]
    for name, a in arrays:
        assert back[name].shape == a.shape and back[name].dtype == a.dtype.newbyteorder("<")
        np.testing.assert_array_equal(back[name].data, a)


def test_written_file_reads_as_the_format_requires(tmp_path, ggx):
    f = read_tensor_file(write_rgl(tmp_path / "g.bsdf", ggx))
    p, t = ggx.grid.slices
    n = ggx.grid.resolution[0]
    assert f["rgb"].shape == (p, t, 3, n, n) and f["luminance"].shape == (p, t, n, n)
    assert f["vndf"].shape[:2] == (p, t) and f["ndf"].shape == ggx.grid.ndf.shape
    assert all(f[k].dtype == np.float32 for k in ("phi_i", "theta_i", "sigma", "ndf", "vndf", "luminance", "rgb"))
    assert f["jacobian"].dtype == np.uint8 and f["valid"].data.size == math.ceil(p * t * n * n / 8)
    assert f["version"].data.tolist() == [1, 0]
