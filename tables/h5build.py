"""A gridded table built chunk by chunk into an HDF5 file, bounded in memory, resumable.

:class:`GridBuild` writes a table of any size in the layout of :mod:`tables.h5tables`
(``/tables/<name>`` with ``values``, ``mask``, ``axes`` and the usual attributes), one
HDF5 chunk at a time, so the writing process holds a few chunks, never the table.  Its
states on disk:

* the table is built in ``<out>.partial`` beside the output; the file is created whole
  (every dataset allocated, a ``build_done`` flag per chunk at 0), then written in SWMR
  mode: each chunk's values and mask are written and flushed *before* its flag is set and
  flushed, so a kill at any instruction leaves the chunks whose flag is set intact, and
  at worst recomputes the one being written;
* :meth:`GridBuild.open` on a ``.partial`` left by a killed writer clears its writer flags
  (:func:`tables.h5safe.cleared_copy`), checks that it was started for the same
  tabulation (the caller's ``key``), and reports the chunks still to do;
* :meth:`GridBuild.finish` renames the file onto the output (:func:`tables.atomic.replace`)
  without editing it (a table whose flags are all set is finished): the output is absent
  or whole, never half-written, and a kill during the rename leaves a ``.partial`` that
  the next run renames.

A ``<out>.partial.lock`` refuses a second live writer.  A table is refused before
anything is written when the disk cannot hold its uncompressed size.
"""

from __future__ import annotations

import json
import os
import shutil
from typing import Any, Mapping

import h5py
import numpy as np
from numpy.typing import NDArray

from tables.atomic import acquire_lock, replace, temp_name
from tables.errors import StoreError
from tables.h5safe import cleared_copy, guarded, read_superblock
from tables.h5tables import (BUILD_DONE, FILTERS, FORMAT_NAME, FORMAT_VERSION, chunk_shape, is_partial,  # noqa: F401
                             software_version, write_param)
from tables.param import Parameterization
from tables.precision import value_dtype

PARTIAL = ".partial"
DONE = BUILD_DONE


def grid_chunks(shape: tuple[int, ...], itemsize: int) -> list[tuple[slice, slice]]:
    """The (axis-0, axis-1) slices of every storage chunk of a ``shape`` (grid + (C,)) table.

    Chunks are those of :func:`tables.h5tables.chunk_shape`: one axis-0 slab, split along
    axis 1 when it exceeds :data:`tables.h5tables.CHUNK_BYTES`.  C order.
    """
    _, n1 = chunk_shape(shape, itemsize)[:2]
    return [(slice(i, i + 1), slice(j, min(j + n1, shape[1])))
            for i in range(shape[0]) for j in range(0, shape[1], n1)]


def _check_space(path: str, nbytes: int) -> None:
    folder = os.path.dirname(os.path.abspath(path))
    free = shutil.disk_usage(folder).free
    if free < nbytes:
        raise StoreError(path, "/", f"the table needs up to {nbytes / 2**30:.2f} GiB uncompressed; "
                                    f"{folder} has {free / 2**30:.2f} GiB free")


