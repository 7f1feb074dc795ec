"""A writer killed after it wrote objects past the end-of-allocation address its
superblock last recorded: the cleared copy raises that address to the file's size, so
recovery reads the objects ("addr overflow" otherwise; seen in the kill test)."""

from __future__ import annotations

import struct

import h5py
import numpy as np
import pytest

from tables.h5safe import WRITER_FLAGS, cleared_copy, lookup3, read_superblock


def _shrink_eoa(path, by: int) -> None:
    """Lower a v2/v3 superblock's end-of-allocation address by ``by`` bytes and flag a writer."""
    sb = read_superblock(path)
    with open(path, "r+b") as fh:
        fh.seek(sb.offset)
        raw = bytearray(fh.read(96))
        size_o = raw[9]
        at = 12 + 2 * size_o
        eoa = int.from_bytes(raw[at:at + size_o], "little")
        raw[at:at + size_o] = (eoa - by).to_bytes(size_o, "little")
        raw[11] |= WRITER_FLAGS & 0xFF
        raw[sb.checksum_span:sb.checksum_span + 4] = struct.pack("<I", lookup3(bytes(raw[:sb.checksum_span])))
        fh.seek(sb.offset)
        fh.write(raw)


def test_the_cleared_copy_reaches_objects_past_the_recorded_end(tmp_path):
    path, copy = str(tmp_path / "a.h5"), str(tmp_path / "b.h5")
    data = np.arange(4000, dtype=np.float64)
    with h5py.File(path, "w", libver="latest") as f:
        f.create_dataset("log", data=np.zeros(10))
        f.create_dataset("late", data=data)  # the last object written: it ends at the file's end
    _shrink_eoa(path, 8 * 2000)
    with pytest.raises(Exception):
        cleared = str(tmp_path / "plain.h5")
        import shutil

        shutil.copyfile(path, cleared)
        sb = read_superblock(cleared)
        with open(cleared, "r+b") as fh:  # clear the flags only, as before the fix
            fh.seek(sb.offset)
            raw = bytearray(fh.read(96))
            raw[11] &= ~WRITER_FLAGS & 0xFF
            raw[sb.checksum_span:sb.checksum_span + 4] = struct.pack("<I", lookup3(bytes(raw[:sb.checksum_span])))
            fh.seek(sb.offset)
            fh.write(raw)
        with h5py.File(cleared, "r") as f:
            f["late"][...]
    cleared_copy(path, copy)
    with h5py.File(copy, "r") as f:
        np.testing.assert_array_equal(f["late"][...], data)
    assert not read_superblock(copy).writer_open
