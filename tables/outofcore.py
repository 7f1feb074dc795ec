"""Whole-table operations on tables larger than memory, as ``dask.array`` reductions.

A table read lazily (:func:`tables.open`) gives its values as a dask array, one block per
HDF5 chunk (:meth:`tables.Table.to_dask`); the operations here reduce it block by block in
this process (Dask's threaded scheduler; h5py reads under a lock), so memory holds a few
chunks and the result, never the table.

* :func:`coarsen`: resampling to a grid ``factor`` times coarser per axis, each coarse cell
  the mean of the valid fine cells it covers (a box filter; the coarse nodes are the
  centres of the merged cells, so a cell-centred layout stays cell-centred);
* :func:`difference`: how far two tables on the same grid are apart (a float32 build
  against a float64 one, two builds of one sample).  It compares tables with each other;
  an *error* is always taken against the sample itself (:mod:`tables.metrics`).

Codecs still take a table in memory: they fit global bases and factors, which a block
reduction does not give.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tables.errors import GridError
from tables.param import from_description
from tables.table import Table


def _factors(table: Table, factor: int | tuple[int, ...]) -> tuple[int, ...]:
    d = table.param.ndim
    fs = (factor,) * d if isinstance(factor, (int, np.integer)) else tuple(np.atleast_1d(np.asarray(factor, object)))
    if len(fs) != d or any(isinstance(f, bool) or not isinstance(f, (int, np.integer)) or f < 1 for f in fs):
        raise GridError(f"factor must be an integer >= 1 or {d} of them; got {factor!r}")
    for a, f in zip(table.param.axes, fs):
        if a.size % f:
            raise GridError(f"axis {a.name!r}: {a.size} nodes do not split into groups of {f}")
    return tuple(int(f) for f in fs)


def coarsen(table: Table, factor: int | tuple[int, ...] = 2) -> Table:
    """The table resampled onto a grid ``factor`` times coarser along each axis.

    Parameters
    ----------
    table : Table
        Any table, in memory or read lazily.
    factor : int or tuple of int
        Fine cells per coarse cell along each axis (each must divide its axis).

    Returns
    -------
    Table
        In memory, the input's precision and metadata; a coarse cell is valid where any of
        its fine cells is, and its value is their mean (cells of other validity ignored).

    Raises
    ------
    GridError
        A factor that is not a positive integer or does not divide its axis.
    """
    import dask.array as da

    fs = _factors(table, factor)
    values = table.to_dask().astype(np.float64)
    mask = da.from_array(table.mask, chunks=values.chunks[:-1])
    blocks = dict(enumerate(fs))
    total = da.coarsen(np.sum, da.where(mask[..., None], values, 0.0), {**blocks, table.param.ndim: 1})
    count = da.coarsen(np.sum, mask.astype(np.float64), blocks)
    total, count = da.compute(total, count, scheduler="threads")
    valid = count > 0.0
    mean = np.where(valid[..., None], total / np.where(valid, count, 1.0)[..., None], 0.0)
    axes = [(a.describe(), a.nodes.reshape(-1, f).mean(axis=1)) for a, f in zip(table.param.axes, fs)]
    param = from_description(table.param.kind, axes)
    prov = {**table.provenance, "coarsened_from": list(table.param.shape), "coarsen_factor": list(fs)}
    return Table(param, mean, valid, method=table.method, wavelengths_nm=table.wavelengths_nm, units=table.units,
                 provenance=prov, name=f"{table.name}-coarse", dtype=table.dtype)


def difference(a: Table, b: Table) -> dict[str, Any]:
    """How far table ``b`` is from table ``a`` on their common grid, over cells valid in both.

    Returns
    -------
    dict
        ``rel_rms``: RMS of b - a over RMS of a (all channels); ``max_abs``: largest
        |b - a| (1/sr); ``cells``: cells compared.  A comparison of two tables, not an
        error against the sample.

    Raises
    ------
    GridError
        The tables' layouts or channel counts differ.
    """
    import dask.array as da

    if a.param.describe() != b.param.describe() or a.param.shape != b.param.shape or a.channels != b.channels:
        raise GridError(f"tables differ in layout: {a.param!r} with {a.channels} channels, "
                        f"{b.param!r} with {b.channels}")
    if any(not np.array_equal(x.nodes, y.nodes) for x, y in zip(a.param.axes, b.param.axes)):
        raise GridError("tables differ in their axes' nodes")
    va, vb = a.to_dask().astype(np.float64), b.to_dask().astype(np.float64)
    both = da.from_array(a.mask & b.mask, chunks=va.chunks[:-1])[..., None]
    diff = da.where(both, vb - va, 0.0)
    sq_diff, sq_ref, max_abs = da.compute((diff ** 2).sum(), (da.where(both, va, 0.0) ** 2).sum(),
                                          abs(diff).max(), scheduler="threads")
    return {"rel_rms": float(np.sqrt(sq_diff / sq_ref)) if sq_ref > 0 else float(np.sqrt(sq_diff)),
            "max_abs": float(max_abs), "cells": int((a.mask & b.mask).sum())}


__all__ = ["coarsen", "difference"]
