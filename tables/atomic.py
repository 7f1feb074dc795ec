"""Durable file operations beside an HDF5 file: writer locks, temporary files, atomic swaps.

* A ``<file>.lock`` holding the writer's PID, taken with ``O_EXCL``, refuses a second
  live writer; a lock whose process is dead is stale and taken over.
* Temporary files are named ``<file>.<tag>-<pid>`` beside the file (same file system, so
  a rename is atomic); the ones a dead process left are removed by the next writer.
* :func:`replace` makes a finished temporary file the file: fsync the data, rename, fsync
  the folder, so after a crash the path holds the old file or the new one, never a mix.
"""

from __future__ import annotations

import glob
import os

from tables.errors import StoreError

#: Tags of the temporary files the store writes (see :mod:`tables.store`).
TEMP_TAGS = ("create", "table", "cleared", "recover", "exr", "save")


def temp_name(path: str, tag: str) -> str:
    """A temporary file beside ``path`` owned by this process (``<path>.<tag>-<pid>``)."""
    return f"{path}.{tag}-{os.getpid()}"


def remove_stale_temps(path: str) -> None:
    """Remove temporary files beside ``path`` left by writers that are no longer alive."""
    for tmp in glob.glob(glob.escape(path) + ".*-*"):
        tag, _, pid = tmp[len(path) + 1:].rpartition("-")
        if tag in TEMP_TAGS and pid.isdigit() and not alive(int(pid)):
            try:
                os.remove(tmp)
            except OSError:
                pass


def replace(tmp: str, path: str) -> None:
    """fsync ``tmp``, rename it over ``path`` and fsync the folder (an atomic, durable swap)."""
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    try:
        fd = os.open(os.path.dirname(os.path.abspath(path)), os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def check_lock(path: str) -> None:
    """Raise StoreError if ``<path>.lock`` names a live process other than this one."""
    lock = f"{path}.lock"
    if not os.path.exists(lock):
        return
    try:
        pid = int(open(lock).read().strip() or "0")
    except (OSError, ValueError):
        pid = 0
    if pid > 0 and pid != os.getpid() and alive(pid):
        raise StoreError(path, "<lock>", f"in use by a live writer (pid {pid}, {lock})")


def acquire_lock(path: str) -> str:
    """Take ``<path>.lock`` atomically (O_EXCL); a stale lock (dead writer) is replaced."""
    lock = f"{path}.lock"
    for _ in range(3):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            check_lock(path)  # raises while another live process holds it
            try:
                os.remove(lock)  # stale, or our own: take it over
            except FileNotFoundError:
                pass
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(str(os.getpid()))
        return lock
    raise StoreError(path, "<lock>", f"could not take the writer lock {lock}")


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
