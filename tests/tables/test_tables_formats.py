"""MERL (round trip, index math), RGL-EPFL (real files), Cornell ASTM; hostile files."""

from __future__ import annotations

import math
import pathlib
import struct

import numpy as np
import pytest

from sim.brdf import Distribution, Microfacet
from sim.fresnel import Fresnel
from sim.geometry import from_half_diff, spherical_to_cartesian
from tables import FormatError, Table, halfdiff3
from tables.formats.astm import read_astm
from tables.formats.merl import MERL_SHAPE, SCALE, merl_index, read_merl, write_merl
from tables.formats.rgl import read_rgl, read_tensor_file
from tables.table import directional_albedo

DATA = pathlib.Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "measured"
RGL = sorted((DATA / "rgl").glob("*.bsdf"))
ASTM = sorted((DATA / "cornell_astm").glob("*.astm"))
MATTE = {"paper_white_rgb", "acrylic_felt_green_rgb", "colodur_napoli_4f_rgb", "satin_rosaline_rgb",
         "cg_sunflower_rgb"}
needs_rgl = pytest.mark.skipif(not RGL, reason=f"RGL data not found under {DATA}")
needs_astm = pytest.mark.skipif(not ASTM, reason=f"Cornell ASTM data not found under {DATA}")


# ---------------------------------------------------------------- MERL
def test_merl_index_math_by_hand():
    hp = math.pi / 2
    # θh bin 10 spans sqrt-warped [10/90, 11/90): pick the centre 10.5/90
    th = hp * (10.5 / 90) ** 2
    assert merl_index(th, 0.0, 0.0) == 16200 * 10
    assert merl_index(0.0, hp * 45.5 / 90, 0.0) == 180 * 45
    # φd = -π/2 folds (reciprocity) to π/2: bin floor(0.5·180) = 90
    assert merl_index(0.0, 0.0, -math.pi / 2) == 90
    assert merl_index(0.0, 0.0, 3 * math.pi / 2) == 90
    # clamped at the far edges
    assert merl_index(hp, hp, math.pi - 1e-12) == 89 * 16200 + 89 * 180 + 179
    assert merl_index(np.array([th, th]), 0.0, 0.0).shape == (2,)


def _merl_table(rng):
    gold = Microfacet(Distribution("ggx", 0.3, 0.3), Fresnel.metal("Au"))
    t = Table.from_brdf(gold, halfdiff3())
    mask = t.mask.copy()
    mask[rng.integers(0, 90, 50), rng.integers(0, 90, 50), rng.integers(0, 180, 50)] = False
    return Table(t.param, t.values, mask)


def test_merl_round_trip_and_layout(tmp_path):
    rng = np.random.default_rng(0)
    t = _merl_table(rng)
    path = tmp_path / "gold.binary"
    write_merl(path, t)
    raw = path.read_bytes()
    assert len(raw) == 12 + 3 * 1458000 * 8
    assert struct.unpack("<3i", raw[:12]) == MERL_SHAPE
    planar = np.frombuffer(raw, "<f8", offset=12).reshape(3, -1)
    ih, idd, ip = 7, 33, 101
    flat = ip + 180 * idd + 16200 * ih
    if t.mask[ih, idd, ip]:
        np.testing.assert_allclose(planar[:, flat] * SCALE, t.values[ih, idd, ip], rtol=1e-15)
    assert np.all(planar[:, ~t.mask.reshape(-1)] < 0)
    back = read_merl(path)
    np.testing.assert_array_equal(back.mask, t.mask)
    np.testing.assert_allclose(back.values[back.mask], t.values[t.mask], rtol=4e-16)
    write_merl(tmp_path / "again.binary", back)
    again = np.frombuffer((tmp_path / "again.binary").read_bytes(), "<f8", offset=12)
    np.testing.assert_allclose(again, planar.reshape(-1), rtol=4e-16)


