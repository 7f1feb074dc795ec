"""The encoded-table interface shared by every codec, and its HDF5 helpers.

An :class:`EncodedTable` is a :class:`sim.brdf.BRDF` (``eval(wi, wo)`` follows the DESIGN
conventions) that also

* reports :attr:`EncodedTable.nbytes`, the exact number of bytes its payload occupies in
  HDF5 (the sum of ``H5Dget_storage_size`` over the datasets it writes, i.e. after the
  filters), measured by writing it into an in-memory HDF5 file; the grid description (axis
  kinds, node positions, a few scalars) goes into attributes and is not counted, as the
  12-byte header is not counted in the MERL raw size;
* stores itself with :meth:`to_hdf5` and is rebuilt by :func:`tables.codecs.load`;
* :meth:`decode`\\ s to a :class:`tables.Table` on the same parameterization, stored as
  float32 unless ``dtype=np.float64`` is asked for (:mod:`tables.precision`; the lossless
  codec keeps the precision of the table it encoded).  Evaluation goes through that
  float32 table where a codec has no direct ``eval``.

Shapes: ``values`` of a table are ``param.shape + (C,)``; query rows are ``(M, 3)``.
"""

from __future__ import annotations

import io
import json
from typing import Any, ClassVar

import h5py
import numpy as np
from numpy.typing import NDArray

from sim.brdf.base import BRDF
from tables.codecs.errors import CodecError, CodecFormatError
from tables.h5tables import read_param, write_param
from tables.param import Parameterization
from tables.precision import DEFAULT_DTYPE
from tables.table import Table

#: HDF5 filters of the lossless path (and of every payload dataset): shuffle + gzip.
GZIP_LEVEL = 6


def write_array(group: h5py.Group, name: str, data: NDArray, level: int = GZIP_LEVEL) -> h5py.Dataset:
    """Write ``data`` with shuffle + gzip (chunked); arrays under 1 KiB are stored plain.

    (Deflate on a few dozen bytes only adds its header, so small payloads stay raw.)
    """
    data = np.ascontiguousarray(data)
    if data.nbytes < 1024 or data.ndim == 0:
        return group.create_dataset(name, data=data)
    return group.create_dataset(name, data=data, shuffle=True, compression="gzip",
                                compression_opts=int(level), chunks=True)


def read_array(group: h5py.Group, name: str) -> NDArray:
    """Read a whole dataset written by :func:`write_array`."""
    if name not in group:
        raise CodecFormatError(group.name, f"missing dataset {name!r}")
    return group[name][()]


def payload_nbytes(group: h5py.Group) -> int:
    """Stored (filtered) bytes of every dataset under ``group`` except the grid description.

    The parameterization's ``axes`` (written by :func:`tables.h5tables.write_param`) is the
    grid description, not payload, just as the MERL header is not counted against raw size.
    """
    sizes: list[int] = []
    group.visititems(lambda name, obj: sizes.append(obj.id.get_storage_size())
                     if isinstance(obj, h5py.Dataset) and not name.startswith("axes/") else None)
    return int(sum(sizes))


def write_mask(group: h5py.Group, mask: NDArray[np.bool_]) -> None:
    """Store a validity mask only when some cell is invalid (bit-packed, compressed)."""
    group.attrs["mask_all_valid"] = bool(mask.all())
    group.attrs["mask_shape"] = np.asarray(mask.shape, dtype=np.int64)
    if not mask.all():
        write_array(group, "mask", np.packbits(mask.reshape(-1)))


def read_mask(group: h5py.Group) -> NDArray[np.bool_]:
    """Inverse of :func:`write_mask`."""
    shape = tuple(int(s) for s in group.attrs["mask_shape"])
    if bool(group.attrs["mask_all_valid"]):
        return np.ones(shape, dtype=bool)
    bits = np.unpackbits(read_array(group, "mask"))[: int(np.prod(shape))]
    return bits.astype(bool).reshape(shape)


