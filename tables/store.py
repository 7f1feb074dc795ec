"""The campaign file: an append-only HDF5 measurement log that survives ``kill -9``.

One HDF5 file per campaign (layout in ``docs/file-format.md``).  The log ``/log/readings``
is a 1-D resizable dataset of :func:`reading_dtype` rows, chunked, shuffled, deflated and
fletcher32-checksummed.  :meth:`CampaignStore.append` writes one batch and flushes it, with
the file in SWMR mode, so

* a :class:`CampaignReader` in another process can follow the log while it grows, and
* a crash mid-write loses at most the batch being written: :meth:`CampaignStore.open`
  recovers a file left open by a killed writer (it copies every object through a SWMR
  reader into a fresh file and atomically replaces the original), and readers keep only
  the *verified prefix*: rows whose ``seq`` equals their index and whose batch is complete.

Gridded tables are written with :meth:`CampaignStore.write_table` (see
:mod:`tables.h5tables`); the file leaves SWMR mode for that and re-enters it on the next
append.  A ``<file>.lock`` holding the writer's PID refuses a second live writer.

The campaign runner (``gonio``) uses: :meth:`CampaignStore.create` / :meth:`CampaignStore.open`,
:func:`new_batch` + :meth:`CampaignStore.append`, :meth:`CampaignStore.readings` (to replay
after a crash), :meth:`CampaignStore.write_table`, :func:`tables.h5tables.read_table` and
:func:`compact` (rewrite a finished file without the space per-batch flushes left behind).
"""

from __future__ import annotations

import json
import os
import time
from typing import Any, Mapping

import h5py
import numpy as np
from numpy.typing import NDArray

from tables.errors import StoreError
from tables.h5tables import FORMAT_NAME, FORMAT_VERSION, software_version, write_table_group

LOG = "/log/readings"
#: Reading flags (bit values of the ``flags`` field).
FLAG_SATURATED, FLAG_BLIND, FLAG_DARK, FLAG_CALIBRATION, FLAG_RETRIED = 1, 2, 4, 8, 16
POSE = ("theta_i", "phi_i", "theta_o", "phi_o")


def reading_dtype(channels: int) -> np.dtype:
    """Row type of the log for C channels.

    Fields: ``seq`` (u8, 0-based reading number), ``batch`` (u4), ``batch_rows`` (u4, rows
    in that batch), ``commanded`` and ``actual`` (f8[4], the pose θi, φi, θo, φo in rad),
    ``value`` and ``uncertainty`` (f8[C], 1/sr, one sigma), ``range`` (i4, detector gain
    range), ``flags`` (u4, ``FLAG_*`` bits), ``t_instrument`` (f8, simulated seconds since the
    campaign start), ``t_wall`` (f8, Unix seconds).
    """
    if not isinstance(channels, (int, np.integer)) or channels < 1:
        raise StoreError("<campaign>", "channels", f"must be an integer >= 1; got {channels!r}")
    c = int(channels)
    return np.dtype([("seq", "<u8"), ("batch", "<u4"), ("batch_rows", "<u4"),
                     ("commanded", "<f8", (4,)), ("actual", "<f8", (4,)),
                     ("value", "<f8", (c,)), ("uncertainty", "<f8", (c,)),
                     ("range", "<i4"), ("flags", "<u4"), ("t_instrument", "<f8"), ("t_wall", "<f8")])


def new_batch(n: int, channels: int, **columns: Any) -> NDArray:
    """A batch of ``n`` readings with the given columns filled (others zero, ``t_wall`` = now).

    Example: ``new_batch(2, 3, commanded=poses, actual=poses, value=v, uncertainty=s)``.
    ``seq``, ``batch`` and ``batch_rows`` are assigned by :meth:`CampaignStore.append`.
    """
    rows = np.zeros(n, dtype=reading_dtype(channels))
    rows["t_wall"] = time.time()
    for name, value in columns.items():
        if name not in rows.dtype.names:
            raise StoreError("<batch>", name, f"unknown column; allowed {rows.dtype.names}")
        rows[name] = value
    return rows


def verified_prefix(rows: NDArray) -> int:
    """Number of leading rows that are whole: ``seq == index`` and every batch complete."""
    n = rows.shape[0]
    if n == 0:
        return 0
    good = rows["seq"] == np.arange(n, dtype=np.uint64)
    bad = np.nonzero(~good)[0]
    k = int(bad[0]) if bad.size else n
    while k > 0:
        last = rows[k - 1]
        first = k - 1 - np.sum(rows["batch"][:k][::-1] == last["batch"]) + 1
        if k - first == int(last["batch_rows"]):
            return k
        k = int(first)
    return 0


def _copy_through_swmr(path: str) -> None:
    """Rewrite a file left open by a killed writer: copy via a SWMR reader, then replace."""
    tmp = f"{path}.recover-{os.getpid()}"
    try:
        with h5py.File(path, "r", libver="latest", swmr=True) as src, h5py.File(tmp, "w", libver="latest") as dst:
            for key, val in src.attrs.items():
                dst.attrs[key] = val
            for name in src:
                src.copy(src[name], dst, name=name)
            if LOG in dst:
                log = dst[LOG]
                keep = verified_prefix(log[...])
                log.resize((keep,))
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        raise StoreError(path, "/", f"cannot recover the file: {exc}") from None
    finally:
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
    _check_lock(path)
    _copy_through_swmr(path)


def _check_lock(path: str) -> None:
    """Raise StoreError if ``<path>.lock`` names a live process other than this one."""
    lock = f"{path}.lock"
    if not os.path.exists(lock):
        return
    try:
        pid = int(open(lock).read().strip() or "0")
    except (OSError, ValueError):
        pid = 0
    if pid > 0 and pid != os.getpid() and _alive(pid):
        raise StoreError(path, "<lock>", f"in use by a live writer (pid {pid}, {lock})")


