"""Gridded tables in HDF5: write, validate, read (eagerly or lazily), and ``tables.open``.

A table lives in the group ``/tables/<name>`` (layout in ``docs/file-format.md``): datasets
``values`` (grid + (C,), float64), ``mask`` (grid, uint8, 1 = valid), optional
``uncertainty``, and ``axes/<d>`` (node positions in grid coordinates), with the
parameterization, units, channels, wavelengths and provenance as attributes.

Chunking matches the query pattern: a chunk is one slab of axis 0 (one θh for halfdiff,
one θi row for spherical4), split along axis 1 when a slab exceeds :data:`CHUNK_BYTES`, so a
slice at fixed θh / fixed wi, or the lazy reader's slab fetch, touches whole chunks only.
Compression is chosen per dataset from :data:`FILTERS`; every dataset is fletcher32-checked.

Files may come from anywhere: :func:`read_table` validates kinds, shapes and dtypes and
raises :class:`tables.errors.StoreError` naming the file, the object and the problem.  No
attribute is ever unpickled; provenance is JSON.
"""

from __future__ import annotations

import json
import os
from typing import Any, Iterator, Mapping

import h5py
import numpy as np

from tables.errors import GridError, StoreError
from tables.lazy import LazyGrid
from tables.param import Parameterization, from_description
from tables.table import Table

FORMAT_NAME = "gonio-campaign"
FORMAT_VERSION = 1
#: Largest chunk (bytes) before a slab is split along axis 1.
CHUNK_BYTES = 4 << 20
#: Tables larger than this (bytes) are opened lazily by default.
LAZY_BYTES = 256 << 20


def _filters() -> dict[str, dict[str, Any]]:
    """Compression settings offered, keyed by name (only those this HDF5 build has)."""
    out: dict[str, dict[str, Any]] = {"none": {}}
    out["lzf"] = {"compression": "lzf", "shuffle": True}
    for level in (1, 4, 9):
        out[f"gzip{level}"] = {"compression": "gzip", "compression_opts": level, "shuffle": True}
    if h5py.h5z.filter_avail(h5py.h5z.FILTER_SZIP):
        out["szip"] = {"compression": "szip", "compression_opts": ("nn", 16), "shuffle": False}
    return out


#: name -> h5py dataset keyword arguments.
FILTERS = _filters()


def software_version() -> str:
    """Version of the installed gonio-sim distribution (``"unknown"`` if not installed)."""
    try:
        from importlib.metadata import version

        return version("gonio-sim")
    except Exception:  # noqa: BLE001 - metadata may be missing in a bare checkout
        return "unknown"


