"""Quantized codecs meet the pointwise bound they claim, at the nodes and between them."""

from __future__ import annotations

import math

import h5py
import numpy as np
import pytest

from _codec_cases import CASES, case_table
from tables.codecs import CodecError, encode, load
from tables.codecs.quantize import round_mantissa
from tables.metrics import sample_pairs

MODES = [("log-u16", {}), ("log-u16", {"step": 1 / 16}), ("float16", {}), ("mantissa", {"bits": 10}),
         ("mantissa", {"bits": 4})]


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("mode,kw", MODES)
def test_quantized_meets_its_claimed_bound(case, mode, kw):
    table = case_table(case)
    enc = encode(table, "quantized", mode=mode, **kw)
    rel, abs_ = enc.error_bound()
    f = np.asarray(table.values)[table.mask]
    g = np.asarray(enc.decode().values)[table.mask]
    assert np.all(np.abs(g - f) <= rel * f + abs_)
    # Between nodes: linear interpolation is a convex combination, so the bound carries over.
    wi, wo = sample_pairs(4000, seed=3)
    fq, gq = table.eval(wi, wo), enc.eval(wi, wo)
    assert np.all(np.abs(gq - fq) <= rel * fq + abs_ + 1e-12 * fq)
    assert enc.nbytes < table.values.nbytes


def test_quantized_bounds_are_tight_enough_to_mean_something():
    table = case_table("ggx")
    assert encode(table, "quantized", mode="log-u16").error_bound()[0] < 2e-4
    assert encode(table, "quantized", mode="float16").error_bound()[0] == pytest.approx(2.0 ** -11)
    assert encode(table, "quantized", mode="mantissa", bits=7).error_bound()[0] == pytest.approx(2.0 ** -8)


def test_mantissa_rounding_by_hand():
    # 2 explicit bits: the representable values in [1, 2) are 1, 1.25, 1.5, 1.75.
    x = np.array([1.0, 1.125, 1.3125, 1.9999, 0.0, 3.0e-300])
    r = round_mantissa(x, 2)
    assert r[0] == 1.0
    assert r[1] == 1.25  # 1.125 is the tie between 1 and 1.25: rounds up
    assert r[2] == 1.25  # below the 1.375 tie
    assert r[3] == 2.0  # carry into the next binade
    assert r[4] == 0.0
    assert abs(r[5] - x[5]) <= 2.0 ** -3 * x[5]


@pytest.mark.parametrize("mode", ["log-u16", "float16", "mantissa"])
def test_quantized_hdf5_round_trip(mode, tmp_path):
    table = case_table("mix")
    enc = encode(table, "quantized", mode=mode)
    with h5py.File(tmp_path / "q.h5", "w") as f:
        enc.to_hdf5(f.create_group("q"))
    with h5py.File(tmp_path / "q.h5", "r") as f:
        back = load(f["q"])
    assert np.array_equal(back.decode().values, enc.decode().values)
    assert back.error_bound() == enc.error_bound()


def test_quantized_rejects_bad_parameters():
    table = case_table("ggx")
    with pytest.raises(CodecError, match="mode"):
        encode(table, "quantized", mode="int8")
    with pytest.raises(CodecError, match="bits"):
        encode(table, "quantized", mode="mantissa", bits=60)
    with pytest.raises(CodecError, match="eps"):
        encode(table, "quantized", mode="log-u16", eps=0.0)
    with pytest.raises(CodecError, match="step"):
        encode(table, "quantized", mode="log-u16", step=1e-9)


def test_coarse_log_step_bound_and_compactness():
    table = case_table("mix")
    fine = encode(table, "quantized", mode="log-u16")
    coarse = encode(table, "quantized", mode="log-u16", step=1 / 16)
    assert coarse.error_bound(np.float64)[0] == pytest.approx(math.expm1(1 / 32), rel=1e-9)  # + 2^-24 in float32
    assert coarse.nbytes < 0.5 * fine.nbytes
    eighth = encode(table, "quantized", mode="log-u16", step=1 / 8)
    assert eighth._codes.dtype == np.uint8  # <= 255 codes: one byte each
