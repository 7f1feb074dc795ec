"""Lossless codec: bit-exact round trip in memory and through HDF5; exact stored size."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from _codec_cases import CASES, case_table
from tables.codecs import CodecError, CodecFormatError, encode, load
from tables.codecs.base import payload_nbytes


@pytest.mark.parametrize("case", CASES)
def test_lossless_round_trip_is_bit_exact(case, tmp_path):
    table = case_table(case)
    enc = encode(table, "lossless")
    assert np.array_equal(enc.decode().values, table.values)
    path = tmp_path / "t.h5"
    with h5py.File(path, "w") as f:
        enc.to_hdf5(f.create_group("t"))
    with h5py.File(path, "r") as f:
        back = load(f["t"])
        assert payload_nbytes(f["t"]) == enc.nbytes
    dec = back.decode()
    assert dec.values.tobytes() == table.values.tobytes()
    assert np.array_equal(dec.mask, table.mask)
    assert dec.param.shape == table.param.shape


def test_lossless_compresses_and_evaluates_like_the_table():
    table = case_table("mix")
    enc = encode(table, "lossless", level=9)
    assert 0 < enc.nbytes < table.values.nbytes
    assert enc.encode_seconds >= 0.0
    rng = np.random.default_rng(1)
    wi = rng.normal(size=(500, 3))
    wo = rng.normal(size=(500, 3))
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    assert np.array_equal(enc.eval(wi, wo), table.eval(wi, wo))


def test_lossless_keeps_the_mask():
    table = case_table("ggx")
    mask = table.mask.copy()
    mask[3:5, 2:9, :] = False
    from tables import Table

    masked = Table(table.param, table.values, mask)
    dec = encode(masked, "lossless").decode()
    assert np.array_equal(dec.mask, mask)


def test_bad_codec_names_and_groups(tmp_path):
    with pytest.raises(CodecError, match="unknown codec"):
        encode(case_table("ggx"), "zip")
    with pytest.raises(CodecError, match="level"):
        encode(case_table("ggx"), "lossless", level=12)
    with h5py.File(tmp_path / "x.h5", "w") as f:
        g = f.create_group("nothing")
        with pytest.raises(CodecFormatError, match="unknown codec"):
            load(g)
