"""Locally refined tables in HDF5: ``/refined/<name>``.

A :class:`tables.refined.RefinedTable` is a tree of cells, not a grid over a
:mod:`tables.param` parameterization, so it lives beside ``/tables`` in its own group
(layout in ``docs/file-format.md``):

* datasets ``lattice`` (N, d) int64, ``values`` (N, C) float64 in 1/sr, ``status`` (N,)
  uint8 (1 measured, 2 filled); ``origin`` and ``level`` (M, d) int64, ``child``,
  ``split`` and ``parent`` (M,) int64, ``corners`` (M, 2^d) int64;
* attributes ``kind = "refined"``, ``layout``, ``theta_max``, ``base``, ``max_level``,
  ``wavelengths_nm``, ``description``, ``provenance_json``, ``software_version``.

Values are stored as the table holds them, so a reloaded table evaluates bit for bit as the
one written.  The reader validates every array and the tree (:class:`RefinedTable` checks
indices, levels and the finiteness of the values) and raises :class:`StoreError` naming
the file, the object and the problem.
"""

from __future__ import annotations

import os
from typing import Any, Mapping

import h5py
import numpy as np

from tables.errors import StoreError, TableError
from tables.h5groups import (existing_group, int_attr, load_first, new_group, put_array, read_array, str_attr,
                             table_attrs)
from tables.h5safe import guarded, json_attr
from tables.refined.checks import PENDING
from tables.refined.table import RefinedTable
from tables.refined.layout import RefinedLayout

REFINED = "refined"
_INT_ARRAYS = (("lattice", 2), ("origin", 2), ("level", 2), ("child", 1), ("split", 1), ("parent", 1),
               ("corners", 2))


def write_refined_group(f: h5py.File, table: RefinedTable, name: str,
                        provenance: Mapping[str, Any] | None = None) -> str:
    """Write ``table`` to ``/refined/<name>`` of an open file; returns the group path."""
    where = f"/{REFINED}/{name}"
    if not isinstance(table, RefinedTable):
        raise StoreError(f.filename, where, f"expected a RefinedTable; got {type(table).__name__}")
    if np.any(table.status == PENDING):
        raise StoreError(f.filename, where, "the table has nodes not yet measured; finish the plan first")
    g = new_group(f, REFINED, name)
    for key, _ in _INT_ARRAYS:
        put_array(g, key, getattr(table, key), "<i8")
    put_array(g, "values", table.values)
    put_array(g, "status", table.status, "u1")
    g.attrs.update({"layout": table.layout.name, "theta_max": float(table.layout.theta_max),
                    "base": np.asarray(table.base, dtype=np.int64), "max_level": int(table.max_level),
                    **table_attrs(REFINED, table, provenance)})
    return g.name


def read_refined_group(f: h5py.File, name: str) -> RefinedTable:
    """Read and validate ``/refined/<name>`` of an open file (StoreError on any problem)."""
    path, where = f.filename, f"/{REFINED}/{name}"
    with guarded(path, where):
        g = existing_group(f, REFINED, name, "refined table")
        arrays = {key: read_array(path, g, key, ndim, "iu") for key, ndim in _INT_ARRAYS}
        values, status = read_array(path, g, "values", 2), read_array(path, g, "status", 1, "u")
        base = np.asarray(g.attrs.get("base", []))
        wl = np.asarray(g.attrs.get("wavelengths_nm", []), dtype=float)
        if base.ndim != 1 or base.dtype.kind not in "iu":
            raise StoreError(path, f"{where}@base", f"must be a 1-D integer array; got {base!r}")
        max_level, provenance = int_attr(path, g, "max_level"), json_attr(path, g, "provenance_json")
        try:
            layout = RefinedLayout(str_attr(g, "layout"), float(g.attrs.get("theta_max", np.nan)))
            table = RefinedTable(layout, base.tolist(), max_level, values=values, status=status, name=name,
                                 wavelengths_nm=tuple(wl) if wl.size else None,
                                 description=str_attr(g, "description"), provenance=provenance, **arrays)
        except (TableError, ValueError, TypeError) as exc:
            raise StoreError(path, where, str(exc)) from None
        if np.any(table.status == PENDING):
            raise StoreError(path, f"{where}/status", "holds nodes never measured (status 0)")
        if not len(table.origin):
            raise StoreError(path, f"{where}/origin", "holds no cell")
        return table


def load_refined(path: str | os.PathLike, name: str | None = None) -> RefinedTable:
    """The refined table ``name`` (default: the first one) of a campaign or table file."""
    return load_first(path, REFINED, name, read_refined_group,
                      "the file holds no refined table (a refine campaign writes one)")


__all__ = ["write_refined_group", "read_refined_group", "load_refined", "REFINED"]
