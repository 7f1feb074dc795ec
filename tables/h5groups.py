"""Groups of plain arrays in HDF5, written and read back with validation: the pieces that
:mod:`tables.h5warped` and :mod:`tables.refined.store` store their tables with.

Writers replace a named group under a root (``/warped/<name>``, ``/refined/<name>``) and
store every array compressed and checksummed; readers check each dataset's rank, kind and
size before reading it and raise :class:`tables.errors.StoreError` naming the file, the
object and the problem (files may come from anywhere; nothing is unpickled).
"""

from __future__ import annotations

import json
import os
from typing import Any, Callable, Mapping

import h5py
import numpy as np

from tables.errors import StoreError
from tables.h5safe import guarded, open_read

#: Largest array a reader accepts from a file (elements), bounding what a file can make it allocate.
MAX_ELEMENTS = 1 << 28


def new_group(f: h5py.File, root: str, name: str) -> h5py.Group:
    """``/root/name`` of an open file, emptied (replaced) if it exists."""
    if not name or "/" in name:
        raise StoreError(f.filename, f"/{root}", f"name must be non-empty without '/': {name!r}")
    r = f.require_group(root)
    if name in r:
        del r[name]
    return r.create_group(name)


def table_attrs(kind: str, table: Any, provenance: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The attributes every table kind's group carries: ``kind``, the table's wavelengths,
    description and provenance (``provenance`` merged over its own) and the software version."""
    from tables.h5tables import software_version

    return {"kind": kind, "wavelengths_nm": np.asarray(table.wavelengths_nm or [], float),
            "description": table.description,
            "provenance_json": json.dumps({**table.provenance, **(provenance or {})}, sort_keys=True, default=str),
            "software_version": software_version()}


def existing_group(f: h5py.File, root: str, name: str, what: str) -> h5py.Group:
    """``/root/name`` of an open file, or a StoreError naming what the file holds instead."""
    where = f"/{root}/{name}"
    if where not in f:
        raise StoreError(f.filename, where, f"no such {what}; have {sorted(f.get(root, {}))}")
    return f[where]


def put_array(g: h5py.Group, key: str, a: np.ndarray, dtype: str = "<f8") -> None:
    """Store ``a`` as ``dtype`` under ``key`` (gzip 4, shuffle and Fletcher-32 when not a scalar)."""
    arr = np.ascontiguousarray(a, dtype=dtype)
    opts = dict(compression="gzip", compression_opts=4, shuffle=True, fletcher32=True) if arr.size > 1 else {}
    g.create_dataset(key, data=arr, **opts)


def read_array(path: str, g: h5py.Group, key: str, ndim: int, kind: str = "f") -> np.ndarray:
    """The dataset ``key`` of ``g``, checked to be ``ndim``-D of a dtype kind in ``kind``."""
    where = f"{g.name}/{key}"
    ds = g.get(key)
    if not isinstance(ds, h5py.Dataset):
        raise StoreError(path, where, "missing")
    if ds.ndim != ndim or ds.dtype.kind not in kind or ds.size > MAX_ELEMENTS:
        raise StoreError(path, where, f"expected a {ndim}-D array of kind {kind!r} (<= {MAX_ELEMENTS} elements); "
                         f"got {ds.dtype} {ds.shape}")
    return ds[...]


def int_attr(path: str, g: h5py.Group, key: str) -> int:
    """Integer attribute ``key`` of ``g`` (StoreError when missing or not an integer)."""
    val = g.attrs.get(key)
    if isinstance(val, (bool, np.bool_)) or not isinstance(val, (int, np.integer)):
        raise StoreError(path, f"{g.name}@{key}", f"must be an integer; got {type(val).__name__}")
    return int(val)


def str_attr(g: h5py.Group, key: str) -> str:
    """String attribute ``key`` of ``g`` ('' when missing; bytes decoded as UTF-8)."""
    val = g.attrs.get(key, "")
    return val.decode("utf-8", "replace") if isinstance(val, bytes) else str(val)


def names(path: str | os.PathLike, root: str) -> list[str]:
    """Names of the groups under ``/root`` (``"warped"``, ``"ndf"``, ``"refined"``) of a file, sorted."""
    p = os.fspath(path)
    with open_read(p) as f, guarded(p, f"/{root}"):
        return sorted(f.get(root, {}))


def load_first(path: str | os.PathLike, root: str, name: str | None, read: Callable[[h5py.File, str], Any],
               missing: str) -> Any:
    """``read(f, name)`` of the group ``/root/name`` of a file (default: its first one);
    ``missing`` is the StoreError's message when ``/root`` holds nothing."""
    p = os.fspath(path)
    with open_read(p) as f:
        with guarded(p, f"/{root}"):
            have = sorted(f.get(root, {}))
        if not have:
            raise StoreError(p, f"/{root}", missing)
        return read(f, name if name is not None else have[0])


__all__ = ["load_first", "names", "table_attrs", "existing_group", "new_group", "put_array", "read_array", "int_attr", "str_attr", "MAX_ELEMENTS"]
