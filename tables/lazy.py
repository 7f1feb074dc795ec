"""Lazy, chunk-aligned access to a table's values in an HDF5 dataset.

:class:`LazyGrid` stands in for the ``values`` ndarray of a :class:`tables.Table`: it
reads whole axis-0 slabs (the chunk unit of ``docs/file-format.md``) on demand and keeps
the most recently used ones in a byte-bounded LRU cache, so a table far larger than memory
can be queried; only the slabs that bracket the queries are ever read.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Sequence

import numpy as np
from numpy.typing import NDArray


class LazyGrid:
    """Values ``grid_shape + (C,)`` read from ``dataset`` by axis-0 slab.

    Parameters
    ----------
    dataset : h5py.Dataset
        The ``values`` dataset (its file must stay open).
    cache_bytes : int
        Upper bound of the slab cache.
    """

    def __init__(self, dataset, cache_bytes: int = 512 << 20) -> None:
        self.dataset = dataset
        self.shape = tuple(dataset.shape)
        self.ndim = len(self.shape)
        self.dtype = np.dtype(np.float64)
        self.slab_bytes = int(np.prod(self.shape[1:])) * 8
        self.max_slabs = max(2, int(cache_bytes) // max(self.slab_bytes, 1))
        self._cache: OrderedDict[int, NDArray] = OrderedDict()
        self.slabs_read = 0

    def _slab(self, i: int) -> NDArray[np.float64]:
        if i in self._cache:
            self._cache.move_to_end(i)
            return self._cache[i]
        slab = np.ascontiguousarray(self.dataset[i], dtype=np.float64)
        self.slabs_read += 1
        self._cache[i] = slab
        while len(self._cache) > self.max_slabs:
            self._cache.popitem(last=False)
        return slab

    def read_slabs(self, indices: Sequence[int]) -> NDArray[np.float64]:
        """Stack of the axis-0 slabs ``indices``: shape ``(len(indices),) + shape[1:]``."""
        return np.stack([self._slab(int(i)) for i in indices])

    def read_cells(self, flat: NDArray[np.int64]) -> NDArray[np.float64]:
        """Values (n, C) at flat cell indices of the grid."""
        per_slab = int(np.prod(self.shape[1:-1]))
        out = np.empty((flat.size, self.shape[-1]))
        i0 = flat // per_slab
        for i in np.unique(i0):
            sel = i0 == i
            out[sel] = self._slab(int(i)).reshape(-1, self.shape[-1])[flat[sel] % per_slab]
        return out

    def __getitem__(self, key) -> NDArray[np.float64]:
        if isinstance(key, (int, np.integer)):
            return self._slab(int(key))
        return np.asarray(self.dataset[key], dtype=np.float64)

    def __array__(self, dtype=None, copy=None) -> NDArray:
        arr = np.asarray(self.dataset[...], dtype=np.float64)
        return arr if dtype is None else arr.astype(dtype)
