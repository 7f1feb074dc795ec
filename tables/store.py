"""The campaign file: an append-only HDF5 measurement log that survives ``kill -9``.

One HDF5 file per campaign (layout in ``docs/file-format.md``).  The log ``/log/readings``
is a 1-D resizable dataset of :func:`reading_dtype` rows, chunked, shuffled, deflated and
fletcher32-checksummed.  Every state the file passes through on disk is recoverable:

* :meth:`CampaignStore.create` writes the new file under a temporary name and renames it
  into place, so a kill during creation leaves no file or a whole one;
* :meth:`CampaignStore.append` writes one batch and flushes it with the file in SWMR mode
  (the only mode in which the file is ever open for writing under its own name), so a
  :class:`CampaignReader` in another process can follow the log while it grows, and a
  crash loses at most the batch being written;
* :meth:`CampaignStore.write_table` closes the file, copies it, writes the table into the
  copy and renames the copy over the original: the log and every earlier table survive a
  kill at any instruction, and a table is either whole or absent;
* :meth:`CampaignStore.open` recovers a file left flagged open by a killed writer: it
  clears the flags on a byte copy (:func:`tables.h5safe.cleared_copy`, the equivalent of
  ``h5clear``), copies every object into a fresh file keeping only the log's *verified
  prefix* (rows whose ``seq`` equals their index and whose batch is complete), and
  atomically replaces the original.

A ``<file>.lock`` holding the writer's PID refuses a second live writer; temporary files a
dead writer left beside the file (``<file>.<tag>-<pid>``) are removed on the next open.

The campaign runner (``gonio``) uses: :meth:`CampaignStore.create` / :meth:`CampaignStore.open`,
:func:`new_batch` + :meth:`CampaignStore.append`, :meth:`CampaignStore.readings` (to replay
after a crash), :meth:`CampaignStore.write_table`, :func:`tables.h5tables.read_table` and
:func:`compact` (rewrite a finished file without the space per-batch flushes left behind).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from typing import Any, Mapping

import h5py
import numpy as np
from numpy.typing import NDArray

from tables.atomic import acquire_lock, check_lock, remove_stale_temps, replace, temp_name
from tables.errors import StoreError
from tables.log_rows import (  # noqa: F401 - the log format, re-exported
    FLAG_BLIND, FLAG_CALIBRATION, FLAG_DARK, FLAG_RETRIED, FLAG_SATURATED, LOG, MAX_CHANNELS, POSE, new_batch,
    reading_dtype, verified_prefix)
from tables.h5probe import probe
from tables.h5safe import cleared_copy, guarded, json_attr, open_read, read_superblock
from tables.h5tables import FORMAT_NAME, FORMAT_VERSION, software_version, write_table_group

def _copy_objects(src: h5py.File, dst: h5py.File) -> None:
    """Every attribute and object of ``src`` into ``dst``, the log cut to its verified prefix."""
    for key, val in src.attrs.items():
        dst.attrs[key] = val
    for name in src:
        src.copy(src[name], dst, name=name)
    if LOG in dst:
        log = dst[LOG]
        log.resize((verified_prefix(log[...]),))


def _recover(path: str) -> None:
    """Rewrite a campaign file into a fresh one (every object, the verified log), atomically.

    The source is read plainly from a flag-cleared copy when a writer died with the file
    open, so a kill in any write mode is recovered and a damaged file fails fast.
    """
    cleared, out = temp_name(path, "cleared"), temp_name(path, "recover")
    try:
        source = path
        if read_superblock(path).writer_open:
            cleared_copy(path, cleared)
            source = cleared
        with guarded(path, "/ (recovery)"):
            with h5py.File(source, "r") as src, h5py.File(out, "w", libver="latest") as dst:
                _copy_objects(src, dst)
        replace(out, path)
    except StoreError as exc:
        raise StoreError(path, exc.where, f"cannot recover the file: {exc.problem}") from None
    except OSError as exc:
        raise StoreError(path, "/", f"cannot recover the file: {exc}") from None
    finally:
        for tmp in (cleared, out):
            if os.path.exists(tmp):
                os.remove(tmp)


def compact(path: str | os.PathLike) -> None:
    """Rewrite a campaign file into a fresh one, keeping every object and the verified log.

    Reclaims the space that per-batch flushes leave behind (each flush of a compressed,
    checksummed chunk writes it anew) and clears the "open for writing" flag a killed
    writer leaves.  Refused while a live writer holds the file's lock.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise StoreError(path, "/", "no such file")
    check_lock(path)
    _recover(path)