class EncodedTable(BRDF):
    """Base of the encoded forms: a BRDF on a parameterization with a stored payload.

    Subclasses set :attr:`codec`, implement :meth:`_write` / :meth:`_read` (payload),
    :meth:`decode`, and either :meth:`lookup_rows` (values at grid coordinates) or
    :meth:`_eval_rows` (values at direction pairs, for the analytic fits).

    Attributes
    ----------
    param : Parameterization
    channels : int
    method : str
        Interpolation method of the decoded table.
    encode_seconds : float
        Wall time :func:`tables.codecs.encode` spent (NaN when loaded from a file).
    """

    codec: ClassVar[str] = ""
    #: A table holds whatever it was given: no codec claims energy conservation.
    conserves_energy = False

    def __init__(self, param: Parameterization, channels: int, method: str = "linear",
                 params: dict[str, Any] | None = None) -> None:
        self.param = param
        self.channels = int(channels)
        self.method = method
        self.params = dict(params or {})
        self.is_reciprocal = param.reciprocal
        self.encode_seconds = float("nan")
        self._decoded: Table | None = None
        self._nbytes: int | None = None

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.param!r}, {self.params}, nbytes={self.nbytes})"

    # ------------------------------------------------------------------ storage
    def to_hdf5(self, group: h5py.Group) -> None:
        """Write this encoded table into an (empty) HDF5 group."""
        group.attrs["codec"] = self.codec
        group.attrs["codec_params"] = json.dumps(self.params)
        group.attrs["channels"] = self.channels
        group.attrs["method"] = self.method
        write_param(group, self.param)
        self._write(group)

    @classmethod
    def from_hdf5(cls, group: h5py.Group) -> "EncodedTable":
        """Rebuild from a group written by :meth:`to_hdf5` (use :func:`tables.codecs.load`)."""
        if group.attrs.get("codec") != cls.codec:
            raise CodecFormatError(group.name, f"codec is {group.attrs.get('codec')!r}, expected {cls.codec!r}")
        obj = cls.__new__(cls)
        EncodedTable.__init__(obj, read_param(group), int(group.attrs["channels"]), str(group.attrs["method"]),
                              json.loads(group.attrs["codec_params"]))
        obj._read(group)
        return obj

    def _write(self, group: h5py.Group) -> None:
        raise NotImplementedError

    def _read(self, group: h5py.Group) -> None:
        raise NotImplementedError

    @property
    def nbytes(self) -> int:
        """Exact stored payload size in bytes (datasets after filters; see module docstring)."""
        if self._nbytes is None:
            with h5py.File(io.BytesIO(), "w") as f:
                self.to_hdf5(f.create_group("t"))
                self._nbytes = payload_nbytes(f["t"])
        return self._nbytes

    def file_nbytes(self) -> int:
        """Size in bytes of a standalone HDF5 file holding only this table (with HDF5 overhead)."""
        buf = io.BytesIO()
        with h5py.File(buf, "w") as f:
            self.to_hdf5(f.create_group("t"))
        return len(buf.getvalue())

    # ------------------------------------------------------------------ queries
    def decode(self, dtype: Any = DEFAULT_DTYPE) -> Table:
        """The full table on :attr:`param` (a new :class:`tables.Table`) stored as ``dtype``
        (float32 or float64; anything else raises :class:`tables.errors.PrecisionError`)."""
        raise NotImplementedError

    def decoded(self) -> Table:
        """:meth:`decode`, computed once and cached (the fallback of :meth:`lookup_rows`)."""
        if self._decoded is None:
            self._decoded = self.decode()
        return self._decoded

    def lookup_rows(self, coords: NDArray) -> NDArray[np.float64]:
        """Values at grid coordinates ``(M, D) -> (M, C)``; default: the cached decoded table."""
        return self.decoded().lookup(coords)

    def _eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        up = (wi[:, 2] > 0.0) & (wo[:, 2] > 0.0)
        out[:] = 0.0
        if np.any(up):
            out[up] = self.lookup_rows(self.param.coords(wi[up], wo[up]))


def dense_values(table: Table, dtype: Any = np.float64) -> tuple[NDArray[np.floating], NDArray[np.bool_]]:
    """A table's values as an in-memory array ``param.shape + (C,)`` and its mask.

    float64 by default (encoders compute in float64 whatever the table stores); with
    ``dtype=None`` in the table's own precision (the lossless codec)."""
    if not isinstance(table, Table):
        raise CodecError(f"codecs encode a tables.Table; got {type(table).__name__}")
    values = np.ascontiguousarray(table.values[...], dtype=table.dtype if dtype is None else dtype)
    return values, np.asarray(table.mask, dtype=bool)


def table_like(table_or_param: Table | Parameterization, values: NDArray, mask: NDArray | None = None,
               method: str = "linear", name: str = "decoded", dtype: Any = DEFAULT_DTYPE) -> Table:
    """A new Table with ``values`` on the parameterization of ``table_or_param``, stored as
    ``dtype`` (float32 by default; None keeps a float32 or float64 ``values`` as it is)."""
    param = table_or_param.param if isinstance(table_or_param, Table) else table_or_param
    return Table(param, values, mask, method=method, name=name, dtype=dtype)


def node_directions(param: Parameterization) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Direction pairs at every node, flattened in C order: ``(N, 3), (N, 3)``, N = prod(shape)."""
    wi, wo = param.directions(param.node_coords().reshape(-1, param.ndim))
    return np.ascontiguousarray(wi), np.ascontiguousarray(wo)


def above_horizon(param: Parameterization) -> NDArray[np.bool_]:
    """True at nodes whose direction pair has both directions above the horizon (``param.shape``).

    Nodes below it (e.g. θh + θd > π/2 in half/diff layouts) hold f_r = 0 by convention and
    are never reached by a query with both directions up; codecs treat them as don't-care.
    """
    wi, wo = node_directions(param)
    return ((wi[:, 2] > 0.0) & (wo[:, 2] > 0.0)).reshape(param.shape)


def channel_scale(values: NDArray, keep: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Typical magnitude per channel: the median of the positive kept values, (C,) in 1/sr.

    Offsets of log mappings are set relative to it rather than to the maximum: measured
    tables can hold a few huge values at grazing nodes (f = f·cosθo / cosθo with cosθo ~
    1e-7), and an offset scaled by those would flatten every ordinary value.
    """
    kept = values[keep]
    out = np.empty(values.shape[-1])
    for c in range(values.shape[-1]):
        pos = kept[:, c][kept[:, c] > 0.0]
        out[c] = np.median(pos) if pos.size else 1.0
    return np.maximum(out, np.finfo(np.float64).tiny)


def fill_invalid(values: NDArray, keep: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Copy of ``values`` (shape + (C,)) with cells where ``keep`` is False set to the nearest kept cell."""
    from tables.interpolate import nearest_valid_index

    if keep.all():
        return values.copy()
    src = nearest_valid_index(keep)
    flat = values.reshape(-1, values.shape[-1])
    return flat[src].reshape(values.shape)
