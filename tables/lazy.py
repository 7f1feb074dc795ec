"""Lazy, chunk-aligned access to a table's values in an HDF5 dataset.

:class:`LazyGrid` stands in for the ``values`` ndarray of a :class:`tables.Table`: it
reads whole axis-0 slabs (the chunk unit of ``docs/file-format.md``) on demand and keeps
the most recently used ones in a byte-bounded LRU cache, so a table far larger than memory
can be queried; only the slabs that bracket the queries are ever read.  Slabs come back in
the dataset's precision (float32 or float64; other float datasets as float64) unless a
``dtype`` is asked for.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any, Iterator, Sequence

import numpy as np
from numpy.typing import NDArray

from tables.precision import kept_dtype, value_dtype


def _sub_axis(a0: Any, i0: int, i1: int, rows: NDArray) -> tuple[Any, NDArray, list[int]]:
    """A 1- or 2-node axis-0 standing in for the slabs (i0, i1), with rewrapped queries."""
    from tables.param import Axis

    rows = rows.copy()
    if i0 == i1:
        return Axis(a0.name, a0.nodes[i0:i0 + 1]), rows, [i0]
    lo = a0.nodes[i0]
    hi = a0.nodes[i1] if i1 > i0 else a0.nodes[0] + a0.period
    if a0.period > 0.0:
        rows[:, 0] = lo + np.mod(rows[:, 0] - lo, a0.period)
    return Axis(a0.name, np.array([lo, hi])), rows, [i0, i1]


class LazyGrid:
    """Values ``grid_shape + (C,)`` read from ``dataset`` by axis-0 slab.

    Parameters
    ----------
    dataset : h5py.Dataset
        The ``values`` dataset (its file must stay open).
    cache_bytes : int
        Upper bound (bytes) of the slab cache; a budget under one slab caches nothing (each
        query group reads its slabs anew).
    dtype : {None, float32, float64}
        Precision of the slabs returned; None: the dataset's if float32 or float64, else float64.
    """

    def __init__(self, dataset, cache_bytes: int = 512 << 20, dtype: Any = None) -> None:
        self.dataset = dataset
        self.shape = tuple(dataset.shape)
        self.ndim = len(self.shape)
        self.dtype = kept_dtype(dataset.dtype) if dtype is None else value_dtype(dtype)
        self.cache_bytes = int(cache_bytes)
        self.slab_bytes = int(np.prod(self.shape[1:])) * self.dtype.itemsize
        self.max_slabs = int(cache_bytes) // max(self.slab_bytes, 1)  # 0: a budget under one slab caches none
        self._cache: OrderedDict[int, NDArray] = OrderedDict()
        self.slabs_read = 0

    def with_dtype(self, dtype: Any) -> "LazyGrid":
        """A new lazy view of the same dataset returning ``dtype`` slabs (its own cache)."""
        return LazyGrid(self.dataset, self.cache_bytes, dtype)

    def _slab(self, i: int) -> NDArray[np.floating]:
        if i in self._cache:
            self._cache.move_to_end(i)
            return self._cache[i]
        # a full cache gives its oldest slab's memory to the new one (no fresh pages to fault in)
        slab = self._cache.popitem(last=False)[1] if self.max_slabs and len(self._cache) >= self.max_slabs \
            else np.empty(self.shape[1:], dtype=self.dtype)
        self.dataset.read_direct(slab, np.s_[i])
        self.slabs_read += 1
        if self.max_slabs:
            self._cache[i] = slab
        return slab

    @property
    def bytes_read(self) -> int:
        """Bytes of values read from the file so far (as stored in memory, uncompressed)."""
        return self.slabs_read * self.slab_bytes

    @property
    def cached_bytes(self) -> int:
        """Bytes the slab cache holds now (never more than ``cache_bytes``)."""
        return len(self._cache) * self.slab_bytes

    def to_dask(self) -> Any:
        """The values as a ``dask.array`` over the dataset, one block per storage chunk
        (read under a lock: h5py is not thread-safe); nothing is read until computed."""
        import dask.array as da

        return da.from_array(self.dataset, chunks=self.dataset.chunks or "auto", lock=True, asarray=True,
                             name=False).astype(self.dtype)

    def read_slabs(self, indices: Sequence[int], out: NDArray | None = None) -> NDArray[np.floating]:
        """Stack of the axis-0 slabs ``indices``: shape ``(len(indices),) + shape[1:]``, into
        ``out`` when given (a reused buffer of that shape and :attr:`dtype`)."""
        if out is None:
            out = np.empty((len(indices),) + self.shape[1:], dtype=self.dtype)
        for k, i in enumerate(indices):
            out[k] = self._slab(int(i))
        return out

    def slab_groups(self, axis0: Any, rows: NDArray) -> Iterator[tuple[NDArray, Any, NDArray, list[int], NDArray]]:
        """The queries ``rows`` (M, D) grouped by the pair of axis-0 slabs each falls between.

        Yields ``(sel, sub_axis, sub_rows, slabs, values)``: the rows of the group, a 1- or
        2-node axis-0 standing in for its slabs, the group's queries (rewrapped on a periodic
        axis), the slab indices and their values.  The groups come from one stable counting
        sort of the pair's key; the values are read into one reused buffer (valid until the
        next group), so a batch costs the slabs it reads plus an in-memory lookup.
        """
        from tables.interpolate import locate_axis

        if rows.shape[0] == 0:
            return
        i0s, i1s, _ = locate_axis(axis0, rows[:, 0])
        n0 = axis0.size
        key = i0s.astype(np.int64) * n0 + i1s
        key = key.astype(np.int16 if n0 * n0 < 2**15 else np.int64)  # small keys: numpy's radix sort
        order = np.argsort(key, kind="stable")
        buffer = None
        for sel in np.split(order, np.flatnonzero(np.diff(key[order])) + 1):
            i0, i1 = divmod(int(key[sel[0]]), n0)
            sub_axis, sub_rows, slabs = _sub_axis(axis0, i0, i1, rows[sel])
            if buffer is None or buffer.shape[0] != len(slabs):
                buffer = np.empty((len(slabs),) + self.shape[1:], dtype=self.dtype)
            yield sel, sub_axis, sub_rows, slabs, self.read_slabs(slabs, out=buffer)

    def read_cells(self, flat: NDArray[np.int64]) -> NDArray[np.floating]:
        """Values (n, C) at flat cell indices of the grid."""
        per_slab = int(np.prod(self.shape[1:-1]))
        out = np.empty((flat.size, self.shape[-1]), dtype=self.dtype)
        i0 = flat // per_slab
        for i in np.unique(i0):
            sel = i0 == i
            out[sel] = self._slab(int(i)).reshape(-1, self.shape[-1])[flat[sel] % per_slab]
        return out

    def __getitem__(self, key) -> NDArray[np.floating]:
        if isinstance(key, (int, np.integer)):
            return self._slab(int(key)).copy()  # the cache recycles its slabs' memory
        return np.asarray(self.dataset[key], dtype=self.dtype)

    def __array__(self, dtype=None, copy=None) -> NDArray:
        arr = np.asarray(self.dataset[...], dtype=self.dtype)
        return arr if dtype is None else arr.astype(dtype)