class GridBuild:
    """A table under construction in ``<out>.partial``.  Use :meth:`open`, then
    :meth:`write` every chunk of :attr:`chunks` not yet :attr:`done`, then :meth:`finish`.

    Attributes
    ----------
    out, partial : str
        The output file, and the file being built.
    chunks : list of (slice, slice)
        Axis-0 and axis-1 slices of every chunk (:func:`grid_chunks`).
    done : ndarray of bool, shape (len(chunks),)
        Chunks already written (by this or a killed earlier writer).
    """

    def __init__(self, out: str, file: h5py.File, name: str, chunks: list[tuple[slice, slice]]) -> None:
        self.out, self.partial, self.name = out, out + PARTIAL, name
        self._file, self.chunks = file, chunks
        self._group = file["tables"][name]
        self.done = self._group[DONE][...].astype(bool)

    @classmethod
    def open(cls, out: str | os.PathLike, name: str, param: Parameterization, channels: int, *, key: str,
             dtype: Any = np.float32, filter: str = "gzip4", attrs: Mapping[str, Any] | None = None,
             check_space: bool = True) -> "GridBuild":
        """Start the table ``name`` of ``param`` × ``channels`` in ``<out>.partial``, or resume it.

        Parameters
        ----------
        out : path
            The table file to make; an existing one is never touched until :meth:`finish`.
        key : str
            What is being tabulated (sample, layout, precision...); a ``.partial`` started
            with another key is refused rather than mixed.
        dtype : float32 or float64
            Storage precision.
        filter : str
            A name of :data:`tables.h5tables.FILTERS`.
        attrs : mapping, optional
            Group attributes (units, method, provenance_json, wavelengths_nm...).

        Raises
        ------
        StoreError
            A ``.partial`` of another tabulation, a live writer, a damaged ``.partial``,
            an unknown filter, or not enough free disk space.
        """
        out = os.fspath(out)
        dt = value_dtype(dtype).newbyteorder("<")
        if filter not in FILTERS:
            raise StoreError(out, f"/tables/{name}", f"unknown filter {filter!r}; allowed {sorted(FILTERS)}")
        shape = tuple(param.shape) + (int(channels),)
        partial = out + PARTIAL
        folder = os.path.dirname(os.path.abspath(out))
        if not os.path.isdir(folder):
            raise StoreError(out, "/", f"the folder {folder} does not exist")
        acquire_lock(partial)
        try:
            if os.path.exists(partial):
                f = _reopen(partial, name, key)
            else:
                if check_space:
                    _check_space(out, int(np.prod(shape)) * dt.itemsize + int(np.prod(param.shape)))
                f = _create(partial, name, param, shape, dt, filter, key, dict(attrs or {}))
            f.swmr_mode = True
        except BaseException:
            os.remove(partial + ".lock")
            raise
        return cls(out, f, name, grid_chunks(shape, dt.itemsize))

    def pending(self) -> list[int]:
        """Indices of the chunks still to write."""
        return [int(k) for k in np.nonzero(~self.done)[0]]

    def write(self, k: int, values: NDArray, mask: NDArray) -> None:
        """Write chunk ``k``: ``values`` (chunk grid + (C,)) and ``mask`` (chunk grid, bool).

        Values and mask are flushed before the chunk's flag, so a kill leaves it either
        whole and flagged or unflagged (to be recomputed).
        """
        s0, s1 = self.chunks[k]
        g = self._group
        expect = (s0.stop - s0.start, s1.stop - s1.start) + g["values"].shape[2:]
        if values.shape != expect or mask.shape != expect[:-1]:
            raise StoreError(self.partial, f"{g.name}/values", f"chunk {k} must have shape {expect}; got {values.shape}")
        g["values"][s0, s1] = values
        g["mask"][s0, s1] = mask.astype(np.uint8)
        self._file.flush()
        g[DONE][k] = 1
        self._file.flush()
        self.done[k] = True

    def finish(self) -> str:
        """Rename the whole ``.partial`` onto the output; returns its path.

        Nothing in the file is edited: a table whose every ``build_done`` flag is set *is*
        finished (:func:`tables.h5tables.is_partial`), so a kill at any moment leaves either
        the ``.partial`` (resumed, or renamed by the next run) or the output.

        Raises
        ------
        StoreError
            Chunks are still missing.
        """
        if not self.done.all():
            raise StoreError(self.partial, f"/tables/{self.name}",
                             f"{int((~self.done).sum())} of {self.done.size} chunks are not written yet")
        self._file.close()
        replace(self.partial, self.out)
        self._unlock()
        return self.out

    def close(self) -> None:
        """Close without finishing (the ``.partial`` stays, to be resumed)."""
        if self._file.id.valid:
            self._file.close()
        self._unlock()

    def _unlock(self) -> None:
        try:
            os.remove(self.partial + ".lock")
        except FileNotFoundError:
            pass

    def __enter__(self) -> "GridBuild":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _create(partial: str, name: str, param: Parameterization, shape: tuple[int, ...], dt: np.dtype,
            filter: str, key: str, attrs: dict[str, Any]) -> h5py.File:
    """A new ``.partial`` with every dataset allocated (written under a temporary name first)."""
    tmp = temp_name(partial, "create")
    with h5py.File(tmp, "w", libver="latest") as f:
        f.attrs.update({"format": FORMAT_NAME, "format_version": FORMAT_VERSION,
                        "software_version": software_version()})
        g = f.create_group("tables").create_group(name)
        opts = dict(FILTERS[filter], fletcher32=True)
        g.create_dataset("values", shape=shape, dtype=dt, chunks=chunk_shape(shape, dt.itemsize), **opts)
        g.create_dataset("mask", shape=shape[:-1], dtype=np.uint8, chunks=chunk_shape(shape, dt.itemsize)[:-1],
                         compression="gzip", compression_opts=4, fletcher32=True)
        g.create_dataset(DONE, shape=(len(grid_chunks(shape, dt.itemsize)),), dtype=np.uint8)
        write_param(g, param)
        attrs.setdefault("units", "1/sr")
        attrs.setdefault("method", "linear")
        attrs.setdefault("provenance_json", json.dumps({}))
        attrs.setdefault("wavelengths_nm", np.zeros(0))
        g.attrs.update({**attrs, "channels": shape[-1], "software_version": software_version(), "filter": filter,
                        "build_key": key})
    replace(tmp, partial)
    return h5py.File(partial, "r+", libver="latest")


def _reopen(partial: str, name: str, key: str) -> h5py.File:
    """Open a ``.partial`` for more writing, clearing a killed writer's flags first."""
    with guarded(partial, "/"):
        if read_superblock(partial).writer_open:
            tmp = temp_name(partial, "cleared")
            cleared_copy(partial, tmp)
            replace(tmp, partial)
        f = h5py.File(partial, "r+", libver="latest")
    try:
        g = f.get(f"tables/{name}")
        stored = None if g is None else g.attrs.get("build_key")
        if g is None or DONE not in g or stored != key:
            raise StoreError(partial, f"/tables/{name}", "an unfinished build of another tabulation "
                                                         "(different sample, layout or precision); remove it to start over")
    except BaseException:
        f.close()
        raise
    return f


__all__ = ["GridBuild", "grid_chunks", "is_partial", "PARTIAL"]
