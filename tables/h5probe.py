"""A time-bounded read of an HDF5 file's metadata, in a forked child.

Some damage makes HDF5 itself loop for ever (measured: 1 of 10,000 mutated files, one
flipped bit in the global heap that holds a string attribute, read plainly), which no
check inside the process can interrupt.  :func:`probe` reads every object header and
attribute of a file in a forked child with a deadline; the parent waits in Python, so the
wait is time-bounded (a :class:`~tables.errors.StoreError` past ``timeout_s``) and Ctrl-C
ends it.  The commands (``gonio info``, ``query``, ``export``), ``tables.open(...,
timeout_s=...)``, :class:`tables.store.CampaignReader` with ``timeout_s`` and the resume
(:meth:`tables.store.CampaignStore.open`) probe the files they are handed.
"""

from __future__ import annotations

import os
import signal
import time

import h5py

from tables.errors import StoreError
from tables.h5safe import READ_ERRORS, open_read, read_superblock


#: Default deadline (s) of :func:`probe`: reading a sound file's metadata takes milliseconds.
PROBE_TIMEOUT_S = 10.0
#: Datasets up to this size are read whole by the probe (axes, masks, small logs).
PROBE_READ_BYTES = 1 << 20


def _touch(action) -> None:
    """Run ``action``; a damaged object's error is the caller's to find, not the probe's."""
    try:
        action()
    except READ_ERRORS:
        pass


def _objects(root: h5py.Group, limit: int = 100_000) -> list:
    """Every object reachable from ``root`` by name, walking on past damaged links (which
    ``visititems`` stops at); at most ``limit`` objects, each visited once."""
    found, queue, seen = [], [root], set()
    while queue and len(found) < limit:
        obj = queue.pop()
        found.append(obj)
        if not isinstance(obj, h5py.Group):
            continue
        names: list = []
        _touch(lambda: names.extend(obj.keys()))
        for name in names:
            try:
                child = obj[name]
                key = child.id.__hash__()
            except READ_ERRORS:
                continue
            if key not in seen:
                seen.add(key)
                queue.append(child)
    return found


def _read_metadata(path: str) -> None:
    """Every attribute, object header and small dataset of ``path`` (what readers touch),
    each on its own, so that damage in one does not hide a loop in another."""
    with open_read(path) as f:
        for obj in _objects(f):
            keys: list = []
            _touch(lambda: keys.extend(obj.attrs.keys()))
            for key in keys:
                _touch(lambda: obj.attrs[key])
            if isinstance(obj, h5py.Dataset):
                _touch(lambda: obj[()] if obj.size * obj.dtype.itemsize <= PROBE_READ_BYTES else None)


def probe(path: str | os.PathLike, timeout_s: float = PROBE_TIMEOUT_S) -> None:
    """Read the metadata of ``path`` in a forked child; refuse the file if that does not end.

    A child that fails (a damaged object) is not an error here: the caller's own read then
    raises the typed error with its details.  POSIX only (elsewhere it returns at once).

    Raises
    ------
    StoreError
        The read did not end within ``timeout_s`` (HDF5 loops on the damage).
    KeyboardInterrupt
        Ctrl-C while waiting (the child is killed first).
    """
    path = os.fspath(path)
    read_superblock(path)  # the cheap checks first, in this process
    if not hasattr(os, "fork"):
        return
    pid = os.fork()
    if pid == 0:  # the child: read, then leave without running any of the parent's exit handlers
        try:
            _read_metadata(path)
        finally:
            os._exit(0)
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline:
            if os.waitpid(pid, os.WNOHANG)[0]:
                return
            time.sleep(0.002)
    except BaseException:
        _reap(pid)
        raise
    _reap(pid)
    raise StoreError(path, "/", f"reading its metadata did not end within {timeout_s:g} s "
                                "(damaged: HDF5 loops on it)")


def _reap(pid: int) -> None:
    try:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    except (ProcessLookupError, ChildProcessError):
        pass
