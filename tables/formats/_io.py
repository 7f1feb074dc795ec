"""Safe binary reading helpers shared by the format readers.

Every read is checked against the file length *before* anything is allocated, and a failure
raises :class:`tables.errors.FormatError` naming the file, the field and the problem.
"""

from __future__ import annotations

import os
from typing import BinaryIO

import numpy as np

from tables.errors import FormatError

#: Refuse single fields larger than this (bytes), whatever the header claims.
MAX_FIELD_BYTES = 1 << 32


def file_size(path: str | os.PathLike) -> int:
    """Size of ``path`` in bytes (FormatError if it is missing or not a regular file)."""
    try:
        st = os.stat(path)
    except OSError as exc:
        raise FormatError(path, "<file>", f"cannot stat: {exc.strerror}") from None
    if not os.path.isfile(path):
        raise FormatError(path, "<file>", "not a regular file")
    return int(st.st_size)


def read_exact(fh: BinaryIO, path, field: str, offset: int, nbytes: int, size: int) -> bytes:
    """Read exactly ``nbytes`` at ``offset`` after checking ``offset + nbytes <= size``."""
    if offset < 0 or nbytes < 0 or offset + nbytes > size:
        raise FormatError(path, field, f"needs bytes [{offset}, {offset + nbytes}) but the file has {size}")
    if nbytes > MAX_FIELD_BYTES:
        raise FormatError(path, field, f"{nbytes} bytes exceeds the {MAX_FIELD_BYTES}-byte field limit")
    fh.seek(offset)
    data = fh.read(nbytes)
    if len(data) != nbytes:
        raise FormatError(path, field, f"short read: wanted {nbytes} bytes, got {len(data)}")
    return data


def read_array(fh: BinaryIO, path, field: str, offset: int, dtype: np.dtype, count: int, size: int) -> np.ndarray:
    """``count`` items of ``dtype`` at ``offset``, bounds-checked, as a fresh (writable) array."""
    dtype = np.dtype(dtype)
    raw = read_exact(fh, path, field, offset, int(count) * dtype.itemsize, size)
    return np.frombuffer(raw, dtype=dtype, count=int(count)).copy()
