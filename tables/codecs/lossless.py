"""Lossless codec: the table's float64 values through the HDF5 shuffle + gzip filters.

Shuffle regroups the bytes of each float64 by significance (Ng & Stroustrup-style byte
transposition, HDF5 H5Z_FILTER_SHUFFLE) so deflate (RFC 1951, HDF5 H5Z_FILTER_DEFLATE)
sees runs of equal exponent bytes.  The round trip is bit-exact.  Zstd or Blosc would need
the ``hdf5plugin`` package, which this project does not depend on.
"""

from __future__ import annotations

import h5py
import numpy as np

from tables.codecs.base import (
    GZIP_LEVEL, EncodedTable, dense_values, read_array, read_mask, table_like, write_array, write_mask,
)
from tables.codecs.errors import CodecError
from tables.table import Table


class LosslessTable(EncodedTable):
    """Float64 values stored with shuffle + gzip; decodes bit-exactly.

    Evaluation interpolates the held values directly (no decode step beyond wrapping them).
    """

    codec = "lossless"

    def _write(self, group: h5py.Group) -> None:
        write_array(group, "values", self._values, int(self.params.get("level", GZIP_LEVEL)))
        write_mask(group, self._mask)

    def _read(self, group: h5py.Group) -> None:
        self._values = np.asarray(read_array(group, "values"), dtype=np.float64)
        self._mask = read_mask(group)

    def decode(self) -> Table:
        return table_like(self.param, self._values.copy(), self._mask.copy(), self.method, "lossless")

    def error_bound(self) -> tuple[float, float]:
        """(relative, absolute) bound on |decoded - original| at the nodes: exact, (0, 0)."""
        return 0.0, 0.0


def encode_lossless(table: Table, level: int = GZIP_LEVEL) -> LosslessTable:
    """Encode ``table`` losslessly (gzip ``level`` 1-9 after byte shuffling)."""
    if not 1 <= int(level) <= 9:
        raise CodecError(f"level must be an integer in [1, 9]; got {level!r}")
    values, mask = dense_values(table)
    enc = LosslessTable(table.param, table.channels, table.method, {"level": int(level)})
    enc._values, enc._mask = values, mask
    return enc