def chunk_shape(shape: tuple[int, ...], itemsize: int = 8) -> tuple[int, ...]:
    """One axis-0 slab per chunk, axis 1 split so a chunk stays under :data:`CHUNK_BYTES`."""
    rest = shape[1:]
    slab = int(np.prod(rest)) * itemsize if rest else itemsize
    if len(shape) < 2 or slab <= CHUNK_BYTES:
        return (1,) + tuple(rest)
    per_row = slab // shape[1]
    n1 = max(1, CHUNK_BYTES // max(per_row, 1))
    return (1, min(n1, shape[1])) + tuple(shape[2:])


def write_param(group: h5py.Group, param: Parameterization) -> None:
    """Write a parameterization into ``group``: attribute ``parameterization`` (its kind) and
    an ``axes`` subgroup with one dataset of nodes per axis, described by its attributes
    (``docs/file-format.md``).  The one layout of every stored table and encoded table."""
    group.attrs["parameterization"] = param.kind
    axes = group.create_group("axes")
    for d, a in enumerate(param.axes):
        ds = axes.create_dataset(str(d), data=a.nodes)
        ds.attrs.update(a.describe())


def read_param(group: h5py.Group) -> Parameterization:
    """Inverse of :func:`write_param`; a missing or malformed layout raises StoreError."""
    path, where = group.file.filename, group.name
    if "axes" not in group:
        raise StoreError(path, f"{where}/axes", "missing")
    kind = _attr(path, group, "parameterization", str)
    axes_g = group["axes"]
    try:
        axes = [(dict(axes_g[str(d)].attrs), axes_g[str(d)][...]) for d in range(len(axes_g))]
        return from_description(kind, axes)
    except (KeyError, GridError, TypeError, ValueError) as exc:
        raise StoreError(path, f"{where}/axes", str(exc)) from None


def write_table_group(f: h5py.File, table: Table, name: str, filter: str = "gzip4",
                      provenance: Mapping[str, Any] | None = None) -> str:
    """Write ``table`` to ``/tables/<name>`` of an open file; returns the group path.

    ``provenance`` entries are merged over the table's own (e.g. the campaign spec and seed).
    """
    if filter not in FILTERS:
        raise StoreError(f.filename, f"/tables/{name}", f"unknown filter {filter!r}; allowed {sorted(FILTERS)}")
    if not name or "/" in name:
        raise StoreError(f.filename, "/tables", f"table name must be non-empty without '/': {name!r}")
    root = f.require_group("tables")
    if name in root:
        del root[name]
    g = root.create_group(name)
    opts = dict(FILTERS[filter], fletcher32=True)
    shape = tuple(table.values.shape)
    vals = g.create_dataset("values", shape=shape, dtype="<f8", chunks=chunk_shape(shape), **opts)
    for i in range(shape[0]):
        vals[i] = np.asarray(table.values[i], dtype=np.float64)
    g.create_dataset("mask", data=table.mask.astype(np.uint8), chunks=chunk_shape(table.mask.shape, 1),
                     compression="gzip", compression_opts=4, shuffle=False, fletcher32=True)
    if table.uncertainty is not None:
        g.create_dataset("uncertainty", data=np.asarray(table.uncertainty[...]), chunks=chunk_shape(shape), **opts)
    write_param(g, table.param)
    g.attrs.update({
        "units": table.units, "channels": table.channels,
        "wavelengths_nm": np.asarray(table.wavelengths_nm or [], float), "method": table.method,
        "provenance_json": json.dumps({**table.provenance, **(provenance or {})}, sort_keys=True, default=str),
        "software_version": software_version(), "filter": filter,
    })
    return g.name


def _attr(path: str, g: h5py.Group, key: str, kind: type):
    if key not in g.attrs:
        raise StoreError(path, f"{g.name}@{key}", "missing attribute")
    val = g.attrs[key]
    if kind is str:
        return val.decode() if isinstance(val, bytes) else str(val)
    return kind(val)


def read_table(f: h5py.File, name: str, lazy: bool | None = None, cache_bytes: int = 512 << 20) -> Table:
    """Read and validate ``/tables/<name>`` of an open file.

    ``lazy=None`` reads tables above :data:`LAZY_BYTES` lazily (the file must stay open).
    """
    path = f.filename
    where = f"/tables/{name}"
    if where not in f:
        raise StoreError(path, where, f"no such table; have {sorted(f.get('tables', {}))}")
    g = f[where]
    for key in ("values", "mask", "axes"):
        if key not in g:
            raise StoreError(path, f"{where}/{key}", "missing")
    param = read_param(g)
    values, mask = g["values"], g["mask"]
    channels = _attr(path, g, "channels", int)
    if values.dtype.kind != "f" or values.shape != param.shape + (channels,):
        raise StoreError(path, f"{where}/values", f"expected float {param.shape + (channels,)}; got {values.dtype} {values.shape}")
    if mask.shape != param.shape:
        raise StoreError(path, f"{where}/mask", f"expected shape {param.shape}; got {mask.shape}")
    if lazy is None:
        lazy = values.size * 8 > LAZY_BYTES
    data = LazyGrid(values, cache_bytes) if lazy else values[...]
    unc = g["uncertainty"][...] if "uncertainty" in g else None
    try:
        prov = json.loads(_attr(path, g, "provenance_json", str))
    except json.JSONDecodeError as exc:
        raise StoreError(path, f"{where}@provenance_json", f"not JSON: {exc}") from None
    wl = np.asarray(g.attrs.get("wavelengths_nm", []), float)
    try:
        return Table(param, data, mask[...].astype(bool), method=_attr(path, g, "method", str),
                     wavelengths_nm=wl if wl.size else None, units=_attr(path, g, "units", str),
                     provenance=prov, uncertainty=unc, name=name)
    except GridError as exc:
        raise StoreError(path, where, str(exc)) from None


class TableFile(Mapping[str, Table]):
    """The tables of one HDF5 file, by name (a read-only mapping; tables load on access).

    Keep it open while lazily read tables are in use; use it as a context manager.
    """

    def __init__(self, path: str | os.PathLike, lazy: bool | None = None) -> None:
        self.path = os.fspath(path)
        try:
            self._file = h5py.File(self.path, "r")
        except OSError:
            try:  # a campaign file still (or last) open for SWMR writing
                self._file = h5py.File(self.path, "r", libver="latest", swmr=True)
            except OSError as exc:
                raise StoreError(self.path, "/", f"cannot open: {exc}") from None
        if self._file.attrs.get("format") != FORMAT_NAME:
            self._file.close()
            raise StoreError(self.path, "/@format", f"not a {FORMAT_NAME} file")
        self._lazy = lazy
        self._cache: dict[str, Table] = {}

    def __getitem__(self, name: str) -> Table:
        if name not in self._cache:
            self._cache[name] = read_table(self._file, name, self._lazy)
        return self._cache[name]

    def __iter__(self) -> Iterator[str]:
        return iter(sorted(self._file.get("tables", {})))

    def __len__(self) -> int:
        return len(self._file.get("tables", {}))

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "TableFile":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open(path: str | os.PathLike, lazy: bool | None = None) -> Mapping[str, Table]:  # noqa: A001
    """The tables in a file, by name.

    ``.h5``/``.hdf5`` campaign or table files give a :class:`TableFile`; a MERL
    ``.binary`` gives ``{stem: Table}``.  Other measured formats have their own readers in
    :mod:`tables.formats` (RGL ``.bsdf`` is a BRDF but not a grid; ASTM files are scattered).
    """
    p = os.fspath(path)
    ext = os.path.splitext(p)[1].lower()
    if ext in (".h5", ".hdf5"):
        return TableFile(p, lazy)
    if ext == ".binary":
        from tables.formats.merl import read_merl

        return {os.path.splitext(os.path.basename(p))[0]: read_merl(p)}
    raise StoreError(p, "<file>", f"unknown table file extension {ext!r}; expected .h5, .hdf5 or .binary")


def save(path: str | os.PathLike, tables: Mapping[str, Table] | Table, filter: str = "gzip4") -> None:
    """Write one or several tables to a new HDF5 table file (no measurement log)."""
    items = {tables.name: tables} if isinstance(tables, Table) else dict(tables)
    with h5py.File(os.fspath(path), "w", libver="latest") as f:
        f.attrs.update({"format": FORMAT_NAME, "format_version": FORMAT_VERSION,
                        "software_version": software_version()})
        for name, t in items.items():
            write_table_group(f, t, name, filter)
