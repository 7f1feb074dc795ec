"""Writing RGL-EPFL ``tensor_file`` materials (``.bsdf``) from a :class:`tables.warped.WarpedTable`.

The container (its magic, version and dtype codes, defined here and read by
:mod:`tables.formats.rgl`) is a header of field descriptions followed by each field's
C-order data at an offset aligned to 8 bytes, after the header.  :func:`write_rgl` writes
the fields the database's files carry, in their order: ``version``, ``description``,
``phi_i``, ``theta_i``, ``sigma``, ``ndf``, ``vndf``, ``luminance``, ``rgb`` (or ``spectra``
and ``wavelengths``), ``jacobian`` and ``valid`` (one bit a luminance sample, little-endian
bit order), all floats as float32.  Isotropy is not a field: the format reads it from
``phi_i`` (one or two azimuths; Dupuy & Jakob 2018, Sec. 6).  Rewriting any of the 8
shipped files from what :func:`tables.formats.rgl.read_rgl` gives reproduces it byte for byte.
"""

from __future__ import annotations

import os
import struct
from typing import Sequence

import numpy as np

from tables.atomic import replace, temp_name
from tables.errors import FormatError
from tables.warped import WarpedTable

MAGIC = b"tensor_file\x00"
DTYPES = {1: "<u1", 2: "<i1", 3: "<u2", 4: "<i2", 5: "<u4", 6: "<i4", 7: "<u8", 8: "<i8",
          9: "<f2", 10: "<f4", 11: "<f8"}
CODES = {np.dtype(v): k for k, v in DTYPES.items()}
#: Data offsets are multiples of this (as in the database's files).
ALIGN = 8


def _aligned(n: int) -> int:
    return -(-n // ALIGN) * ALIGN


def tensor_bytes(fields: Sequence[tuple[str, np.ndarray]]) -> bytes:
    """The ``tensor_file`` v1.0 image of named arrays, in the given order.

    Parameters
    ----------
    fields : sequence of (name, ndarray)
        ASCII names; arrays of a dtype in :data:`DTYPES` (little-endian), any shape.
    """
    header = bytearray(MAGIC + bytes([1, 0]) + struct.pack("<I", len(fields)))
    arrays = [(name.encode("ascii"), np.ascontiguousarray(a, dtype=np.dtype(a.dtype).newbyteorder("<")))
              for name, a in fields]
    size = len(header) + sum(2 + len(n) + 2 + 1 + 8 + 8 * a.ndim for n, a in arrays)
    offset, body = _aligned(size), bytearray()
    for name, a in arrays:
        header += struct.pack("<H", len(name)) + name
        header += struct.pack("<HBQ", a.ndim, CODES[a.dtype], offset) + struct.pack(f"<{a.ndim}Q", *a.shape)
        body += bytes(offset - size - len(body)) + a.tobytes()
        offset = _aligned(size + len(body))
    return bytes(header + body)


def _check(path: str | os.PathLike, name: str, a: np.ndarray, allow_negative: bool = False) -> None:
    """FormatError unless every value of ``a`` is finite (and >= 0 unless allowed)."""
    bad = ~np.isfinite(a)
    if np.any(bad):
        raise FormatError(path, name, f"{int(bad.sum())} values are not finite; refusing to write")
    if not allow_negative and np.any(a < 0.0):
        raise FormatError(path, name, f"{int(np.sum(a < 0.0))} values are negative (min {float(a.min()):.6g}); "
                          "refusing to write (allow_negative=True keeps them, as some database files do)")


def rgl_fields(table: WarpedTable, path: str | os.PathLike = "<memory>",
               allow_negative: bool = False) -> list[tuple[str, np.ndarray]]:
    """The fields :func:`write_rgl` writes for ``table``, validated (see there)."""
    if not isinstance(table, WarpedTable):
        raise FormatError(path, "<table>", f"an RGL file holds a WarpedTable; got {type(table).__name__}")
    g = table.grid
    spectral = table.wavelengths_nm is not None
    if not spectral and table.channels != 3:
        raise FormatError(path, "rgb", f"{table.channels} channels without wavelengths: the format holds "
                          "RGB (3 channels) or spectra (wavelengths_nm given)")
    if g.resolution[0] != g.resolution[1]:
        raise FormatError(path, "rgb", f"unit square {g.resolution} is not square, as the format requires")
    key = "spectra" if spectral else "rgb"
    for name, a in (("ndf", g.ndf), ("sigma", g.sigma), ("vndf", g.vndf), ("luminance", table.luminance)):
        _check(path, name, a)
    _check(path, key, table.values, allow_negative)
    f32 = np.float32
    fields = [("version", np.array([1, 0], np.uint32)),
              ("description", np.frombuffer(table.description.encode("utf-8"), np.uint8)),
              ("phi_i", g.phi_i.astype(f32)), ("theta_i", g.theta_i.astype(f32)),
              ("sigma", g.sigma.astype(f32)), ("ndf", g.ndf.astype(f32)), ("vndf", g.vndf.astype(f32)),
              ("luminance", table.luminance.astype(f32)), (key, table.values.astype(f32))]
    if spectral:
        fields.append(("wavelengths", np.asarray(table.wavelengths_nm, f32)))
    valid = np.packbits(table.valid.ravel(), bitorder="little")
    return fields + [("jacobian", np.array([int(table.jacobian)], np.uint8)), ("valid", valid)]


def write_rgl(path: str | os.PathLike, table: WarpedTable, allow_negative: bool = False) -> str:
    """Write ``table`` as an RGL-EPFL ``.bsdf`` tensor file; returns the path.

    ``read_rgl(write_rgl(p, t))`` equals ``t`` to float32 precision (every array; its
    evaluations then agree to float32 rounding).  The file is written aside and renamed
    into place, so ``path`` never holds a partial file.

    Parameters
    ----------
    path : str or os.PathLike
    table : WarpedTable
        RGB (3 channels) or spectral (``wavelengths_nm``), on a square unit-square grid.
    allow_negative : bool
        Write negative stored values (RGB files of saturated colours carry some, down to
        -0.0997 in ``cg_sunflower_rgb``; the evaluation clamps f_r at 0).  Default: refuse.

    Raises
    ------
    FormatError
        A value (stored values, NDF, σ, VNDF, luminance) is not finite, a stored value is
        negative (unless allowed), the channels are neither RGB nor spectral, or the unit
        square is not square.
    """
    data = tensor_bytes(rgl_fields(table, path, allow_negative))
    target = os.fspath(path)
    tmp = temp_name(target, "bsdf")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
        replace(tmp, target)
    except OSError as exc:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise FormatError(target, "<file>", f"cannot write: {exc.strerror}") from None
    return target
