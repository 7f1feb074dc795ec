"""RGL-EPFL measured BRDFs: the ``tensor_file`` container and its evaluation.

Container (little-endian): the 12-byte magic ``b"tensor_file\\0"``, version bytes (1, 0), a
u32 field count, then per field: u16 name length, the name, u16 ndim, u8 dtype code
(1 u8, 2 i8, 3 u16, 4 i16, 5 u32, 6 i32, 7 u64, 8 i64, 9 f16, 10 f32, 11 f64), u64 byte
offset of the data, ndim x u64 shape.  Data are C-order arrays at their offsets.

Evaluation (Dupuy & Jakob 2018, "An Adaptive Parameterization for Efficient Material
Acquisition and Rendering", ACM TOG 37(6), Secs. 4-6): with θ ↦ u = sqrt(θ/(π/2)) and
φ ↦ (φ + π)/(2π), the half vector h of (wi, wo) has unit coordinates u_m (for isotropic data
φh is taken relative to φi).  The VNDF warp of the slice (φi, θi) — a piecewise-bilinear
density on 128² nodes, blended linearly across the θi (and φi) slices — is inverted to the
unit-square point s (Sec. 5); the reflectance tensor ``rgb`` (or ``spectra``) is bilinear in
s and linear across θi/φi; when ``jacobian`` is set it is multiplied by D(h)/(4 σ(wi)) with
the tabulated NDF D and projected area σ (Eq. 4 and Sec. 6).  The product is f_r·cos θo
(the renderer convention of the database); :meth:`RGLMaterial.eval` divides by cos θo, so it
returns f_r in 1/sr without the cosine, as the DESIGN requires.

:class:`RGLMaterial` is a :class:`tables.warped.WarpedTable` read from a file, and
:func:`write_rgl` (from :mod:`tables.formats.rgl_write`) writes any WarpedTable back.
"""

from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tables.errors import FormatError, GridError
from tables.formats._io import file_size, read_array, read_exact
from tables.formats.rgl_write import DTYPES, MAGIC, write_rgl
from tables.warped import WarpedTable, WarpGrid

__all__ = ["RGLMaterial", "TensorField", "read_rgl", "read_tensor_file", "write_rgl", "MAGIC", "DTYPES"]

MAX_FIELDS = 1024
MAX_NDIM = 8
REQUIRED = ("theta_i", "phi_i", "ndf", "sigma", "vndf", "jacobian")


@dataclass(frozen=True)
class TensorField:
    """One field of a tensor file: dtype, shape and the data (a C-order ndarray)."""

    name: str
    dtype: np.dtype
    shape: tuple[int, ...]
    data: np.ndarray


def _field_header(fh, path, pos, size, index):
    """Parse field header ``index`` at byte ``pos``; returns (name, code, offset, shape, next pos)."""
    where = f"field header #{index}"
    (name_len,) = struct.unpack("<H", read_exact(fh, path, where, pos, 2, size))
    name_raw = read_exact(fh, path, where, pos + 2, name_len, size)
    try:
        name = name_raw.decode("ascii")
    except UnicodeDecodeError:
        raise FormatError(path, where, f"name is not ASCII: {name_raw[:40]!r}") from None
    pos += 2 + name_len
    ndim, code, offset = struct.unpack("<HBQ", read_exact(fh, path, name, pos, 11, size))
    if ndim > MAX_NDIM:
        raise FormatError(path, name, f"ndim {ndim} exceeds {MAX_NDIM}")
    if code not in DTYPES:
        raise FormatError(path, name, f"unknown dtype code {code}; allowed {sorted(DTYPES)}")
    shape = struct.unpack(f"<{ndim}Q", read_exact(fh, path, name, pos + 11, 8 * ndim, size))
    return name, code, offset, tuple(int(s) for s in shape), pos + 11 + 8 * ndim


def read_tensor_file(path: str | os.PathLike) -> dict[str, TensorField]:
    """Read every field of a ``tensor_file`` v1.0, bounds-checked.

    Raises
    ------
    FormatError
        Bad magic or version, too many fields, a field header or data extending past the
        end of the file, an unknown dtype, or a duplicate name.
    """
    size = file_size(path)
    fields: dict[str, TensorField] = {}
    with open(path, "rb") as fh:
        if read_exact(fh, path, "magic", 0, 12, size) != MAGIC:
            raise FormatError(path, "magic", "not a tensor_file (bad 12-byte magic)")
        major, minor, count = struct.unpack("<BBI", read_exact(fh, path, "version", 12, 6, size))
        if (major, minor) != (1, 0):
            raise FormatError(path, "version", f"unsupported version {major}.{minor}; expected 1.0")
        if count > MAX_FIELDS or 18 + count * 13 > size:
            raise FormatError(path, "field count", f"{count} fields cannot fit in {size} bytes")
        pos = 18
        for index in range(count):
            name, code, offset, shape, pos = _field_header(fh, path, pos, size, index)
            if name in fields:
                raise FormatError(path, name, "duplicate field name")
            n = math.prod(shape)
            dtype = np.dtype(DTYPES[code])
            data = read_array(fh, path, name, offset, dtype, n, size).reshape(shape)
            fields[name] = TensorField(name, dtype, shape, data)
    return fields


