"""Lossless codec: the table's values, in its own precision, through shuffle + gzip.

A float32 table is stored as float32 and a float64 one as float64;
:meth:`LosslessTable.decode` gives that precision back unless asked for another.  Shuffle
regroups the bytes of each value by significance (Ng & Stroustrup-style byte transposition,
HDF5 H5Z_FILTER_SHUFFLE) so deflate (RFC 1951, HDF5 H5Z_FILTER_DEFLATE) sees runs of equal
exponent bytes.  The round trip is bit-exact.  Zstd or Blosc would need
the ``hdf5plugin`` package, which this project does not depend on.
"""

from __future__ import annotations

from typing import Any

import h5py
import numpy as np

from tables.codecs.base import (
    GZIP_LEVEL, EncodedTable, dense_values, read_array, read_mask, table_like, write_array, write_mask,
)
from tables.codecs.errors import CodecError
from tables.precision import kept_dtype
from tables.table import Table


class LosslessTable(EncodedTable):
    """Values stored with shuffle + gzip in the table's precision; decodes bit-exactly.

    Evaluation interpolates the held values directly (no decode step beyond wrapping them).
    """

    codec = "lossless"

    def _write(self, group: h5py.Group) -> None:
        write_array(group, "values", self._values, int(self.params.get("level", GZIP_LEVEL)))
        write_mask(group, self._mask)

    def _read(self, group: h5py.Group) -> None:
        values = np.asarray(read_array(group, "values"))
        self._values = values.astype(kept_dtype(values.dtype), copy=False)
        self._mask = read_mask(group)

    def decode(self, dtype: Any = None) -> Table:
        """The table, bit-exact: by default (``dtype=None``) in the precision it was
        encoded from; float32 or float64 on request."""
        return table_like(self.param, self._values.copy(), self._mask.copy(), self.method, "lossless", dtype)

    def error_bound(self) -> tuple[float, float]:
        """(relative, absolute) bound on |decoded - original| at the nodes: exact, (0, 0)."""
        return 0.0, 0.0


def encode_lossless(table: Table, level: int = GZIP_LEVEL) -> LosslessTable:
    """Encode ``table`` losslessly (gzip ``level`` 1-9 after byte shuffling)."""
    if not 1 <= int(level) <= 9:
        raise CodecError(f"level must be an integer in [1, 9]; got {level!r}")
    values, mask = dense_values(table, dtype=None)
    enc = LosslessTable(table.param, table.channels, table.method, {"level": int(level)})
    enc._values, enc._mask = values, mask
    return enc
