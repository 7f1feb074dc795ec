"""Warped tables and recovered NDFs in HDF5: ``/warped/<name>`` and ``/ndf/<name>``.

A :class:`tables.warped.WarpedTable` is not a grid over a :mod:`tables.param`
parameterization, so it lives beside ``/tables`` (which holds only gridded tables) in its
own group ``/warped/<name>`` (layout in ``docs/file-format.md``):

* datasets ``theta_i`` (T,), ``phi_i`` (P,) in rad; ``ndf`` (H, W) in 1/sr; ``sigma``
  (H', W'); ``vndf`` (P, T, Hv, Wv); ``values`` (P, T, C, n, n) as the table stores them;
  ``luminance`` (P, T, n, n); ``valid`` and ``filled`` (P, T, n, n) uint8 (1 = measured,
  1 = filled from neighbours; neither: below the horizon);
* attributes ``kind = "warped"``, ``jacobian``, ``channels``, ``wavelengths_nm``,
  ``description``, ``provenance_json``, ``software_version``.

Every array is float64 as the table holds it, so a reloaded table evaluates bit for bit as
the one written (its warp is rebuilt from the same arrays).  A recovered NDF
(:class:`tables.retro.RetroNDF`) lives in ``/ndf/<name>``: ``ndf``, ``sigma``, ``g`` (the
retro-reflection data), ``measured`` and ``filled`` (uint8), with ``offset``, ``iterations``,
``residual``, ``converged`` and ``provenance_json`` as attributes.

Readers validate shapes and kinds and raise :class:`tables.errors.StoreError` naming the
file, the object and the problem (files may come from anywhere; nothing is unpickled).
"""

from __future__ import annotations

import json
import os
from typing import Any, Mapping

import h5py
import numpy as np

from tables.errors import GridError, StoreError, TableError
from tables.h5groups import (existing_group, int_attr, load_first, names, new_group, put_array, read_array,
                             str_attr, table_attrs)
from tables.h5safe import guarded, json_attr
from tables.h5tables import MAX_CHANNELS, software_version
from tables.retro import RetroNDF
from tables.warped import WarpedTable, WarpGrid

WARPED, NDF = "warped", "ndf"
def write_warped_group(f: h5py.File, table: WarpedTable, name: str,
                       provenance: Mapping[str, Any] | None = None) -> str:
    """Write ``table`` to ``/warped/<name>`` of an open file; returns the group path."""
    if not isinstance(table, WarpedTable):
        raise StoreError(f.filename, f"/{WARPED}/{name}", f"expected a WarpedTable; got {type(table).__name__}")
    g, grid = new_group(f, WARPED, name), table.grid
    for key, a in (("theta_i", grid.theta_i), ("phi_i", grid.phi_i), ("ndf", grid.ndf), ("sigma", grid.sigma),
                   ("vndf", grid.vndf), ("values", table.values), ("luminance", table.luminance)):
        put_array(g, key, a)
    put_array(g, "valid", table.valid, "u1")
    put_array(g, "filled", table.filled, "u1")
    g.attrs.update({"jacobian": int(table.jacobian), "channels": table.channels,
                    **table_attrs(WARPED, table, provenance)})
    return g.name


def read_warped_group(f: h5py.File, name: str) -> WarpedTable:
    """Read and validate ``/warped/<name>`` of an open file (StoreError on any problem)."""
    path, where = f.filename, f"/{WARPED}/{name}"
    with guarded(path, where):
        g = existing_group(f, WARPED, name, "warped table")
        channels = int_attr(path, g, "channels")
        if not 1 <= channels <= MAX_CHANNELS:
            raise StoreError(path, f"{where}@channels", f"must be in [1, {MAX_CHANNELS}]; got {channels}")
        values = read_array(path, g, "values", 5)
        vndf = read_array(path, g, "vndf", 4)
        valid, filled = read_array(path, g, "valid", 4, "ub"), read_array(path, g, "filled", 4, "ub")
        wl = np.asarray(g.attrs.get("wavelengths_nm", []), dtype=float)
        try:
            grid = WarpGrid(read_array(path, g, "theta_i", 1), read_array(path, g, "phi_i", 1),
                            read_array(path, g, "ndf", 2), read_array(path, g, "sigma", 2), vndf, values.shape[3:])
            return WarpedTable(grid, values, jacobian=bool(int_attr(path, g, "jacobian")),
                               luminance=read_array(path, g, "luminance", 4), valid=valid.astype(bool),
                               filled=filled.astype(bool), wavelengths_nm=tuple(wl) if wl.size else None,
                               description=str_attr(g, "description"),
                               provenance=json_attr(path, g, "provenance_json"))
        except (GridError, TableError) as exc:
            raise StoreError(path, where, str(exc)) from None


def write_ndf_group(f: h5py.File, result: RetroNDF, name: str, provenance: Mapping[str, Any] | None = None) -> str:
    """Write a recovered NDF to ``/ndf/<name>`` of an open file; returns the group path."""
    g = new_group(f, NDF, name)
    for key, a in (("ndf", result.ndf), ("sigma", result.sigma), ("g", result.g)):
        put_array(g, key, a)
    put_array(g, "measured", result.measured, "u1")
    put_array(g, "filled", result.filled, "u1")
    g.attrs.update({"kind": NDF, "offset": float(result.offset), "iterations": int(result.iterations),
                    "residual": float(result.residual), "converged": int(result.converged),
                    "provenance_json": json.dumps(dict(provenance or {}), sort_keys=True, default=str),
                    "software_version": software_version()})
    return g.name


def read_ndf_group(f: h5py.File, name: str) -> RetroNDF:
    """Read ``/ndf/<name>`` of an open file as a :class:`RetroNDF` (StoreError on any problem)."""
    path, where = f.filename, f"/{NDF}/{name}"
    with guarded(path, where):
        g = existing_group(f, NDF, name, "NDF")
        ndf = read_array(path, g, "ndf", 2)
        arrays = {k: read_array(path, g, k, 2, "ub" if k in ("measured", "filled") else "f")
                  for k in ("sigma", "g", "measured", "filled")}
        if any(arrays[k].shape != ndf.shape for k in ("g", "measured", "filled")):
            raise StoreError(path, where, f"g, measured and filled must have the NDF's shape {ndf.shape}")
        return RetroNDF(ndf, arrays["sigma"], arrays["g"], arrays["measured"].astype(bool),
                        arrays["filled"].astype(bool), float(g.attrs.get("offset", np.nan)),
                        int_attr(path, g, "iterations"), float(g.attrs.get("residual", np.nan)),
                        bool(int_attr(path, g, "converged")))


def load_warped(path: str | os.PathLike, name: str | None = None) -> WarpedTable:
    """The warped table ``name`` (default: the only or first one) of a campaign or table file."""
    return load_first(path, WARPED, name, read_warped_group,
                       "the file holds no warped table (a warped campaign writes one)")


def load_ndf(path: str | os.PathLike, name: str | None = None) -> RetroNDF:
    """The recovered NDF ``name`` (default: the first one) of a campaign file."""
    return load_first(path, NDF, name, read_ndf_group, "the file holds no recovered NDF")


__all__ = ["write_warped_group", "read_warped_group", "write_ndf_group", "read_ndf_group", "load_warped", "load_ndf",
           "names"]
