"""Storage precision of tables (issue 13, section 5): float32 for the tables we build, float64
on request, the file's precision for tables read from a file; queries are float64 always."""

from __future__ import annotations

import math

import numpy as np
import pytest

import tables
from sim.brdf import Distribution, Microfacet
from sim.fresnel import Fresnel
from tables import Table, halfdiff3
from tables.codecs import encode
from tables.errors import GridError, PrecisionError
from tables.formats.merl import SCALE, read_merl, write_merl
from tables.gridding import grid
from tables.interpolate import interpolate, pack_axes, interpolate_flat
from tables.metrics import sample_pairs
from tables.precision import DEFAULT_DTYPE, value_dtype
from tables.samples import ScatteredSamples

SHAPE = (12, 12, 24)


@pytest.fixture(scope="module")
def gold():
    return Microfacet(Distribution("ggx", 0.3, 0.3), Fresnel.metal("Au"))


@pytest.fixture(scope="module")
def pair(gold):
    """The same model tabulated in float32 (the default) and in float64."""
    param = halfdiff3(*SHAPE)
    return Table.from_brdf(gold, param), Table.from_brdf(gold, param, dtype=np.float64)


def test_built_tables_default_to_float32_and_float64_on_request(pair):
    t32, t64 = pair
    assert DEFAULT_DTYPE == np.float32
    assert t32.dtype == t32.values.dtype == np.float32
    assert t64.dtype == t64.values.dtype == np.float64
    assert t32.values.nbytes * 2 == t64.values.nbytes  # memory halves
    np.testing.assert_array_equal(t32.values, t64.values.astype(np.float32))  # rounded once
    wi, wo = sample_pairs(200, seed=1)
    assert t32.eval(wi, wo).dtype == np.float64  # queries stay float64
    assert t32.lookup(t32.param.node_coords()[:2, :2]).dtype == np.float64


def test_constructor_keeps_float32_and_float64_input_and_stores_the_rest_as_float64():
    param = halfdiff3(3, 3, 4)
    ones = np.ones(param.shape + (1,))
    assert Table(param, ones.astype(np.float32)).dtype == np.float32
    assert Table(param, ones.astype(">f4")).dtype == np.float32  # byte order is not precision
    assert Table(param, ones).dtype == np.float64
    assert Table(param, ones.astype(np.int32)).dtype == np.float64
    assert Table(param, ones.astype(np.float16)).dtype == np.float64
    t = Table(param, ones, uncertainty=ones, dtype="float32")
    assert t.dtype == t.uncertainty.dtype == np.float32


@pytest.mark.parametrize("bad", [np.float16, "int32", np.complex128, "float", "nonsense", None])
def test_a_bad_dtype_is_a_typed_error_naming_it(gold, bad):
    param = halfdiff3(3, 3, 4)
    if bad == "float":  # numpy's "float" is float64: allowed
        assert value_dtype(bad) == np.float64
        return
    with pytest.raises(PrecisionError, match="float32 or float64") as err:
        Table.from_brdf(gold, param, dtype=bad)
    assert repr(bad) in str(err.value)
    assert isinstance(err.value, tables.TableError)
    if bad is not None:  # None is "keep the input's precision" for the constructor
        with pytest.raises(PrecisionError, match=repr(bad).replace("(", r"\(").replace(")", r"\)")):
            Table(param, np.ones(param.shape + (1,)), dtype=bad)


def test_float32_overflow_is_refused_not_stored_as_inf():
    param = halfdiff3(3, 3, 4)
    with pytest.raises(GridError, match="float32"):
        Table(param, np.full(param.shape + (1,), 1e300), dtype=np.float32)


def test_gridding_stores_float32_by_default_float64_on_request(gold):
    rng = np.random.default_rng(4)
    n = 600
    ti, to = rng.uniform(0.05, 1.3, n), rng.uniform(0.05, 1.3, n)
    pi, po = rng.uniform(0, 2 * math.pi, n), rng.uniform(0, 2 * math.pi, n)
    s = ScatteredSamples.from_angles(ti, pi, to, po, np.full((n, 3), 0.25), np.full((n, 3), 0.01))
    param = halfdiff3(4, 4, 8)
    t32 = grid(s, param)
    t64 = grid(s, param, dtype=np.float64)
    assert t32.dtype == t32.uncertainty.dtype == np.float32
    assert t64.dtype == t64.uncertainty.dtype == np.float64
    np.testing.assert_array_equal(t32.mask, t64.mask)
    np.testing.assert_array_equal(t32.values, t64.values.astype(np.float32))
    with pytest.raises(PrecisionError, match="'f2'"):
        grid(s, param, dtype="f2")


def test_codecs_decode_to_float32_by_default_and_lossless_keeps_the_precision(pair):
    t32, t64 = pair
    for codec, kw in (("quantized", {"mode": "float16"}), ("lowrank", {"rank": 2})):
        enc = encode(t64, codec, **kw)
        assert enc.decode().dtype == np.float32
        assert enc.decode(dtype=np.float64).dtype == np.float64
        with pytest.raises(PrecisionError, match="int8"):
            enc.decode(dtype="int8")
    for t in (t32, t64):
        back = encode(t, "lossless").decode()
        assert back.dtype == t.dtype
        np.testing.assert_array_equal(back.values, t.values)
    assert encode(t32, "lossless").nbytes < encode(t64, "lossless").nbytes