def _acquire_lock(path: str) -> str:
    """Take ``<path>.lock`` atomically (O_EXCL); a stale lock (dead writer) is replaced."""
    lock = f"{path}.lock"
    for _ in range(3):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            _check_lock(path)  # raises while another live process holds it
            try:
                os.remove(lock)  # stale, or our own: take it over
            except FileNotFoundError:
                pass
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(str(os.getpid()))
        return lock
    raise StoreError(path, "<lock>", f"could not take the writer lock {lock}")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class CampaignStore:
    """Writer of one campaign file.  Use :meth:`create` or :meth:`open`, not the constructor."""

    def __init__(self, path: str, channels: int) -> None:
        self.path = path
        self.channels = channels
        self.dtype = reading_dtype(channels)
        self._lock = _acquire_lock(path)
        self._file: h5py.File | None = None
        self._batch = 0

    # -------------------------------------------------------------- opening
    @classmethod
    def create(cls, path: str | os.PathLike, channels: int, *, spec: Mapping[str, Any] | None = None,
               seed: int | None = None, wavelengths_nm=None, chunk_rows: int = 1024,
               overwrite: bool = False) -> "CampaignStore":
        """Create a new campaign file with an empty log.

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
        with h5py.File(path, "w", libver="latest") as f:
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
        store._reopen(swmr=True)
        return store

    @classmethod
    def open(cls, path: str | os.PathLike) -> "CampaignStore":
        """Open an existing campaign file to append (resume), recovering it after a crash."""
        path = os.fspath(path)
        if not os.path.exists(path):
            raise StoreError(path, "/", "no such file")
        _check_lock(path)  # before any recovery copy: never replace a file a live writer holds
        try:
            with h5py.File(path, "r", libver="latest") as f:
                channels = _check_campaign(path, f)
        except OSError:
            _copy_through_swmr(path)  # left open by a killed writer
            with h5py.File(path, "r", libver="latest") as f:
                channels = _check_campaign(path, f)
        store = cls(path, channels)
        store._reopen(swmr=True)
        rows = store._file[LOG][...]
        keep = verified_prefix(rows)
        if keep < rows.shape[0]:
            store._reopen(swmr=False)
            store._file[LOG].resize((keep,))
            store._reopen(swmr=True)
        store._batch = int(rows["batch"][keep - 1]) + 1 if keep else 0
        return store

    def _reopen(self, swmr: bool) -> None:
        if self._file is not None:
            if bool(self._file.swmr_mode) == swmr:
                return
            self._file.close()
        try:
            self._file = h5py.File(self.path, "a", libver="latest")
            if swmr:
                self._file.swmr_mode = True
        except (OSError, RuntimeError) as exc:  # e.g. a second writer of the file in this process
            self._file = None
            raise StoreError(self.path, "/", f"cannot open for writing: {exc}") from None

    # -------------------------------------------------------------- log
    def __len__(self) -> int:
        return int(self._handle()[LOG].shape[0])

    def _handle(self) -> h5py.File:
        if self._file is None:
            raise StoreError(self.path, "/", "store is closed")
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
        self._reopen(swmr=True)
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

        The stored provenance adds the campaign spec and seed to the table's own.
        """
        self._reopen(swmr=False)
        camp = self._handle()["campaign"].attrs
        extra = {"campaign_spec": json.loads(camp["spec_json"]), "seed": int(camp["seed"])}
        group = write_table_group(self._handle(), table, name or table.name, filter, extra)
        self._handle().flush()
        return group

    def close(self) -> None:
        """Flush and close the file and release the writer lock."""
        if self._file is not None:
            self._file.close()
            self._file = None
            if os.path.exists(self._lock):
                os.remove(self._lock)

    def __enter__(self) -> "CampaignStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _check_campaign(path: str, f: h5py.File) -> int:
    if f.attrs.get("format") != FORMAT_NAME:
        raise StoreError(path, "/@format", f"not a {FORMAT_NAME} file (got {f.attrs.get('format')!r})")
    if LOG not in f or "campaign" not in f:
        raise StoreError(path, LOG, "missing the measurement log")
    channels = int(f["campaign"].attrs.get("channels", 0))
    if f[LOG].dtype != reading_dtype(max(channels, 1)):
        raise StoreError(path, LOG, f"row type does not match reading_dtype({channels})")
    return channels


def _stored_spec(f: h5py.File) -> dict:
    """The campaign spec a campaign file stores in ``/campaign`` (JSON attribute)."""
    return json.loads(f["campaign"].attrs["spec_json"])


class CampaignReader:
    """Read-only follower of a campaign file, safe while a writer is appending (SWMR)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = os.fspath(path)
        try:
            self._file = h5py.File(self.path, "r", libver="latest", swmr=True)
        except OSError as exc:
            raise StoreError(self.path, "/", f"cannot open for SWMR reading: {exc}") from None
        self.channels = _check_campaign(self.path, self._file)

    def refresh(self) -> int:
        """Pick up rows the writer has flushed since; returns the current row count."""
        ds = self._file[LOG]
        ds.refresh()
        return int(ds.shape[0])

    @property
    def spec(self) -> dict:
        """The campaign spec stored at creation."""
        return _stored_spec(self._file)

    def readings(self) -> NDArray:
        """The verified prefix of the log as seen now."""
        rows = self._file[LOG][...]
        return rows[:verified_prefix(rows)]

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "CampaignReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