def _require(path, fields, name, ndim, kind="f"):
    if name not in fields:
        raise FormatError(path, name, "required field is missing")
    f = fields[name]
    if len(f.shape) != ndim or f.dtype.kind != kind:
        raise FormatError(path, name, f"expected a {ndim}-D {kind!r} array; got {f.dtype} shape {f.shape}")
    if f.dtype.kind == "f" and not np.all(np.isfinite(f.data)):
        raise FormatError(path, name, "contains non-finite values")
    return f.data


def _check_grid(path, name, shape, lead):
    if tuple(shape[:len(lead)]) != tuple(lead) or min(shape[-2:]) < 2:
        raise FormatError(path, name, f"shape {shape} must start with {tuple(lead)} and have >= 2 nodes per 2-D axis")


class RGLMaterial(WarpedTable):
    """An RGL-EPFL measured material (``*_rgb.bsdf`` or ``*_spec.bsdf``): a :class:`WarpedTable` read from a file.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.bsdf`` tensor file.

    Attributes
    ----------
    fields : dict of str -> TensorField
        Every field of the file, as read.
    description : str
    valid : ndarray of bool, shape like ``luminance``
        The unpacked per-sample validity bitmask (all True when the file has none).
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = os.fspath(path)
        self.fields = read_tensor_file(path)
        f = self.fields
        for name in REQUIRED:
            _require(path, f, name, 1 if name in ("theta_i", "phi_i", "jacobian") else
                     (2 if name in ("ndf", "sigma") else 4), "u" if name == "jacobian" else "f")
        spectral = "spectra" in f
        key = "spectra" if spectral else "rgb"
        spectra = _require(path, f, key, 5)
        phi, theta = f["phi_i"].data.astype(np.float64), f["theta_i"].data.astype(np.float64)
        for name, vals in (("phi_i", phi), ("theta_i", theta)):
            if vals.size < 1 or np.any(np.diff(vals) <= 0):
                raise FormatError(path, name, "must be non-empty and strictly increasing")
        lead = (phi.size, theta.size)
        _check_grid(path, "vndf", f["vndf"].shape, lead)
        _check_grid(path, key, spectra.shape, lead)
        _check_grid(path, "ndf", f["ndf"].shape, ())
        _check_grid(path, "sigma", f["sigma"].shape, ())
        if f["jacobian"].shape != (1,):
            raise FormatError(path, "jacobian", f"expected shape (1,); got {f['jacobian'].shape}")
        wavelengths = tuple(float(w) for w in _require(path, f, "wavelengths", 1)) if spectral else None
        if spectral and len(wavelengths) != spectra.shape[2]:
            raise FormatError(path, "wavelengths", f"{len(wavelengths)} values for {spectra.shape[2]} channels")
        description = bytes(f["description"].data).decode("utf-8", "replace") if "description" in f else ""
        node_shape = lead + spectra.shape[3:]
        lum = f["luminance"].data if "luminance" in f else None
        if lum is not None and lum.shape != node_shape:
            raise FormatError(path, "luminance", f"shape {lum.shape} does not match the {key} nodes {node_shape}")
        try:
            grid = WarpGrid(theta, phi, f["ndf"].data, f["sigma"].data, f["vndf"].data, spectra.shape[3:])
            super().__init__(grid, spectra, jacobian=bool(f["jacobian"].data[0]), luminance=lum,
                             valid=self._unpack_valid(node_shape), wavelengths_nm=wavelengths,
                             description=description, provenance={"source": self.path})
        except GridError as exc:
            raise FormatError(path, "<structure>", str(exc)) from None

    def _unpack_valid(self, shape: tuple[int, ...]) -> NDArray[np.bool_] | None:
        f = self.fields
        if "valid" not in f:
            return None
        bits = np.unpackbits(f["valid"].data.astype(np.uint8), bitorder="little")
        n = math.prod(shape)
        if bits.size < n:
            raise FormatError(self.path, "valid", f"{bits.size} bits for {n} luminance samples")
        return bits[:n].astype(bool).reshape(shape)

    def __repr__(self) -> str:
        return f"RGLMaterial({os.path.basename(self.path)!r}, {self.description!r}, channels={self.channels})"


def read_rgl(path: str | os.PathLike) -> RGLMaterial:
    """Open an RGL-EPFL ``.bsdf`` file as a :class:`RGLMaterial`."""
    return RGLMaterial(path)