def test_merl_nearest_lookup_uses_reference_indexing(tmp_path):
    rng = np.random.default_rng(1)
    vals = rng.uniform(0.1, 1.0, (90, 90, 180, 3))
    t = Table(halfdiff3(), vals, method="nearest")
    th = (math.pi / 2) * rng.uniform(0, 1, 300) ** 2
    td, pd = rng.uniform(0, math.pi / 2, 300), rng.uniform(-math.pi, math.pi, 300)
    wi, wo = from_half_diff(th, np.zeros(300), td, pd)
    ok = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    got = t.eval(wi[ok], wo[ok])
    np.testing.assert_array_equal(got, vals.reshape(-1, 3)[merl_index(th, td, pd)[ok]])


def test_merl_rejects_bad_files(tmp_path):
    p = tmp_path / "bad.binary"
    p.write_bytes(struct.pack("<3i", 90, 90, 180) + b"\0" * 100)
    with pytest.raises(FormatError, match="values.*needs a 34992012-byte file"):
        read_merl(p)
    p.write_bytes(struct.pack("<3i", -1, 90, 180))
    with pytest.raises(FormatError, match="header"):
        read_merl(p)
    p.write_bytes(struct.pack("<3i", 2**30, 2**30, 2**30))  # would be exabytes: refused before allocating
    with pytest.raises(FormatError, match="header"):
        read_merl(p)
    p.write_bytes(b"\1\2")
    with pytest.raises(FormatError, match="header"):
        read_merl(p)
    p.write_bytes(struct.pack("<3i", 1, 1, 2) + struct.pack("<6d", 1, 2, 3, 4, 5, float("nan")))
    with pytest.raises(FormatError, match="non-finite"):
        read_merl(p)
    with pytest.raises(FormatError, match="RGB halfdiff3"):
        write_merl(p, Table(halfdiff3(4, 4, 8), np.ones((4, 4, 8, 1))))


# ---------------------------------------------------------------- RGL
@pytest.fixture(scope="module")
def rgl_materials():
    return {p.stem: read_rgl(p) for p in RGL}


@needs_rgl
def test_rgl_fields_are_all_read():
    fields = read_tensor_file(RGL[0])
    assert list(fields)[:4] == ["version", "description", "phi_i", "theta_i"]
    assert fields["vndf"].shape[:2] == (1, 8) and fields["rgb"].shape[2] == 3
    assert fields["version"].data.tolist() == [1, 0] or fields["version"].data.size == 2


@needs_rgl
def test_rgl_values_finite_positive_and_reciprocal(rgl_materials):
    rng = np.random.default_rng(2)
    n = 4000
    ti, to = np.arccos(rng.uniform(0.2, 1, n)), np.arccos(rng.uniform(0.2, 1, n))
    wi = spherical_to_cartesian(ti, rng.uniform(0, 2 * math.pi, n))
    wo = spherical_to_cartesian(to, rng.uniform(0, 2 * math.pi, n))
    for name, m in rgl_materials.items():
        f, g = m.eval(wi, wo), m.eval(wo, wi)
        assert f.shape == (n, 3) and np.all(np.isfinite(f)), name
        assert np.all(f >= 0) and np.median(f) > 0, name
        lum_f, lum_g = f.sum(-1), g.sum(-1)
        rel = np.abs(lum_f - lum_g) / np.maximum(0.5 * (lum_f + lum_g), 1e-6)
        # Measured data are reciprocal only to the accuracy of the measurement and of the
        # linear blend across the 8 θi slices: ~2-4 % for the matte samples, up to ~26 % for
        # the glossy films (whose lobes change faster than the θi spacing resolves).
        limit = 0.05 if name in MATTE else 0.30
        assert np.median(rel) < limit, (name, np.median(rel))


@needs_rgl
def test_rgl_paper_white_is_near_albedo_over_pi(rgl_materials):
    m = rgl_materials["paper_white_rgb"]
    normal = np.array([0.0, 0.0, 1.0])
    rho = directional_albedo(m, normal)
    assert np.all((rho > 0.6) & (rho < 1.05)), rho
    wo = spherical_to_cartesian(np.radians([5, 15, 30, 45]), np.radians([10, 100, 200, 300]))
    f = m.eval(normal, wo)
    np.testing.assert_allclose(f, np.broadcast_to(rho / math.pi, f.shape), rtol=0.15)


