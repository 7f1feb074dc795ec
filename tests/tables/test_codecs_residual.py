"""The residual codec: a factored base times an int8 log-ratio table (tables.codecs.residual)."""

from __future__ import annotations

import io

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from sim.brdf import from_spec
from tables.codecs.errors import CodecError, CodecFormatError
from tables.codecs.factored import factored_from_brdf
from tables.codecs.residual import ResidualBRDF, delta_codes, fill_below_horizon, residual_from_brdf, undelta_codes
from tables.metrics import cosine_weighted_rel_rmse, sample_pairs

GOLD = {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "fresnel": {"conductor": {"material": "Au"}}}
#: A clear coat over a coloured Lambertian (the RGL paints' structure): the coat's Fresnel
#: transmission makes the base non-Lambertian, which a 1-lobe factored base does not hold.
PAINT = {"model": "layered", "coat": {"eta": 1.5, "alpha": 0.08},
         "base": {"model": "lambertian", "albedo": [0.6, 0.3, 0.1]}}


@pytest.fixture(scope="module")
def paint():
    brdf = from_spec(PAINT)
    base = factored_from_brdf(brdf, samples=4096, seed=1, nodes=(32, 16, 16, 16), iterations=3, polish=2)
    return brdf, base


def _error(brdf, model, n=8192):
    wi, wo = sample_pairs(n, seed=9)
    return cosine_weighted_rel_rmse(brdf.eval(wi, wo), model.eval(wi, wo), wi[:, 2])


def test_the_residual_table_removes_most_of_what_the_base_misses(paint):
    brdf, base = paint
    enc = residual_from_brdf(brdf, (16, 16, 16), base=base)
    before, after = _error(brdf, base), _error(brdf, enc)
    assert after < 0.5 * before, (before, after)
    finer = residual_from_brdf(brdf, (24, 24, 24), base=base)
    assert _error(brdf, finer) < after  # a finer residual grid does better
    assert finer.nbytes > enc.nbytes > base.nbytes


def test_bytes_count_the_base_the_codes_and_the_scalars(paint):
    brdf, base = paint
    enc = residual_from_brdf(brdf, (12, 12, 12), base=base)
    assert enc.nbytes >= base.nbytes + 8  # two float32 scalars at least beside the base
    assert enc.nbytes < base.nbytes + 8 + enc.codes.size + 2048  # int8 codes, compressed, plus filter overhead


def test_hdf5_round_trip_evaluates_identically(paint):
    brdf, base = paint
    enc = residual_from_brdf(brdf, (12, 12, 12), base=base)
    wi, wo = sample_pairs(4096, seed=3)
    with h5py.File(io.BytesIO(), "w") as f:
        enc.to_hdf5(f.create_group("t"))
        back = ResidualBRDF.from_hdf5(f["t"])
    np.testing.assert_array_equal(back.codes, enc.codes)
    np.testing.assert_array_equal(back.eval(wi, wo), enc.eval(wi, wo))


def test_non_negative_zero_below_the_horizon_and_finite(paint):
    brdf, base = paint
    enc = residual_from_brdf(brdf, (12, 12, 12), base=base)
    wi, wo = sample_pairs(4096, seed=4)
    v = enc.eval(wi, wo)
    assert np.all(np.isfinite(v)) and np.all(v >= 0.0)
    below = wo * np.array([1.0, 1.0, -1.0])
    assert np.all(enc.eval(wi, below) == 0.0)
    assert enc.eval(wi.reshape(64, 64, 3), wo.reshape(64, 64, 3)).shape == (64, 64, 3)  # n-d input


def test_a_gold_base_needs_almost_no_correction():
    gold = from_spec(GOLD)
    base = factored_from_brdf(gold, samples=4096, seed=2, nodes=(64, 16, 16, 16), iterations=3, polish=2)
    enc = residual_from_brdf(gold, (12, 12, 12), base=base)
    assert _error(gold, enc) <= _error(gold, base) + 0.01  # the correction does not hurt a good fit
    assert np.median(np.abs(enc.codes)) <= 2  # most codes within 2 steps (6 %) of zero


@settings(max_examples=60, deadline=None)
@given(arrays(np.int8, st.tuples(st.integers(1, 4), st.integers(1, 4), st.integers(1, 6), st.integers(1, 3)),
              elements=st.integers(-127, 127)))
def test_delta_coding_round_trips(codes):
    assert np.array_equal(undelta_codes(delta_codes(codes)), codes)


def test_below_horizon_nodes_take_the_last_value_above_along_theta_d():
    r = np.arange(2 * 4 * 1 * 1, dtype=float).reshape(2, 4, 1, 1)
    up = np.array([[True, True, False, False], [False, True, True, False]])[..., None]
    got = fill_below_horizon(r, up)[..., 0, 0]
    assert got.tolist() == [[0.0, 1.0, 1.0, 1.0], [0.0, 5.0, 6.0, 6.0]]


def test_bad_arguments_name_what_is_wrong(paint):
    brdf, base = paint
    with pytest.raises(CodecError, match="step"):
        residual_from_brdf(brdf, base=base, step=2.0)
    with pytest.raises(CodecError, match="shape"):
        residual_from_brdf(brdf, (1, 12, 12), base=base)
    aniso = from_spec({"model": "microfacet", "distribution": "ggx", "alpha": [0.1, 0.4],
                       "fresnel": {"conductor": {"material": "Au"}}})
    with pytest.raises(CodecError, match="isotropic"):
        residual_from_brdf(aniso, base=base)


def test_a_damaged_group_is_refused(paint):
    brdf, base = paint
    enc = residual_from_brdf(brdf, (12, 12, 12), base=base)
    with h5py.File(io.BytesIO(), "w") as f:
        enc.to_hdf5(f.create_group("t"))
        del f["t/codes"]
        f["t"].create_dataset("codes", data=np.zeros((3, 3), np.int8))
        with pytest.raises(CodecFormatError, match="codes"):
            ResidualBRDF.from_hdf5(f["t"])
        del f["t/scalars"]
        f["t"].create_dataset("scalars", data=np.array([-1.0, 1.0], np.float32))
        with pytest.raises(CodecFormatError):
            ResidualBRDF.from_hdf5(f["t"])
