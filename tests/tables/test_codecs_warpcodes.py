"""The warped-codes codec: a WarpedTable's values as signed-log int16 codes (tables.codecs.warpcodes)."""

from __future__ import annotations

import io
import math
import pathlib

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.brdf import from_spec
from tables.codecs import load
from tables.codecs.errors import CodecError, CodecFormatError
from tables.codecs.warpcodes import WarpedCodes, _channel_planes, encode_warped, signed_exp, signed_log
from tables.metrics import cosine_weighted_rel_rmse, sample_pairs
from tables.warped import WarpedTable

GOLD = {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "fresnel": {"conductor": {"material": "Au"}}}
RGL = pathlib.Path(__file__).resolve().parents[2].parent / "shared" / "data" / "measured" / "rgl"


@pytest.fixture(scope="module")
def gold_table() -> WarpedTable:
    return WarpedTable.from_brdf(from_spec(GOLD), theta_i=np.radians([0.0, 20.0, 40.0, 60.0, 80.0]),
                                 resolution=16, vndf_resolution=64)


def _error(a, b, n=8192):
    wi, wo = sample_pairs(n, seed=5)
    return cosine_weighted_rel_rmse(a.eval(wi, wo), b.eval(wi, wo), wi[:, 2])


def _roundtrip(enc: WarpedCodes) -> WarpedCodes:
    with h5py.File(io.BytesIO(), "w") as f:
        enc.to_hdf5(f.create_group("t"))
        return load(f["t"])


def test_signed_log_reference_values_and_inverse():
    eps = np.array([2.0])
    np.testing.assert_allclose(signed_log(np.array([0.0, 2.0 * (math.e - 1.0), -2.0 * (math.e - 1.0)]), eps),
                               [0.0, 1.0, -1.0], atol=1e-15)
    v = np.array([-3.0, -1e-9, 0.0, 1e-6, 5.0, 1e4])
    np.testing.assert_allclose(signed_exp(signed_log(v, eps), eps), v, rtol=1e-12, atol=1e-18)


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 5), st.integers(0, 2 ** 31 - 1))
def test_channel_planes_are_an_integer_bijection(channels, seed):
    q = np.random.default_rng(seed).integers(-16000, 16000, (1, 2, channels, 3, 4))
    assert np.array_equal(_channel_planes(_channel_planes(q), inverse=True), q)


def test_codes_are_within_half_a_step_and_the_error_follows_the_step(gold_table):
    fine, coarse = encode_warped(gold_table, 1.0 / 32.0), encode_warped(gold_table, 1.0 / 8.0)
    eps = fine.eps[None, None, :, None, None]
    dy = signed_log(fine.values(), eps) - signed_log(gold_table.values, eps)
    assert np.max(np.abs(dy)) <= 0.5 / 32.0 + 1e-9
    assert _error(gold_table, fine) < 0.01 < _error(gold_table, coarse) < 0.05
    assert fine.nbytes > coarse.nbytes


def test_hdf5_round_trip_is_exact_and_bytes_count_every_dataset(gold_table):
    enc = encode_warped(gold_table, 1.0 / 16.0)
    back = _roundtrip(enc)
    assert isinstance(back, WarpedCodes) and np.array_equal(back.codes, enc.codes)
    wi, wo = sample_pairs(2048, seed=3)
    np.testing.assert_array_equal(back.eval(wi, wo), enc.eval(wi, wo))
    # payload: θi, φi (float32), one row each of D and σ (float16), the codes, step + ε (float32)
    g = gold_table.grid
    floor = 4 * (g.theta_i.size + g.phi_i.size) + 2 * (g.ndf.shape[1] + g.sigma.shape[1]) + 4 * (1 + enc.channels)
    assert floor < enc.nbytes < floor + 2 * enc.codes.size
    assert enc.nbytes < gold_table.nbytes / 8


def test_negative_stored_values_keep_their_sign(gold_table):
    values = gold_table.values.copy()
    values[:, :, :, 0, :] = -0.01  # the RGL files hold small negatives that bilinear interpolation uses
    table = WarpedTable(gold_table.grid, values)
    dec = encode_warped(table, 1.0 / 32.0).values()
    assert np.all(dec[:, :, :, 0, :] < 0.0)
    np.testing.assert_allclose(dec[:, :, :, 0, :], -0.01, rtol=0.02)


@pytest.mark.skipif(not (RGL / "paper_white_rgb.bsdf").exists(), reason="RGL data not present")
def test_an_rgl_file_within_two_percent_of_itself_in_a_few_kb():
    from tables.formats.rgl import read_rgl

    material = read_rgl(RGL / "paper_white_rgb.bsdf")
    enc = encode_warped(material, 1.0 / 16.0)
    assert enc.nbytes < 8 * 1024  # the file: 659 KB
    assert _error(material, enc) < 0.02  # against the material's own eval


def test_bad_input_is_refused(gold_table):
    with pytest.raises(CodecError, match="WarpedTable"):
        encode_warped(from_spec(GOLD))
    with pytest.raises(CodecError, match="step"):
        encode_warped(gold_table, 2.0)
    with pytest.raises(CodecError, match="step .* too small"):
        encode_warped(gold_table, 1e-4)
    zero = WarpedTable(gold_table.grid, np.zeros_like(gold_table.values))
    with pytest.raises(CodecError, match="0 at every node"):
        encode_warped(zero)
    enc = encode_warped(gold_table)
    with h5py.File(io.BytesIO(), "w") as f:
        enc.to_hdf5(f.create_group("t"))
        del f["t/codes"]
        f["t"].create_dataset("codes", data=np.zeros((2, 2), np.int8))
        with pytest.raises(CodecFormatError, match="int16"):
            load(f["t"])


def _replace(g, key, data):
    del g[key]
    g.create_dataset(key, data=data)


@pytest.mark.parametrize("label, mutate, match", [
    ("empty ndf", lambda g: _replace(g, "ndf", np.zeros((0, 4), np.float16)), "does not expand"),
    ("ndf_rows not an integer", lambda g: g.attrs.__setitem__("ndf_rows", "x"), "@ndf_rows must be an integer"),
    ("codec_params missing", lambda g: g.attrs.__delitem__("codec_params"), "codec_params unreadable"),
    ("theta_i of the wrong length", lambda g: _replace(g, "theta_i", np.array([0.0], np.float32)), "shape"),
])
def test_a_damaged_group_raises_codec_format_error_naming_it(gold_table, label, mutate, match):
    enc = encode_warped(gold_table)
    with h5py.File(io.BytesIO(), "w") as f:
        enc.to_hdf5(f.create_group("t"))
        mutate(f["t"])
        with pytest.raises(CodecFormatError, match=match):
            load(f["t"])
