"""The study log: each finished acquisition as one JSON line, so that an interrupted study resumes.

``study.partial.jsonl`` in a study's output folder is written by the client process only
(never by a Dask worker), one line appended and flushed (and fsynced) per finished
acquisition, in the order acquisitions finish.  Its first line is a header naming the spec
it was written for: the SHA-256 of the validated spec (the output folder excepted, so a
moved folder still resumes) and the spec itself.  Each further line is
``{"key": AcquisitionKey.name, "rows": [...]}``.  JSON keeps every float exactly (Python
writes the shortest repr that reads back to the same double; NaN and infinities as
``NaN``/``Infinity``), so a resumed study writes the same ``study.csv`` as one that ran
at a stretch.

When a study starts, :class:`StudyLog` reads the log its folder holds, if any:

* written for the same spec: its acquisitions are finished and are not run again;
* written for another spec: :class:`~gonio.study.spec.StudyError` naming the folder and the
  spec keys that differ (two studies are never mixed in one CSV);
* a last line cut short (a kill mid-write) is dropped, and the next append overwrites it; an
  unreadable line before the last is an error that names the line.

The runner removes the log once the artefacts are written: a finished study leaves its
artefacts only, and running it again recomputes it (as before logs existed).
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import pathlib
from typing import Any, BinaryIO, Iterable, Mapping

from gonio.study.spec import StudyError

#: The log's file name in the output folder.
LOG_NAME = "study.partial.jsonl"
#: Version of the log's layout (its header's ``study_log``).
LOG_FORMAT = 1


def _plain(value: Any) -> Any:
    """JSON for numpy scalars (exact: ``.item()`` gives the same double or integer)."""
    if hasattr(value, "item") and getattr(value, "shape", None) == ():
        return value.item()
    raise TypeError(f"a study point holds a {type(value).__name__}, which the study log cannot store")


def _dumps(value: Any, sort_keys: bool = True) -> bytes:
    return json.dumps(value, sort_keys=sort_keys, separators=(",", ":"), default=_plain).encode()


def spec_identity(spec: Mapping[str, Any]) -> dict[str, Any]:
    """What identifies a study: its validated spec without ``out``, as JSON reads it back."""
    return json.loads(_dumps({k: v for k, v in spec.items() if k != "out"}))


def spec_digest(spec: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of :func:`spec_identity`: the same for the same study in any folder."""
    return hashlib.sha256(_dumps(spec_identity(spec))).hexdigest()


class StudyLog:
    """The finished acquisitions of the study ``spec`` in the folder ``out`` (see the module docstring).

    Reading happens at construction and writes nothing; the folder and the log are created
    by the first :meth:`append`.

    Parameters
    ----------
    out : pathlib.Path
        The study's output folder.
    spec : dict
        The validated spec (with ``label``).
    keys : iterable of str
        The names of the sweep's acquisitions (:attr:`~gonio.study.sweep.AcquisitionKey.name`).

    Attributes
    ----------
    path : pathlib.Path
        ``out / LOG_NAME``.
    digest : str
        :func:`spec_digest` of ``spec``.
    finished : dict
        Acquisition name -> its rows, for every acquisition the log holds (and every one appended).

    Raises
    ------
    StudyError
        The log was written for another spec, or is damaged before its last line.
    """

    def __init__(self, out: pathlib.Path, spec: Mapping[str, Any], keys: Iterable[str]) -> None:
        self.out = pathlib.Path(out)
        self.path = self.out / LOG_NAME
        self.identity = spec_identity(spec)
        self.digest = spec_digest(spec)
        self.finished: dict[str, list[dict[str, Any]]] = {}
        self._valid_bytes = 0  # the log's bytes up to its last whole, valid line (0: no header)
        self._read_bytes = 0  # the log's size when it was read
        self._fh: BinaryIO | None = None
        self._read(set(keys))

    def _read(self, keys: set[str]) -> None:
        try:
            data = self.path.read_bytes()
            self._read_bytes = len(data)
        except FileNotFoundError:
            return
        except OSError as exc:
            raise StudyError(f"{self.out}: cannot read the study log {LOG_NAME}: {exc}") from None
        *lines, tail = data.split(b"\n")  # tail: a last line without its newline, dropped
        end = 0
        for number, raw in enumerate(lines, start=1):
            try:
                record = json.loads(raw)
                if not isinstance(record, dict):
                    raise ValueError("not a JSON object")
            except ValueError:
                if number == len(lines) and not tail:
                    break  # the last line, cut short: dropped
                raise StudyError(f"{self.path}: line {number} is not a study log record; the log is damaged "
                                 f"(remove it to start the study afresh)") from None
            if number == 1:
                self._check_header(record)
            else:
                self._take(record, number, keys)
            end += len(raw) + 1
        self._valid_bytes = end

    def _check_header(self, header: Mapping[str, Any]) -> None:
        if header.get("study_log") != LOG_FORMAT:
            raise StudyError(f"{self.path}: not a study log of format {LOG_FORMAT} (remove it to start afresh)")
        if header.get("spec_sha256") == self.digest:
            return
        old = header.get("spec") if isinstance(header.get("spec"), dict) else {}
        differ = sorted(k for k in set(old) | set(self.identity) if old.get(k) != self.identity.get(k))
        raise StudyError(f"{self.out}: holds an unfinished study of another spec ({LOG_NAME} differs in "
                         f"{', '.join(differ) or 'its digest'}); finish that one with its own spec, or remove "
                         f"{self.path} or choose another output folder to start this one")

    def _take(self, record: Mapping[str, Any], number: int, keys: set[str]) -> None:
        key, rows = record.get("key"), record.get("rows")
        if key not in keys or not isinstance(rows, list):
            raise StudyError(f"{self.path}: line {number} records {key!r}, not an acquisition of this study "
                             f"(remove the log to start afresh)")
        self.finished[key] = rows

    def _open(self) -> BinaryIO:
        self.out.mkdir(parents=True, exist_ok=True)
        fh: BinaryIO = open(self.path, "ab")  # appends; truncated below, once the lock is ours
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            raise StudyError(f"{self.out}: another process is writing this study ({LOG_NAME} is locked)") from None
        if os.fstat(fh.fileno()).st_size != self._read_bytes:  # another run wrote it after we read it
            fh.close()
            raise StudyError(f"{self.out}: {LOG_NAME} changed since this run read it (another run wrote to it); "
                             f"run the study again to resume from everything it holds")
        fh.truncate(self._valid_bytes)  # drop a last line cut short (or a header cut short)
        if not self._valid_bytes:
            fh.write(_dumps({"study_log": LOG_FORMAT, "spec_sha256": self.digest, "spec": self.identity}) + b"\n")
        return fh

    def append(self, key: str, rows: list[dict[str, Any]]) -> None:
        """Record one finished acquisition (flushed and fsynced before this returns)."""
        if self._fh is None:
            self._fh = self._open()
        self._fh.write(_dumps({"key": key, "rows": rows}, sort_keys=False) + b"\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.finished[key] = rows

    def close(self) -> None:
        """Close the log (it stays on disk for a resume)."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def remove(self) -> None:
        """Close and delete the log (the study is finished and its artefacts written)."""
        self.close()
        self.path.unlink(missing_ok=True)

    def __enter__(self) -> "StudyLog":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["StudyLog", "LOG_NAME", "LOG_FORMAT", "spec_digest", "spec_identity"]
