"""A locally refined table: a BRDF on a tree of cells, each split in 2^d where it needs it.

The domain is the box of a :class:`~tables.refined.layout.RefinedLayout` (the sample's own
coordinates, its declared symmetries taken out), cut into ``base`` cells per axis.  Any
leaf cell can be halved along any subset of its axes (2^s children), each axis down to
``max_level`` halvings, so the nodes crowd where the BRDF changes fast (a specular lobe,
a Fresnel rise), along the axes it changes along, and stay coarse where it is flat: the
anisotropic cell-wise refinement of adaptive multilinear interpolation (a generalised
k-d tree / octree; H. Samet, *Foundations of Multidimensional and Metric Data Structures*,
2006, Ch. 1-2; the hierarchical view in H.-J. Bungartz & M. Griebel, "Sparse grids", Acta
Numerica 13, 2004, Sec. 3).

``eval`` finds the leaf that holds a query and interpolates multilinearly between its 2^d
corners, so the table covers the whole box without nearest filling; where a cell borders a
finer one, the two interpolants may differ on their common face by at most the coarse
cell's own interpolation error (hanging nodes, not constrained).  Outside the box (θ above
``theta_max``, below the horizon) the query is clamped to the box's face.

Every node says where its value comes from (:attr:`RefinedTable.status`): ``MEASURED``, or
``FILLED`` (the instrument could not take the pose: a node made by a split keeps the value
the parent cell interpolated there; a node of the base grid takes the mean of its measured
neighbours along the axes).  Node lattice coordinates are integers in units of the finest
cell, ``base[k] · 2^max_level`` per axis, wrapped on periodic axes.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.brdf.base import BRDF
from tables.errors import TableError
from tables.refined._kernels import refined_eval
from tables.refined.checks import (FILLED, MAX_LEVEL, MAX_ROOTS, MEASURED, PENDING, array_problem, corner_bits,
                                   root_origins, size_problem, tree_problem)
from tables.refined.layout import RefinedLayout

Array = NDArray[np.float64]
Index = NDArray[np.int64]


class RefinedTable(BRDF):
    """A locally refined table (module docstring); a BRDF (``eval(wi, wo)``, zero below the
    horizon), declaring isotropy when its layout is isotropic and never reciprocity.

    Parameters
    ----------
    layout : RefinedLayout
        Axes and box.
    base : sequence of int, (d,)
        Root cells per axis (>= 1).
    max_level : int
        Most splits of a root cell (0 … :data:`MAX_LEVEL`).
    lattice : ndarray of int64, (N, d)
        Node coordinates in finest-cell units.
    values : ndarray, (N, C)
        f_r at the nodes (1/sr).
    status : ndarray of uint8, (N,)
        :data:`MEASURED`, :data:`FILLED` or (while a plan builds it) :data:`PENDING`.
    origin, level, child, split, parent, corners : ndarrays, (M, d), (M, d), (M,), (M,), (M,), (M, 2^d)
        The cells: low corner (lattice units), halvings per axis, first child (−1: a
        leaf), the split axes' bit mask (bit d − 1 − k for axis k; 0 for a leaf), parent
        (−1: a root) and corner node ids.  Roots are cells 0 … prod(base) − 1.
    """

    def __init__(self, layout: RefinedLayout, base: Sequence[int], max_level: int, lattice: ArrayLike,
                 values: ArrayLike, status: ArrayLike, origin: ArrayLike, level: ArrayLike, child: ArrayLike,
                 split: ArrayLike, parent: ArrayLike, corners: ArrayLike, *, name: str = "refined",
                 wavelengths_nm: Sequence[float] | None = None, description: str = "",
                 provenance: Mapping[str, Any] | None = None) -> None:
        self.layout, self.base, self.max_level = layout, tuple(int(b) for b in base), int(max_level)
        self.lattice = np.asarray(lattice, dtype=np.int64)
        self.values = np.asarray(values, dtype=np.float64)
        self.status = np.asarray(status, dtype=np.uint8)
        self.origin, self.level = np.asarray(origin, dtype=np.int64), np.asarray(level, dtype=np.int64)
        self.child, self.parent = np.asarray(child, dtype=np.int64), np.asarray(parent, dtype=np.int64)
        self.split = np.asarray(split, dtype=np.int64)
        self.corners = np.asarray(corners, dtype=np.int64)
        self.name, self.description = name, description
        self.wavelengths_nm = tuple(float(w) for w in wavelengths_nm) if wavelengths_nm else None
        self.provenance = dict(provenance or {})
        self._check()
        self._index = {k: i for i, k in enumerate(self._keys(self.lattice).tolist())}

    # ---------------------------------------------------------------- construction
    @classmethod
    def empty(cls, layout: RefinedLayout, base: Sequence[int], max_level: int, **kw: Any) -> "RefinedTable":
        """The base grid alone: its nodes :data:`PENDING`, no channels yet."""
        d = layout.ndim
        problem = size_problem(d, base, max_level)
        if problem:
            raise TableError(f"{problem} (axes {layout.axes})")
        origin = root_origins(base, max_level)
        table = cls(layout, base, max_level, np.zeros((0, d)), np.zeros((0, 0)), np.zeros(0), np.zeros((0, d)),
                    np.zeros((0, d)), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros((0, 1 << d)), **kw)
        table._add_cells(origin, np.zeros_like(origin), -1)
        return table

    def _keys(self, lattice: Index) -> Index:
        """One int64 key per node (wrapped on periodic axes), (K,)."""
        ext = np.asarray(self.base, dtype=np.int64) << self.max_level
        m = np.where(self.layout.periodic, np.mod(lattice, ext), lattice)
        span = ext + ~self.layout.periodic
        strides = np.cumprod(np.concatenate([span[1:], [1]])[::-1])[::-1]
        return (m * strides).sum(axis=-1)

    def _node_ids(self, lattice: Index) -> Index:
        """Ids of the nodes at ``lattice`` (K, d), creating the missing ones as PENDING."""
        keys = self._keys(lattice).tolist()
        ids = np.empty(len(keys), dtype=np.int64)
        new_rows = []
        for j, k in enumerate(keys):
            i = self._index.get(k)
            if i is None:
                i = self._index[k] = len(self.lattice) + len(new_rows)
                new_rows.append(j)
            ids[j] = i
        if new_rows:
            ext = np.asarray(self.base, dtype=np.int64) << self.max_level
            fresh = np.where(self.layout.periodic, np.mod(lattice[new_rows], ext), lattice[new_rows])
            self.lattice = np.concatenate([self.lattice, fresh])
            self.values = np.concatenate([self.values, np.full((len(new_rows), self.values.shape[1]), np.nan)])
            self.status = np.concatenate([self.status, np.zeros(len(new_rows), dtype=np.uint8)])
        return ids

    def _add_cells(self, origin: Index, level: Index, parent: Index | int) -> Index:
        """Append cells (low corners ``origin`` (K, d), halvings ``level`` (K, d)); returns their ids."""
        d = self.layout.ndim
        corners = self._node_ids(self.corner_lattice(origin, level).reshape(-1, d)).reshape(len(origin), 1 << d)
        first = len(self.origin)
        self.origin = np.concatenate([self.origin, origin])
        self.level = np.concatenate([self.level, level])
        self.child = np.concatenate([self.child, np.full(len(origin), -1, dtype=np.int64)])
        self.split = np.concatenate([self.split, np.zeros(len(origin), dtype=np.int64)])
        self.parent = np.concatenate([self.parent, np.broadcast_to(np.asarray(parent, dtype=np.int64), len(origin))])
        self.corners = np.concatenate([self.corners, corners])
        return np.arange(first, first + len(origin))

    def corner_lattice(self, origin: ArrayLike, level: ArrayLike) -> Index:
        """Lattice coordinates of the 2^d corners of cells (``origin``, ``level``) (K, d): (K, 2^d, d)
        (not wrapped on periodic axes)."""
        origin = np.asarray(origin, dtype=np.int64)
        return origin[:, None, :] + self.sizes(level)[:, None, :] * corner_bits(self.layout.ndim)[None]

    @property
    def span(self) -> Array:
        """Width (rad) of one finest-lattice step along each axis, (d,)."""
        ext = np.asarray(self.base, dtype=np.float64) * (1 << self.max_level)
        return (self.layout.hi - self.layout.lo) / ext

    def sizes(self, level: ArrayLike) -> Index:
        """Cell widths in lattice units of cells with halvings ``level`` (..., d)."""
        return np.left_shift(1, self.max_level - np.asarray(level, dtype=np.int64))

    def refine(self, cells: ArrayLike, axes: ArrayLike | None = None) -> Index:
        """Halve the leaf ``cells`` along the axes of bit masks ``axes`` (default all); returns
        the ids of the new nodes.

        ``axes[i]`` has bit d − 1 − k set to halve cell i along axis k (1 … 2^d − 1).  New
        nodes are :data:`PENDING` and hold the value the cell interpolated there (what a
        blind node keeps, and what :func:`tables.refined.error.surplus` compares with).
        """
        d = self.layout.ndim
        cells = np.asarray(cells, dtype=np.int64).reshape(-1)
        masks = np.full(len(cells), (1 << d) - 1) if axes is None else np.asarray(axes, dtype=np.int64).reshape(-1)
        if masks.shape != cells.shape or np.any((masks < 1) | (masks >= 1 << d)):
            raise TableError(f"axes must hold one bit mask in [1, {(1 << d) - 1}] per cell")
        if len(np.unique(cells)) != len(cells) or (cells.size and (cells.min() < 0 or cells.max() >= len(self.origin))):
            raise TableError(f"cell ids must be distinct and lie in [0, {len(self.origin)})")
        along = (masks[:, None] >> np.arange(d - 1, -1, -1)) & 1  # (K, d)
        if np.any(self.child[cells] >= 0) or np.any((self.level[cells] + along) > self.max_level):
            raise TableError("only leaf cells can be split, and no axis past max_level")
        if np.any(self.status == PENDING):
            raise TableError("measure the pending nodes before splitting further")
        if not len(cells):
            return np.zeros(0, dtype=np.int64)
        n_before, origins, levels, parents, firsts = len(self.lattice), [], [], [], []
        count = len(self.origin)
        for mask in np.unique(masks):
            pick = np.flatnonzero(masks == mask)
            axis = along[pick[0]].astype(bool)
            offsets = np.zeros((1 << int(axis.sum()), d), dtype=np.int64)
            offsets[:, axis] = corner_bits(int(axis.sum()))
            level = self.level[cells[pick]] + along[pick]
            half = self.sizes(level)
            origins.append((self.origin[cells[pick]][:, None, :] + half[:, None, :] * offsets[None]).reshape(-1, d))
            levels.append(np.repeat(level, len(offsets), axis=0))
            parents.append(np.repeat(cells[pick], len(offsets)))
            firsts.append((pick, count + len(offsets) * np.arange(len(pick))))
            count += len(pick) * len(offsets)
        self._add_cells(np.concatenate(origins), np.concatenate(levels), np.concatenate(parents))
        new = np.arange(n_before, len(self.lattice))
        if new.size:  # the children are not linked yet: this interpolates in the cells as they were
            self.values[new] = self.eval_coords(self.coords_of(new))
        for pick, first in firsts:
            self.child[cells[pick]], self.split[cells[pick]] = first, masks[pick]
        return new

    def set_readings(self, ids: ArrayLike, values: ArrayLike, measured: ArrayLike) -> None:
        """Give the PENDING nodes ``ids`` their readings ``values`` (K, C) where ``measured``.

        The others (blind poses) become :data:`FILLED`: a split's node keeps the value its
        cell interpolated; a base node takes the mean of its base-grid neighbours.
        """
        ids, vals = np.asarray(ids, dtype=np.int64).reshape(-1), np.asarray(values, dtype=np.float64)
        ok = np.asarray(measured, dtype=bool).reshape(-1)
        if vals.ndim != 2 or len(vals) != len(ids) or ok.shape != ids.shape:
            raise TableError(f"values must be (K, C) and measured (K,) for K = {len(ids)} ids; got "
                             f"{vals.shape}, {ok.shape}")
        if np.any(self.status[ids] != PENDING):
            raise TableError("readings can only be given to pending nodes")
        if np.any(~np.isfinite(vals[ok])):
            raise TableError("a measured value is not finite")
        if self.values.shape[1] == 0:
            self.values = np.full((len(self.lattice), vals.shape[1]), np.nan)
        if vals.shape[1] != self.values.shape[1]:
            raise TableError(f"readings have {vals.shape[1]} channels; the table has {self.values.shape[1]}")
        self.values[ids[ok]] = vals[ok]
        self.status[ids] = np.where(ok, MEASURED, FILLED)
        self._fill_base(ids[~ok])

    def _fill_base(self, ids: Index) -> None:
        """Blind nodes without a value: mean of their known base-grid neighbours, repeated."""
        todo = ids[~np.all(np.isfinite(self.values[ids]), axis=1)]
        step = 1 << self.max_level
        ext = np.asarray(self.base, dtype=np.int64) << self.max_level
        offsets = np.concatenate([np.eye(self.layout.ndim, dtype=np.int64), -np.eye(self.layout.ndim, dtype=np.int64)])
        for _ in range(sum(self.base) + 1):
            if not todo.size:
                return
            done = []
            for i in todo:
                around = self.lattice[i] + step * offsets
                around = around[np.all(self.layout.periodic | ((around >= 0) & (around <= ext)), axis=1)]
                keys = self._keys(around).tolist()
                near = [self._index[k] for k in keys if k in self._index]
                vals = self.values[near][np.all(np.isfinite(self.values[near]), axis=1)] if near else []
                if len(vals):
                    done.append((i, np.mean(vals, axis=0)))
            for i, v in done:
                self.values[i] = v
            todo = np.asarray([i for i in todo if not np.all(np.isfinite(self.values[i]))], dtype=np.int64)
        if todo.size:
            raise TableError(f"{todo.size} blind base nodes have no measured neighbour to be filled from")

    # ---------------------------------------------------------------- queries
    @property
    def channels(self) -> int:
        """Channels C (0 before the first readings)."""
        return int(self.values.shape[1])

    def leaves(self) -> Index:
        """Ids of the leaf cells."""
        return np.flatnonzero(self.child < 0)

    def coords_of(self, ids: ArrayLike) -> Array:
        """Physical coordinates (rad) of nodes ``ids``, (K, d)."""
        return self.layout.lo + self.span * self.lattice[np.asarray(ids, dtype=np.int64)]

    def poses_of(self, ids: ArrayLike) -> Array:
        """Instrument poses (θi, φi, θo, φo) of nodes ``ids``, (K, 4)."""
        return self.layout.poses(self.coords_of(ids))

    def eval_coords(self, x: ArrayLike) -> Array:
        """Interpolated values at coordinates ``x`` (..., d) in rad: (..., C); NaN rows stay NaN."""
        x = np.asarray(x, dtype=np.float64)
        lead, d = x.shape[:-1], self.layout.ndim
        if not len(self.origin) or not self.channels:
            raise TableError("refined table: no cells to evaluate yet (an empty skeleton, or no readings)")
        if x.shape[-1:] != (d,):
            raise TableError(f"refined table: coordinates must be (..., {d}) for {self.layout.axes}; got {x.shape}")
        flat = x.reshape(-1, d)
        bad = ~np.all(np.isfinite(flat), axis=1)
        base = np.asarray(self.base, dtype=np.int64)
        u = (np.where(bad[:, None], 0.0, flat) - self.layout.lo) / (self.layout.hi - self.layout.lo) * base
        u = np.where(self.layout.periodic, np.mod(u, base), np.clip(u, 0.0, base))
        out = np.empty((len(u), self.channels))
        refined_eval(np.ascontiguousarray(u), base, self.child, self.split, self.corners, self.values, out)
        out[bad] = np.nan
        return out.reshape(*lead, self.channels)

    @property
    def is_isotropic(self) -> bool:
        """Declared isotropy: the layouts in (θi, θo, φd) assume it; aniso4 does not."""
        return self.layout.name != "aniso4"

    is_reciprocal = False  #: a measured tree declares no reciprocity

    def _eval_rows(self, wi: Array, wo: Array, out: Array) -> None:
        """The BRDF kernel: f_r at direction rows (M, 3) x 2 into ``out`` (M, C); 0 below the horizon."""
        up = (wi[:, 2] > 0.0) & (wo[:, 2] > 0.0)
        out[:] = 0.0
        if np.any(up):
            out[up] = self.eval_coords(self.layout.coords(wi[up], wo[up]))

    @property
    def nbytes(self) -> int:
        """Bytes of what the table stores (lattice, values, status and the cell tree)."""
        return int(sum(a.nbytes for a in (self.lattice, self.values, self.status, self.origin, self.level,
                                           self.child, self.split, self.parent, self.corners)))

    def counts(self) -> dict[str, int]:
        """Nodes measured and filled, cells and leaves, and the deepest level."""
        return {"nodes": len(self.lattice), "measured": int(np.sum(self.status == MEASURED)),
                "filled": int(np.sum(self.status == FILLED)), "cells": len(self.origin),
                "leaves": int(np.sum(self.child < 0)), "depth": int(self.level.max(initial=0))}

    def _check(self) -> None:
        for check in (array_problem, tree_problem):  # in order: the tree check trusts the arrays' shapes
            problem = check(self)
            if problem:
                raise TableError(f"refined table: {problem}")


__all__ = ["RefinedTable", "PENDING", "MEASURED", "FILLED", "MAX_LEVEL", "MAX_ROOTS"]