def test_log_quantization_bound_holds_for_the_float32_decode(pair):
    t32, t64 = pair
    enc = encode(t64, "quantized", mode="log-u16")
    rel32, abs32 = enc.error_bound()
    rel64, abs64 = enc.error_bound(np.float64)
    assert rel32 > rel64 and rel32 - rel64 < 1e-7
    f = t64.values[t64.mask]
    for dtype, rel, abs_ in ((np.float32, rel32, abs32), (np.float64, rel64, abs64)):
        g = enc.decode(dtype=dtype).values[t64.mask].astype(np.float64)
        assert np.all(np.abs(g - f) <= rel * f + abs_)


@pytest.mark.parametrize("lazy", [False, True])
def test_hdf5_store_round_trip_keeps_the_dtype(tmp_path, pair, lazy):
    t32, t64 = pair
    u = Table(t32.param, t32.values, t32.mask, uncertainty=0.01 * t32.values, name="with_unc")
    path = tmp_path / "p.h5"
    tables.save(path, {"f32": t32, "f64": t64, "unc": u})
    wi, wo = sample_pairs(500, seed=2)
    with tables.open(path, lazy=lazy) as f:
        assert f._file["tables/f32/values"].dtype == np.dtype("<f4")  # half the bytes on disk too
        for name, t in (("f32", t32), ("f64", t64), ("unc", u)):
            back = f[name]
            assert back.is_lazy == lazy and back.dtype == t.dtype
            np.testing.assert_array_equal(np.asarray(back.values), t.values)
            # (a lazy lookup blends on a two-slab sub-grid: the same to rounding, not bit for bit)
            np.testing.assert_allclose(back.eval(wi, wo), t.eval(wi, wo), rtol=1e-12, atol=0)
        assert f["unc"].uncertainty.dtype == np.float32
        if lazy:
            assert f["f32"].values.read_slabs([0]).dtype == np.float32


def test_a_merl_file_keeps_float64_and_round_trips_exactly(tmp_path):
    """Values of a MERL file are float64 (raw x scale), kept so by the HDF5 store, and a
    table read from MERL, written and read again comes back bit for bit."""
    rng = np.random.default_rng(7)
    dims = (6, 6, 12)
    raw = rng.random((3,) + dims) * 1e3
    raw[:, 0, 0, 0] = -1.0  # an invalid cell
    src = tmp_path / "m.binary"
    src.write_bytes(np.asarray(dims, "<i4").tobytes() + raw.astype("<f8").tobytes())
    t = read_merl(src)
    assert t.dtype == np.float64 and not t.mask[0, 0, 0]
    expected = np.moveaxis(raw, 0, -1) * SCALE
    np.testing.assert_array_equal(t.values[t.mask], expected[t.mask])
    write_merl(tmp_path / "again.binary", t)
    again = read_merl(tmp_path / "again.binary")
    assert again.dtype == np.float64
    np.testing.assert_array_equal(again.values, t.values)
    np.testing.assert_array_equal(again.mask, t.mask)
    tables.save(tmp_path / "m.h5", t)
    with tables.open(tmp_path / "m.h5") as f:
        stored = f[t.name]
        assert stored.dtype == np.float64
        np.testing.assert_array_equal(stored.values, t.values)


@pytest.mark.parametrize("shape", [(10, 10, 20), (5, 9, 5, 9)])
def test_interpolating_float32_agrees_with_float64_to_float32_precision(shape):
    rng = np.random.default_rng(11)
    param = halfdiff3(*shape) if len(shape) == 3 else tables.spherical4(*shape)
    v64 = rng.random(param.shape + (3,))
    v32 = v64.astype(np.float32)
    exact = v32.astype(np.float64)  # the float32 table's own values, blended in float64
    q = np.column_stack([rng.uniform(a.nodes[0] - 0.2, a.nodes[-1] + 0.2, 5000) for a in param.axes])
    mask = rng.random(param.shape) > 0.1
    for method in ("nearest", "linear", "cubic") if len(shape) == 3 else ("nearest", "linear"):  # 4-D cubic: slow
        for m in (None, mask):
            a = interpolate(param.axes, exact, q, method, m)
            b = interpolate(param.axes, v32, q, method, m)
            assert b.dtype == np.float64
            ok = np.isfinite(a)
            np.testing.assert_array_equal(ok, np.isfinite(b))
            if method == "nearest":
                np.testing.assert_array_equal(b[ok], a[ok])
            else:
                np.testing.assert_allclose(b[ok], a[ok], rtol=0, atol=4 * 2.0 ** -24)  # values in [0, 1)
            if method != "cubic":  # and to the float64 original within float32's rounding
                c = interpolate(param.axes, v64, q, method, m)
                np.testing.assert_allclose(b[ok], c[ok], rtol=0, atol=5 * 2.0 ** -24)
    flat = np.ascontiguousarray(v32.reshape(-1, 3))
    with pytest.raises(GridError, match="float32 or float64"):
        interpolate_flat(pack_axes(param.axes), flat.astype(np.float16), None, q, "linear")


def test_float32_table_eval_agrees_with_float64(pair):
    t32, t64 = pair
    wi, wo = sample_pairs(4000, seed=5)
    for method in ("nearest", "linear"):
        a = t64.with_method(method).eval(wi, wo)
        b = t32.with_method(method).eval(wi, wo)
        np.testing.assert_allclose(b, a, rtol=2e-6, atol=1e-7 * float(a.max()))