@needs_rgl
def test_rgl_below_horizon_and_grazing(rgl_materials):
    m = next(iter(rgl_materials.values()))
    assert np.all(m.eval([0, 0, 1.0], [1.0, 0, 0]) >= 0)
    assert np.all(m.eval([0, 0, 1.0], [0.6, 0, -0.8]) == 0)


def _tensor_bytes(fields):
    header = bytearray(b"tensor_file\0" + bytes([1, 0]) + struct.pack("<I", len(fields)))
    size = len(header) + sum(2 + len(n) + 2 + 1 + 8 + 8 * len(s) for n, _, s, _ in fields)
    data = bytearray()
    for name, code, shape, payload in fields:
        header += struct.pack("<H", len(name)) + name.encode() + struct.pack("<HBQ", len(shape), code, size + len(data))
        header += struct.pack(f"<{len(shape)}Q", *shape)
        data += payload
    return bytes(header + data)


def test_tensor_file_hostile_headers(tmp_path):
    p = tmp_path / "x.bsdf"
    p.write_bytes(b"not a tensor file at all")
    with pytest.raises(FormatError, match="magic"):
        read_tensor_file(p)
    p.write_bytes(_tensor_bytes([("big", 10, (2**40,), b"")]))
    with pytest.raises(FormatError, match="'big'.*needs bytes"):
        read_tensor_file(p)
    p.write_bytes(_tensor_bytes([("odd", 42, (1,), b"\0")]))
    with pytest.raises(FormatError, match="'odd'.*dtype code 42"):
        read_tensor_file(p)
    ok = _tensor_bytes([("a", 10, (2,), struct.pack("<2f", 1, 2))])
    p.write_bytes(ok[:12] + bytes([2, 0]) + ok[14:])
    with pytest.raises(FormatError, match="version"):
        read_tensor_file(p)
    p.write_bytes(ok[:14] + struct.pack("<I", 10**9) + ok[18:])
    with pytest.raises(FormatError, match="field count"):
        read_tensor_file(p)
    p.write_bytes(ok[:-3])
    with pytest.raises(FormatError, match="'a'.*needs bytes"):
        read_tensor_file(p)
    p.write_bytes(ok)
    assert read_tensor_file(p)["a"].data.tolist() == [1.0, 2.0]
    with pytest.raises(FormatError, match="'theta_i'.*missing"):
        read_rgl(p)


# ---------------------------------------------------------------- ASTM
@needs_astm
def test_astm_reads_all_samples():
    for path in ASTM:
        s = read_astm(path)
        assert s.count == 1439 and s.channels == 31
        assert s.wavelengths_nm[0] == 400.0 and s.wavelengths_nm[-1] == 700.0
        assert np.all(s.values >= 0) and np.all(s.wi[:, 2] >= 0) and np.all(s.wo[:, 2] >= 0)
        assert s.metadata["NUM_POINTS"] == "1439"


def test_astm_hostile(tmp_path):
    p = tmp_path / "x.astm"
    good = "NUM_POINTS 2\nVARS theta_i,phi_i,theta_s,phi_s,500nm\n0.1,0,0.2,3.1,0.5\n0.2,0,0.3,3.1,0.6\n"
    p.write_text(good)
    assert read_astm(p).count == 2
    cases = {
        "NUM_POINTS": good.replace("NUM_POINTS 2", "NUM_POINTS 999999999"),
        "row 2": good.replace("0.2,0,0.3,3.1,0.6", "0.2,0,0.3,3.1"),
        "VARS": good.replace("500nm", "green"),
        "theta_i": good.replace("0.1,0,0.2", "2.5,0,0.2"),
        "values": good.replace("0.5\n", "nan\n"),
    }
    for field, text in cases.items():
        p.write_text(text)
        with pytest.raises(FormatError, match=field):
            read_astm(p)
    p.write_text(good.replace("0.5\n", "__import__('os')\n"))
    with pytest.raises(FormatError, match="non-numeric"):
        read_astm(p)
