"""MERL BRDF database ``.binary`` files (Matusik et al. 2003), read and write.

Layout (little-endian): an int32 header (n_theta_h, n_theta_d, n_phi_d) = (90, 90, 180),
then 3 x n float64 (n = 90·90·180 = 1,458,000), planar: all R, then all G, then all B.
Cell (iθh, iθd, iφd) has flat index ``iφd + n_phi_d·iθd + n_theta_d·n_phi_d·iθh``
(= iφd + 180 iθd + 16200 iθh).  Indices of a direction pair (Rusinkiewicz half/diff angles):

* ``iθh = floor(sqrt(θh/(π/2))·90)`` (square-root warp),
* ``iθd = floor(θd/(π/2)·90)``,
* ``iφd = floor(φd'/π·180)`` with φd' = φd folded into [0, π) (reciprocity),

each clamped to its range.  Stored numbers are scaled: f_r = raw·s with s = 1/1500,
1.15/1500, 1.66/1500 for R, G, B.  Negative raw values mark invalid cells (masked).

The table uses :func:`tables.param.halfdiff3`: the node of bin i is the bin centre, so
nearest-node lookup reproduces the floor indexing above.

References
----------
W. Matusik, H. Pfister, M. Brand, L. McMillan, "A Data-Driven Reflectance Model",
ACM TOG 22(3) (SIGGRAPH 2003); the database's reference reader ``BRDFRead.cpp``.
"""

from __future__ import annotations

import math
import os

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tables.errors import FormatError
from tables.formats._io import file_size, read_array
from tables.param import HalfDiff3, halfdiff3
from tables.table import Table

#: The only header the database uses.
MERL_SHAPE = (90, 90, 180)
#: f_r = raw · scale, per channel R, G, B.
SCALE = np.array([1.0 / 1500.0, 1.15 / 1500.0, 1.66 / 1500.0])
HEADER = np.dtype("<i4")
VALUE = np.dtype("<f8")


def merl_index(theta_h: ArrayLike, theta_d: ArrayLike, phi_d: ArrayLike) -> NDArray[np.int64]:
    """Flat MERL cell index of half/diff angles (radians), any broadcastable shapes.

    ``iφd + 180 iθd + 16200 iθh`` with the bin rules of the module docstring.
    """
    nh, nd, npd = MERL_SHAPE
    th = np.asarray(theta_h, dtype=np.float64)
    td = np.asarray(theta_d, dtype=np.float64)
    pd = np.mod(np.asarray(phi_d, dtype=np.float64), math.pi)
    ih = np.clip(np.floor(np.sqrt(np.maximum(th, 0.0) / (math.pi / 2)) * nh), 0, nh - 1).astype(np.int64)
    idd = np.clip(np.floor(td / (math.pi / 2) * nd), 0, nd - 1).astype(np.int64)
    ip = np.clip(np.floor(pd / math.pi * npd), 0, npd - 1).astype(np.int64)
    return ip + npd * idd + nd * npd * ih


def read_merl(path: str | os.PathLike, method: str = "linear") -> Table:
    """Read a MERL ``.binary`` file into an RGB :class:`Table` (halfdiff3, 1/sr).

    Raises
    ------
    FormatError
        Header not three positive int32, a size that does not match the header, or
        non-finite values.
    """
    size = file_size(path)
    with open(path, "rb") as fh:
        dims = read_array(fh, path, "header", 0, HEADER, 3, size)
        if np.any(dims <= 0) or np.any(dims > 100000):
            raise FormatError(path, "header", f"dimensions must be positive int32 <= 100000; got {dims.tolist()}")
        n = int(dims[0]) * int(dims[1]) * int(dims[2])
        expected = HEADER.itemsize * 3 + 3 * n * VALUE.itemsize
        if size != expected:
            raise FormatError(path, "values", f"header {dims.tolist()} needs a {expected}-byte file; got {size} bytes")
        raw = read_array(fh, path, "values", 12, VALUE, 3 * n, size)
    if not np.all(np.isfinite(raw)):
        raise FormatError(path, "values", f"{int(np.sum(~np.isfinite(raw)))} non-finite values")
    planar = raw.reshape(3, *dims)
    valid = np.all(planar >= 0.0, axis=0)
    values = np.where(valid[..., None], np.moveaxis(planar, 0, -1) * SCALE, 0.0)
    return Table(halfdiff3(*(int(d) for d in dims)), values, valid, method=method,
                 provenance={"source": os.fspath(path), "format": "merl-binary"}, name=os.path.basename(path))


def write_merl(path: str | os.PathLike, table: Table) -> None:
    """Write an RGB halfdiff3 :class:`Table` as a MERL ``.binary`` file (masked cells -> -1).

    Raises
    ------
    FormatError
        If the table is not halfdiff3 with 3 channels or its axes are not the cell-centred
        layout the format implies.
    """
    p = table.param
    if not isinstance(p, HalfDiff3) or table.channels != 3:
        raise FormatError(path, "table", f"MERL needs an RGB halfdiff3 table; got {p!r} with {table.channels} channels")
    ref = halfdiff3(*p.shape)
    for a, b in zip(p.axes, ref.axes):
        if a.size != b.size or not np.allclose(a.nodes, b.nodes, rtol=0, atol=1e-12) or a.warp != b.warp:
            raise FormatError(path, a.name, "axis is not the cell-centred MERL layout")
    values = np.asarray(table.values[...], dtype=np.float64) / SCALE
    raw = np.where(table.mask[..., None], values, -1.0)
    with open(path, "wb") as fh:
        fh.write(np.asarray(p.shape, dtype=HEADER).tobytes())
        fh.write(np.ascontiguousarray(np.moveaxis(raw, -1, 0), dtype=VALUE).tobytes())
