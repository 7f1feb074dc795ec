"""Gridded tables in HDF5: write, validate, read (eagerly or lazily), and ``tables.open``.

A table lives in the group ``/tables/<name>`` (layout in ``docs/file-format.md``): datasets
``values`` (grid + (C,), float32 or float64: the table's own precision, kept on reading),
``mask`` (grid, uint8, 1 = valid), optional ``uncertainty`` (like ``values``), and
``axes/<d>`` (node positions in grid coordinates), with the parameterization, units,
channels, wavelengths and provenance as attributes.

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
from tables.h5probe import probe
from tables.h5safe import guarded, json_attr, open_read
from tables.lazy import LazyGrid
from tables.param import Parameterization, from_description
from tables.precision import kept_dtype
from tables.table import Table

FORMAT_NAME = "gonio-campaign"
FORMAT_VERSION = 1
#: Largest chunk (bytes) before a slab is split along axis 1.
CHUNK_BYTES = 4 << 20
#: Tables larger than this (bytes) are opened lazily by default.
LAZY_BYTES = 256 << 20
#: Default byte budget of a lazily read table's slab cache.
DEFAULT_CACHE_BYTES = 512 << 20


#: Per-chunk "written" flags of a table still being built (:mod:`tables.h5build`).
BUILD_DONE = "build_done"


def is_partial(group: h5py.Group) -> bool:
    """True when ``group`` is a table whose build (:class:`tables.h5build.GridBuild`) has not
    finished: it has per-chunk flags and not all of them are set."""
    if BUILD_DONE not in group:
        return False
    flags = group[BUILD_DONE]
    return not isinstance(flags, h5py.Dataset) or flags.ndim != 1 or not bool(np.all(flags[...]))


def _cache_budget(path: str, cache_bytes: Any) -> int:
    if isinstance(cache_bytes, bool) or not isinstance(cache_bytes, (int, np.integer)) or cache_bytes < 0:
        raise StoreError(path, "<open>", f"cache_bytes must be a non-negative integer; got {cache_bytes!r}")
    return int(cache_bytes)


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


#: Most axes, and nodes per axis, a stored parameterization may have.
MAX_AXES, MAX_NODES = 8, 1 << 16


def read_param(group: h5py.Group) -> Parameterization:
    """Inverse of :func:`write_param`; a missing or malformed layout raises StoreError."""
    path, where = group.file.filename, group.name
    with guarded(path, f"{where}/axes"):
        if "axes" not in group:
            raise StoreError(path, f"{where}/axes", "missing")
        kind = _attr(path, group, "parameterization", str)
        axes_g = group["axes"]
        if not 1 <= len(axes_g) <= MAX_AXES:
            raise StoreError(path, f"{where}/axes", f"must hold 1 to {MAX_AXES} axes; has {len(axes_g)}")
        axes = []
        for d in range(len(axes_g)):
            ds = axes_g[str(d)]
            if not isinstance(ds, h5py.Dataset) or ds.ndim != 1 or not 1 <= ds.shape[0] <= MAX_NODES:
                raise StoreError(path, f"{where}/axes/{d}", f"must be 1 to {MAX_NODES} nodes")
            axes.append((dict(ds.attrs), ds[...]))
        try:
            return from_description(kind, axes)
        except GridError as exc:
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
    dtype = table.dtype.newbyteorder("<")  # the table's precision, stored little-endian
    chunks = chunk_shape(shape, dtype.itemsize)
    vals = g.create_dataset("values", shape=shape, dtype=dtype, chunks=chunks, **opts)
    for i in range(shape[0]):
        vals[i] = np.asarray(table.values[i], dtype=dtype)
    g.create_dataset("mask", data=table.mask.astype(np.uint8), chunks=chunk_shape(table.mask.shape, 1),
                     compression="gzip", compression_opts=4, shuffle=False, fletcher32=True)
    if table.uncertainty is not None:
        g.create_dataset("uncertainty", data=np.asarray(table.uncertainty[...], dtype=dtype), chunks=chunks, **opts)
    write_param(g, table.param)
    g.attrs.update({
        "units": table.units, "channels": table.channels,
        "wavelengths_nm": np.asarray(table.wavelengths_nm or [], float), "method": table.method,
        "provenance_json": json.dumps({**table.provenance, **(provenance or {})}, sort_keys=True, default=str),
        "software_version": software_version(), "filter": filter,
    })
    return g.name


#: Most channels a stored table may declare (bounds what a file can make a reader allocate).
MAX_CHANNELS = 4096


def _attr(path: str, g: h5py.Group, key: str, kind: type):
    """Attribute ``key`` of ``g`` as a ``str`` (at most 4 KiB) or an ``int`` scalar, else StoreError."""
    where = f"{g.name}@{key}"
    with guarded(path, where):
        if key not in g.attrs:
            raise StoreError(path, where, "missing attribute")
        val = g.attrs[key]
    if kind is str:
        if isinstance(val, bytes):
            val = val.decode("utf-8", "replace")
        if not isinstance(val, str) or len(val) > 4096:
            raise StoreError(path, where, f"must be a short string; got {type(val).__name__}")
        return val
    if isinstance(val, (bool, np.bool_)) or not isinstance(val, (int, np.integer)):
        raise StoreError(path, where, f"must be an integer scalar; got {type(val).__name__}")
    return int(val)


def _wavelengths(path: str, g: h5py.Group, channels: int) -> np.ndarray | None:
    """The optional ``wavelengths_nm`` attribute: empty, or ``channels`` finite floats."""
    with guarded(path, f"{g.name}@wavelengths_nm"):
        wl = np.asarray(g.attrs.get("wavelengths_nm", []))
    if wl.size and (wl.dtype.kind not in "fiu" or wl.shape != (channels,) or not np.all(np.isfinite(wl))):
        raise StoreError(path, f"{g.name}@wavelengths_nm", f"must be {channels} finite numbers or empty")
    return wl.astype(float) if wl.size else None


def read_table(f: h5py.File, name: str, lazy: bool | None = None, cache_bytes: int = DEFAULT_CACHE_BYTES) -> Table:
    """Read and validate ``/tables/<name>`` of an open file (values keep the file's precision).

    ``lazy=None`` reads tables above :data:`LAZY_BYTES` lazily (the file must stay open).
    Whatever is wrong with the file raises :class:`StoreError` naming the object.
    """
    path = f.filename
    where = f"/tables/{name}"
    with guarded(path, where):
        return _read_table(f, path, where, name, lazy, cache_bytes)


def _read_table(f: h5py.File, path: str, where: str, name: str, lazy: bool | None, cache_bytes: int) -> Table:
    if where not in f:
        raise StoreError(path, where, f"no such table; have {sorted(f.get('tables', {}))}")
    g = f[where]
    for key in ("values", "mask", "axes"):
        if key not in g:
            raise StoreError(path, f"{where}/{key}", "missing")
    if is_partial(g):
        raise StoreError(path, where, "an unfinished build (gonio tabulate was interrupted): run it again to resume")
    param = read_param(g)
    values, mask = g["values"], g["mask"]
    channels = _attr(path, g, "channels", int)
    if not 1 <= channels <= MAX_CHANNELS:
        raise StoreError(path, f"{where}@channels", f"must be in [1, {MAX_CHANNELS}]; got {channels}")
    if values.dtype.kind != "f" or values.shape != param.shape + (channels,):
        raise StoreError(path, f"{where}/values", f"expected float {param.shape + (channels,)}; got {values.dtype} {values.shape}")
    if mask.shape != param.shape:
        raise StoreError(path, f"{where}/mask", f"expected shape {param.shape}; got {mask.shape}")
    unc = g.get("uncertainty")
    if unc is not None and (not isinstance(unc, h5py.Dataset) or unc.dtype.kind != "f" or unc.shape != values.shape):
        raise StoreError(path, f"{where}/uncertainty", f"expected float {values.shape}")
    if lazy is None:
        lazy = values.size * kept_dtype(values.dtype).itemsize > LAZY_BYTES
    data = LazyGrid(values, cache_bytes) if lazy else values[...]
    prov = json_attr(path, g, "provenance_json")
    wl = _wavelengths(path, g, channels)
    try:
        return Table(param, data, _mask_array(mask), method=_attr(path, g, "method", str),
                     wavelengths_nm=wl, units=_attr(path, g, "units", str),
                     provenance=prov, uncertainty=None if unc is None else unc[...], name=name)
    except GridError as exc:
        raise StoreError(path, where, str(exc)) from None


def _mask_array(mask: h5py.Dataset) -> np.ndarray:
    """The stored mask as bool: a 0/1 uint8 array viewed in place (no second copy, which
    at 1° is 1 GB), anything else compared with 0."""
    m = mask[...]
    if m.dtype == np.uint8 and (m.size == 0 or int(m.max()) <= 1):
        return m.view(bool)
    return m != 0


class TableFile(Mapping[str, Table]):
    """The tables of one HDF5 file, by name (a read-only mapping; tables load on access).

    Keep it open while lazily read tables are in use; use it as a context manager.
    """

    def __init__(self, path: str | os.PathLike, lazy: bool | None = None, timeout_s: float | None = None,
                 cache_bytes: int = DEFAULT_CACHE_BYTES) -> None:
        self.path = os.fspath(path)
        self._cache_bytes = _cache_budget(self.path, cache_bytes)
        if timeout_s is not None:
            probe(self.path, timeout_s)  # a file from elsewhere: bound the time HDF5 may spend on it
        self._file = open_read(self.path)  # a damaged file fails fast; a live campaign via SWMR
        try:
            fmt = _attr(self.path, self._file, "format", str)
            if fmt != FORMAT_NAME:
                raise StoreError(self.path, "/@format", f"not a {FORMAT_NAME} file (got {fmt[:60]!r})")
            with guarded(self.path, "/tables"):
                self._names = sorted(self._file.get("tables", {}))
        except StoreError:
            self._file.close()
            raise
        self._lazy = lazy
        self._cache: dict[str, Table] = {}

    def __contains__(self, name: object) -> bool:
        return name in self._names

    def __getitem__(self, name: str) -> Table:
        if name not in self._names:
            raise StoreError(self.path, f"/tables/{name}", f"no such table; have {self._names}")
        if name not in self._cache:
            self._cache[name] = read_table(self._file, name, self._lazy, self._cache_bytes)
        return self._cache[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "TableFile":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open(path: str | os.PathLike, lazy: bool | None = None,  # noqa: A001
         timeout_s: float | None = None, cache_bytes: int = DEFAULT_CACHE_BYTES) -> Mapping[str, Table]:
    """The tables in a file, by name.

    A table larger than :data:`LAZY_BYTES` (or any with ``lazy=True``) stays in the file:
    ``eval`` reads only the axis-0 slabs its queries fall between, keeping the most recent
    ones in a cache of at most ``cache_bytes`` (:class:`tables.lazy.LazyGrid`; its
    ``bytes_read`` counts what was read), and :meth:`Table.to_dask` gives the values as a
    ``dask.array`` for whole-table work (:mod:`tables.outofcore`).

    ``.h5``/``.hdf5`` campaign or table files give a :class:`TableFile`; a MERL
    ``.binary`` gives ``{stem: Table}``.  Other measured formats have their own readers in
    :mod:`tables.formats` (RGL ``.bsdf`` is a BRDF but not a grid; ASTM files are scattered).
    With ``timeout_s`` an HDF5 file is first probed (:func:`tables.h5probe.probe`): a file
    whose metadata HDF5 cannot read within that time is refused with a StoreError.
    """
    p = os.fspath(path)
    ext = os.path.splitext(p)[1].lower()
    if ext in (".h5", ".hdf5"):
        return TableFile(p, lazy, timeout_s, cache_bytes)
    if ext == ".binary":
        from tables.formats.merl import read_merl

        return {os.path.splitext(os.path.basename(p))[0]: read_merl(p)}
    raise StoreError(p, "<file>", f"unknown table file extension {ext!r}; expected .h5, .hdf5 or .binary")


def save(path: str | os.PathLike, tables: Mapping[str, Any] | Table, filter: str = "gzip4") -> None:
    """Write one or several tables to a new HDF5 table file (no measurement log), atomically.

    Values may be gridded :class:`Table` s, warped (:class:`tables.warped.WarpedTable`),
    refined tables or recovered NDFs, each in its own group (docs/file-format.md).  The file
    is written under a temporary name and renamed into place: ``path`` is the old file or
    the whole new one, never half of it.
    """
    from tables.atomic import replace, temp_name
    from tables.store import _write_group

    path = os.fspath(path)
    items = {tables.name: tables} if isinstance(tables, Table) else dict(tables)
    tmp = temp_name(path, "save")
    try:
        with h5py.File(tmp, "w", libver="latest") as f:
            f.attrs.update({"format": FORMAT_NAME, "format_version": FORMAT_VERSION,
                            "software_version": software_version()})
            for name, t in items.items():
                _write_group(f, t, name, filter, {})
        replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)