def _refuse_second_writer_here(path: str) -> None:
    """Raise StoreError if a :class:`CampaignStore` of this process has ``path`` open."""
    if os.path.realpath(path) in CampaignStore._open_here:
        raise StoreError(path, "/", "cannot open for writing: a CampaignStore of this process has it open")


class CampaignStore:
    """Writer of one campaign file.  Use :meth:`create` or :meth:`open`, not the constructor."""

    #: Real paths of the files a store of this process has open for writing.
    _open_here: set[str] = set()

    def __init__(self, path: str, channels: int) -> None:
        self.path = path
        self.channels = channels
        self.dtype = reading_dtype(channels)
        check_lock(path)
        _refuse_second_writer_here(path)
        self._lock = acquire_lock(path)
        CampaignStore._open_here.add(os.path.realpath(path))
        remove_stale_temps(path)
        self._file: h5py.File | None = None
        self._closed = False
        self._batch = 0

    # -------------------------------------------------------------- opening
    @classmethod
    def create(cls, path: str | os.PathLike, channels: int, *, spec: Mapping[str, Any] | None = None,
               seed: int | None = None, wavelengths_nm=None, chunk_rows: int = 1024,
               overwrite: bool = False) -> "CampaignStore":
        """Create a new campaign file with an empty log (written aside, then renamed into place).

        Parameters
        ----------
        path : path of the ``.h5`` file (refused if it exists, unless ``overwrite``)
        channels : C, values per reading
        spec : the campaign spec (stored as JSON in ``/campaign`` attribute ``spec_json``)
        seed : random seed of the campaign, stored for provenance
        wavelengths_nm : wavelength per channel, optional
        chunk_rows : rows per log chunk (the unit of I/O and checksumming)
        """
        path = os.fspath(path)
        if os.path.exists(path) and not overwrite:
            raise StoreError(path, "/", "file exists (use CampaignStore.open to resume)")
        store = cls(path, int(channels))
        tmp = temp_name(path, "create")
        try:
            with h5py.File(tmp, "w", libver="latest") as f:
                f.attrs.update({"format": FORMAT_NAME, "format_version": FORMAT_VERSION,
                                "software_version": software_version(),
                                "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
                camp = f.create_group("campaign")
                camp.attrs["spec_json"] = json.dumps(spec or {}, sort_keys=True, default=str)
                camp.attrs["seed"] = -1 if seed is None else int(seed)
                camp.attrs["channels"] = int(channels)
                camp.attrs["wavelengths_nm"] = np.asarray(wavelengths_nm if wavelengths_nm is not None else [], float)
                f.create_dataset(LOG, shape=(0,), maxshape=(None,), dtype=store.dtype, chunks=(int(chunk_rows),),
                                 compression="gzip", compression_opts=4, shuffle=True, fletcher32=True)
            replace(tmp, path)
        except BaseException:
            store.close()
            if os.path.exists(tmp):
                os.remove(tmp)
            raise
        store._reopen()
        return store

    @classmethod
    def open(cls, path: str | os.PathLike) -> "CampaignStore":
        """Open an existing campaign file to append (resume), recovering it after a crash."""
        path = os.fspath(path)
        if not os.path.exists(path):
            raise StoreError(path, "/", "no such file")
        check_lock(path)  # before any recovery copy: never replace a file a live writer holds
        _refuse_second_writer_here(path)
        remove_stale_temps(path)
        probe(path)  # a file whose metadata HDF5 loops on is refused in seconds, not read for ever
        if read_superblock(path).writer_open:
            _recover(path)  # left open by a killed writer
        with guarded(path, LOG):
            with h5py.File(path, "r") as f:
                channels = _check_campaign(path, f)
                rows = f[LOG][...]
        if verified_prefix(rows) < rows.shape[0]:
            _recover(path)  # a batch cut short: keep the verified prefix
            rows = rows[:verified_prefix(rows)]
        store = cls(path, channels)
        store._reopen()
        store._batch = int(rows["batch"][-1]) + 1 if rows.shape[0] else 0
        return store

    def _reopen(self) -> None:
        """Open the file for appending in SWMR mode (the only way it is opened for writing)."""
        if self._file is not None:
            return
        try:
            self._file = h5py.File(self.path, "a", libver="latest")
            self._file.swmr_mode = True
        except (OSError, RuntimeError) as exc:  # e.g. a second writer of the file in this process
            if self._file is not None:
                self._file.close()
            self._file = None
            raise StoreError(self.path, "/", f"cannot open for writing: {exc}") from None

    # -------------------------------------------------------------- log
    def __len__(self) -> int:
        return int(self._handle()[LOG].shape[0])

    def _handle(self) -> h5py.File:
        if self._closed:
            raise StoreError(self.path, "/", "store is closed")
        self._reopen()
        return self._file

    def append(self, batch: NDArray) -> int:
        """Append one batch of readings and flush it to disk; returns the first ``seq``.

        ``batch`` is a structured array from :func:`new_batch` (or any array with the same
        fields); ``seq``, ``batch`` and ``batch_rows`` are overwritten here.
        """
        rows = np.asarray(batch)
        if rows.dtype.names is None or set(rows.dtype.names) != set(self.dtype.names) or rows.ndim != 1:
            raise StoreError(self.path, LOG, f"batch must be a 1-D array of reading_dtype({self.channels})")
        shapes = {name: (rows.dtype[name].shape, self.dtype[name].shape) for name in self.dtype.names}
        bad = {name: got for name, (got, want) in shapes.items() if got != want}
        if bad:  # astype would silently broadcast or truncate channels
            raise StoreError(self.path, LOG, f"batch field shapes {bad} do not match the log's "
                             f"{ {name: shapes[name][1] for name in bad} } ({self.channels} channels)")
        rows = rows.astype(self.dtype)
        if not rows.size:
            return len(self)
        log = self._handle()[LOG]
        start = int(log.shape[0])
        rows["seq"] = np.arange(start, start + rows.size, dtype=np.uint64)
        rows["batch"] = self._batch
        rows["batch_rows"] = rows.size
        log.resize((start + rows.size,))
        log[start:] = rows
        log.flush()
        self._handle().flush()
        self._batch += 1
        return start

    def readings(self) -> NDArray:
        """Every recorded reading (the verified prefix), as a structured array."""
        rows = self._handle()[LOG][...]
        return rows[:verified_prefix(rows)]

    @property
    def spec(self) -> dict:
        """The campaign spec stored at creation."""
        return _stored_spec(self._handle())

    # -------------------------------------------------------------- tables
    def write_table(self, table, name: str | None = None, filter: str = "gzip4") -> str:
        """Write a gridded :class:`tables.Table` under ``/tables/<name>``; returns the HDF5 path.

        A :class:`tables.warped.WarpedTable` goes to ``/warped/<name>`` and a recovered NDF
        (:class:`tables.retro.RetroNDF`) to ``/ndf/<name>`` (:mod:`tables.h5warped`), and a
        :class:`tables.refined.RefinedTable` to ``/refined/<name>`` (:mod:`tables.refined.store`),
        the same way.

        The file is closed, copied, the table written into the copy, and the copy renamed
        over the original: a kill at any moment leaves the file as it was or with the whole
        table.  The stored provenance adds the campaign spec and seed to the table's own.
        """
        camp = self._handle()["campaign"].attrs
        extra = {"campaign_spec": json.loads(camp["spec_json"]), "seed": int(camp["seed"])}
        self._file.close()
        self._file = None
        tmp = temp_name(self.path, "table")
        try:
            shutil.copyfile(self.path, tmp)
            with h5py.File(tmp, "a", libver="latest") as f:
                group = _write_group(f, table, name, filter, extra)
            replace(tmp, self.path)
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)
        return group

    def close(self) -> None:
        """Flush and close the file and release the writer lock."""
        if self._file is not None:
            self._file.close()
            self._file = None
        if not self._closed:
            self._closed = True
            CampaignStore._open_here.discard(os.path.realpath(self.path))
            if os.path.exists(self._lock):
                os.remove(self._lock)

    def __enter__(self) -> "CampaignStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _write_group(f: h5py.File, table: Any, name: str | None, filter: str, extra: Mapping[str, Any]) -> str:
    """``write_table_group``, or the :mod:`tables.h5warped` writer of a warped table or an NDF,
    or the :mod:`tables.refined.store` one of a refined table."""
    from tables.refined.store import write_refined_group
    from tables.h5warped import write_ndf_group, write_warped_group
    from tables.refined.table import RefinedTable
    from tables.retro import RetroNDF
    from tables.warped import WarpedTable

    if isinstance(table, RefinedTable):
        return write_refined_group(f, table, name or table.name, extra)
    if isinstance(table, WarpedTable):
        return write_warped_group(f, table, name or "measured", extra)
    if isinstance(table, RetroNDF):
        return write_ndf_group(f, table, name or "ndf", extra)
    return write_table_group(f, table, name or table.name, filter, extra)


def _check_campaign(path: str, f: h5py.File) -> int:
    """Validate the root and ``/campaign`` of an open campaign file; returns its channel count."""
    with guarded(path, "/@format"):
        fmt = f.attrs.get("format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode("utf-8", "replace")
    if fmt != FORMAT_NAME:
        raise StoreError(path, "/@format", f"not a {FORMAT_NAME} file (got {str(fmt)[:60]!r})")
    with guarded(path, LOG):
        if LOG not in f or "campaign" not in f:
            raise StoreError(path, LOG, "missing the measurement log")
        channels = f["campaign"].attrs.get("channels", 0)
        dtype = f[LOG].dtype
    if not isinstance(channels, (int, np.integer)) or not 1 <= int(channels) <= MAX_CHANNELS:
        raise StoreError(path, "/campaign@channels", f"must be an integer in [1, {MAX_CHANNELS}]; got {channels!r:.60}")
    if dtype != reading_dtype(int(channels)):
        raise StoreError(path, LOG, f"row type does not match reading_dtype({int(channels)})")
    return int(channels)


def _stored_spec(f: h5py.File) -> dict:
    """The campaign spec a campaign file stores in ``/campaign`` (JSON attribute)."""
    return json_attr(f.filename, f["campaign"], "spec_json")


class CampaignReader:
    """Read-only follower of a campaign file, safe while a writer is appending (SWMR).

    ``timeout_s``: probe the file first (:func:`tables.h5probe.probe`), for files from elsewhere.
    """

    def __init__(self, path: str | os.PathLike, timeout_s: float | None = None) -> None:
        self.path = os.fspath(path)
        if timeout_s is not None:
            probe(self.path, timeout_s)
        self._file = open_read(self.path)
        try:
            self.channels = _check_campaign(self.path, self._file)
        except StoreError:
            self._file.close()
            raise

    def refresh(self) -> int:
        """Pick up rows the writer has flushed since; returns the current row count."""
        with guarded(self.path, LOG):
            ds = self._file[LOG]
            if self._file.swmr_mode:
                ds.refresh()
            return int(ds.shape[0])

    @property
    def spec(self) -> dict:
        """The campaign spec stored at creation."""
        return _stored_spec(self._file)

    def readings(self) -> NDArray:
        """The verified prefix of the log as seen now."""
        with guarded(self.path, LOG):
            rows = self._file[LOG][...]
        return rows[:verified_prefix(rows)]

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "CampaignReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
