"""Opening HDF5 files that may be damaged, truncated or left open by a killed writer.

Every reader and the crash recovery of :mod:`tables.store` and :mod:`tables.h5tables`
open files through here, so that a file from anywhere is refused in well under a second
with a :class:`~tables.errors.StoreError` instead of hanging or raising an untyped error.

* :func:`read_superblock` checks, before HDF5 sees the file, what can be checked cheaply:
  the signature (at 0, 512, 1024, ... bytes), the superblock's own Jenkins lookup3
  checksum (versions 2 and 3), and its end-of-file address against the file's size.
  HDF5 makes that last check itself, except for SWMR readers, which is why a truncated
  file made the SWMR reader retry each unreadable object with a doubling back-off, for
  minutes, and why a global heap cut short made it (and a plain reader of a zero-filled
  copy) loop for ever.  Here it holds for every file: measured, 200 ``kill -9`` of a
  SWMR writer at random moments never left a file shorter than its end-of-file address.
* :func:`open_read` opens plainly when the superblock says the file was closed; with a
  SWMR reader limited to :data:`SWMR_READ_ATTEMPTS` attempts per metadata object
  (``H5Pset_metadata_read_attempts``, reached through the HDF5 library h5py loaded) only
  when a SWMR writer has it or had it when it died; and through a cleared copy when a
  plain writer died with it open.
* :func:`cleared_copy` is the equivalent of ``h5clear -s``: a byte copy of a file with
  the "open for writing" flags cleared (and the superblock checksum rewritten), which a
  plain reader can then open.  That is how a file killed in any write mode, SWMR or not,
  is recovered.
* :mod:`tables.h5probe` reads a file's metadata in a forked child with a deadline, for
  the damage on which HDF5 itself loops.
* :func:`guarded` turns whatever h5py raises while reading (``OSError``, ``KeyError``,
  ``RuntimeError``, ``ValueError``, ``TypeError``...) into a :class:`StoreError` naming
  the file and the object; :func:`json_attr` reads a JSON attribute bounded in size and
  depth and checked to be an object.

References
----------
The HDF Group, *HDF5 File Format Specification Version 3.0*, sec. II.A "Disk Format:
Level 0A - Format Signature and Superblock" (layouts of superblock versions 0-3, the file
consistency flags: bit 0 write access, bit 2 SWMR write access).
B. Jenkins, "lookup3.c" (2006), function ``hashlittle``: the checksum HDF5 uses for its
metadata (HDF5 spec, sec. III.H "Checksums").
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import shutil
import struct
import tempfile
from dataclasses import dataclass
from typing import Any, Iterator

import h5py

from tables.errors import StoreError

SIGNATURE = b"\x89HDF\r\n\x1a\n"
#: Consistency-flag bits that a writer sets while it has the file (write, SWMR write).
WRITER_FLAGS = 0x01 | 0x04
#: Attempts per metadata object for SWMR reads (HDF5's default is 100 with a doubling
#: back-off: minutes on a damaged file; 10 still absorbs a writer's torn reads).
SWMR_READ_ATTEMPTS = 10
#: Largest JSON attribute read (bytes) and deepest nesting accepted.
MAX_JSON_BYTES = 16 << 20
MAX_JSON_DEPTH = 64
_UNDEFINED = 0xFFFFFFFFFFFFFFFF

#: What h5py raises on damaged files (besides OSError): missing objects, bad checksums
#: surfacing as KeyError, heap decoding as RuntimeError, odd types as ValueError/TypeError.
READ_ERRORS = (OSError, KeyError, RuntimeError, ValueError, TypeError, IndexError, OverflowError,
               AttributeError, RecursionError, MemoryError, struct.error)


def lookup3(data: bytes, initval: int = 0) -> int:
    """Bob Jenkins' lookup3 ``hashlittle`` of ``data`` (the HDF5 metadata checksum).

    Parameters
    ----------
    data : bytes
        The bytes checksummed (for a v2/v3 superblock: everything before its checksum).
    initval : int
        The seed (HDF5 uses 0).

    Returns
    -------
    int
        The 32-bit hash.
    """
    mask = 0xFFFFFFFF

    def rot(x: int, k: int) -> int:
        return ((x << k) | (x >> (32 - k))) & mask

    length = len(data)
    a = b = c = (0xDEADBEEF + length + initval) & mask
    pos = 0
    while length - pos > 12:
        x, y, z = struct.unpack_from("<3I", data, pos)
        a, b, c = (a + x) & mask, (b + y) & mask, (c + z) & mask
        a = ((a - c) & mask) ^ rot(c, 4); c = (c + b) & mask
        b = ((b - a) & mask) ^ rot(a, 6); a = (a + c) & mask
        c = ((c - b) & mask) ^ rot(b, 8); b = (b + a) & mask
        a = ((a - c) & mask) ^ rot(c, 16); c = (c + b) & mask
        b = ((b - a) & mask) ^ rot(a, 19); a = (a + c) & mask
        c = ((c - b) & mask) ^ rot(b, 4); b = (b + a) & mask
        pos += 12
    if length == pos:
        return c
    x, y, z = struct.unpack("<3I", data[pos:].ljust(12, b"\0"))
    a, b, c = (a + x) & mask, (b + y) & mask, (c + z) & mask
    c = (c ^ b) - rot(b, 14) & mask
    a = (a ^ c) - rot(c, 11) & mask
    b = (b ^ a) - rot(a, 25) & mask
    c = (c ^ b) - rot(b, 16) & mask
    a = (a ^ c) - rot(c, 4) & mask
    b = (b ^ a) - rot(a, 14) & mask
    c = (c ^ b) - rot(b, 24) & mask
    return c


@dataclass(frozen=True)
class Superblock:
    """What :func:`read_superblock` found.

    Attributes
    ----------
    offset : int
        Byte offset of the signature (0, or past a user block).
    version : int
        Superblock version, 0-3.
    flags : int
        File consistency flags (``WRITER_FLAGS`` bits set: a writer has or had the file).
    flags_at : int
        Byte offset of the flags field (one byte in v2/v3, four in v0/v1).
    end : int
        Absolute end-of-file address (bytes): where HDF5 data end.
    checksum_span : int
        v2/v3: bytes from the signature covered by the checksum (0 for v0/v1).
    """

    offset: int
    version: int
    flags: int
    flags_at: int
    end: int
    checksum_span: int

    @property
    def writer_open(self) -> bool:
        """True when a writer has the file, or died with it open."""
        return bool(self.flags & WRITER_FLAGS)


def _find_signature(path: str, fh, size: int) -> int:
    offset = 0
    while offset + len(SIGNATURE) <= size:
        fh.seek(offset)
        if fh.read(len(SIGNATURE)) == SIGNATURE:
            return offset
        offset = 512 if offset == 0 else offset * 2
    raise StoreError(path, "<superblock>", f"not an HDF5 file (no signature in its {size} bytes)")


def _parse(path: str, raw: bytes, offset: int) -> Superblock:
    """Decode the fields of a superblock read at ``offset`` (HDF5 spec sec. II.A)."""
    version = raw[8] if len(raw) > 8 else -1
    if version in (2, 3):
        size_o = raw[9]
        span = 12 + 4 * size_o
        if size_o not in (2, 4, 8) or len(raw) < span + 4:
            raise StoreError(path, "<superblock>", f"truncated or bad v{version} superblock")
        stored = struct.unpack_from("<I", raw, span)[0]
        if lookup3(raw[:span]) != stored:
            raise StoreError(path, "<superblock>", "checksum mismatch: the superblock is damaged")
        base, _ext, eof = (int.from_bytes(raw[12 + k * size_o:12 + (k + 1) * size_o], "little") for k in range(3))
        return Superblock(offset, version, raw[11], offset + 11, base + eof, span)
    if version in (0, 1):
        size_o = raw[13] if len(raw) > 13 else 0
        first = 24 if version == 0 else 28
        if size_o not in (2, 4, 8) or len(raw) < first + 3 * size_o:
            raise StoreError(path, "<superblock>", f"truncated or bad v{version} superblock")
        flags = struct.unpack_from("<I", raw, 20)[0]
        base, _free, eof = (int.from_bytes(raw[first + k * size_o:first + (k + 1) * size_o], "little") for k in range(3))
        return Superblock(offset, version, flags, offset + 20, base + eof, 0)
    raise StoreError(path, "<superblock>", f"unknown superblock version {version}")


def read_superblock(path: str | os.PathLike) -> Superblock:
    """Read and check the superblock of ``path`` without HDF5.

    Raises
    ------
    StoreError
        No signature, an unknown version, a checksum mismatch, an undefined end-of-file
        address, or a file shorter than its end-of-file address.
    """
    path = os.fspath(path)
    try:
        size = os.path.getsize(path)
        with open(path, "rb") as fh:
            offset = _find_signature(path, fh, size)
            fh.seek(offset)
            sb = _parse(path, fh.read(96), offset)
    except OSError as exc:
        raise StoreError(path, "<file>", f"cannot read: {exc.strerror or exc}") from None
    if sb.end >= _UNDEFINED or sb.end < offset:
        raise StoreError(path, "<superblock>", f"bad end-of-file address {sb.end}")
    if sb.end > size:
        raise StoreError(path, "<superblock>", f"truncated: the file has {size} bytes, its data end at {sb.end}")
    return sb


def _hdf5_library() -> ctypes.CDLL | None:
    """The HDF5 shared library h5py has loaded (found in this process's memory map)."""
    try:
        with open("/proc/self/maps") as maps:
            paths = {line.split()[-1] for line in maps if "libhdf5" in line and ".so" in line}
    except OSError:
        return None
    for path in sorted(paths):
        if "_hl" not in os.path.basename(path):
            try:
                return ctypes.CDLL(path)
            except OSError:
                return None
    return None


def _swmr_fapl() -> h5py.h5p.PropFAID:
    """File-access properties of a bounded SWMR reader (latest format, no file locking)."""
    fapl = h5py.h5p.create(h5py.h5p.FILE_ACCESS)
    fapl.set_libver_bounds(h5py.h5f.LIBVER_LATEST, h5py.h5f.LIBVER_LATEST)
    fapl.set_file_locking(False, True)
    lib = _hdf5_library()
    setter = getattr(lib, "H5Pset_metadata_read_attempts", None)
    if setter is not None:
        setter.argtypes, setter.restype = [ctypes.c_int64, ctypes.c_uint], ctypes.c_int
        setter(fapl.id, SWMR_READ_ATTEMPTS)
    return fapl


def open_read(path: str | os.PathLike) -> h5py.File:
    """Open an HDF5 file read-only, safely, whatever state a writer left it in.

    A file closed by its writer opens plainly; one flagged open for writing (a live SWMR
    writer, or a killed one) through a SWMR reader with bounded read attempts.

    Raises
    ------
    StoreError
        The file is missing, damaged, truncated or not HDF5.
    """
    path = os.fspath(path)
    sb = read_superblock(path)
    with guarded(path, "/"):
        if not sb.writer_open:
            return h5py.File(path, "r")
        if sb.flags & 0x04:
            flags = h5py.h5f.ACC_RDONLY | h5py.h5f.ACC_SWMR_READ
            return h5py.File(h5py.h5f.open(path.encode(), flags, fapl=_swmr_fapl()))
    return _open_cleared(path)


def _open_cleared(path: str) -> h5py.File:
    """Read a file a non-SWMR writer left open, through a cleared copy (unlinked once open)."""
    fd, tmp = tempfile.mkstemp(suffix=".h5", prefix="gonio-cleared-")
    os.close(fd)
    try:
        cleared_copy(path, tmp)
        with guarded(path, "/ (cleared copy)"):
            return h5py.File(tmp, "r")
    finally:
        os.remove(tmp)  # POSIX: the open file lives on until closed


def _raise_eoa(raw: bytearray, at: int, size_o: int, file_end: int) -> None:
    """Set the superblock's end-of-allocation address at ``raw[at:at + size_o]`` to at least
    ``file_end`` (relative to the base address), as ``h5clear --increment`` does."""
    eoa = int.from_bytes(raw[at:at + size_o], "little")
    if eoa < file_end:
        raw[at:at + size_o] = int(file_end).to_bytes(size_o, "little")


def cleared_copy(path: str | os.PathLike, dst: str | os.PathLike) -> Superblock:
    """Copy ``path`` to ``dst`` with the writer flags cleared (``h5clear -s``) and the
    end-of-allocation address raised to the file's size (``h5clear -i``): a writer killed
    after it wrote objects past the address its superblock last recorded leaves them
    unreadable otherwise ("addr overflow").

    The v2/v3 superblock checksum is recomputed, so a plain (non-SWMR) reader opens the
    copy with HDF5's full checks.  The original is untouched.

    Returns
    -------
    Superblock
        The original's superblock.
    """
    path, dst = os.fspath(path), os.fspath(dst)
    sb = read_superblock(path)
    try:
        shutil.copyfile(path, dst)
        size = os.path.getsize(dst)
        with open(dst, "r+b") as fh:
            fh.seek(sb.offset)
            raw = bytearray(fh.read(max(sb.checksum_span + 4, 96)))
            at = sb.flags_at - sb.offset
            if sb.version >= 2:
                raw[at] &= ~WRITER_FLAGS & 0xFF
                _raise_eoa(raw, 12 + 2 * raw[9], raw[9], size - sb.offset)
                raw[sb.checksum_span:sb.checksum_span + 4] = struct.pack("<I", lookup3(bytes(raw[:sb.checksum_span])))
            else:
                raw[at:at + 4] = struct.pack("<I", sb.flags & ~WRITER_FLAGS)
                first = 24 if sb.version == 0 else 28
                _raise_eoa(raw, first + 2 * raw[13], raw[13], size - sb.offset)
            fh.seek(sb.offset)
            fh.write(raw)
    except OSError as exc:
        raise StoreError(path, "<file>", f"cannot copy to {dst}: {exc.strerror or exc}") from None
    return sb


@contextlib.contextmanager
def guarded(path: str | os.PathLike, where: str) -> Iterator[None]:
    """Turn any error h5py raises on a damaged file into a StoreError naming ``where``."""
    try:
        yield
    except StoreError:
        raise
    except READ_ERRORS as exc:
        text = str(exc) or type(exc).__name__
        raise StoreError(os.fspath(path), where, f"unreadable ({type(exc).__name__}: {text[:300]})") from None


def _depth(value: Any, limit: int) -> int:
    """Nesting depth of a parsed JSON value, stopping at ``limit`` (iterative)."""
    stack, deepest = [(value, 1)], 0
    while stack:
        item, depth = stack.pop()
        deepest = max(deepest, depth)
        if deepest > limit:
            return deepest
        children = item.values() if isinstance(item, dict) else item if isinstance(item, list) else ()
        stack.extend((child, depth + 1) for child in children)
    return deepest


def json_attr(path: str | os.PathLike, obj: h5py.HLObject, key: str, default: str | None = None) -> dict:
    """A JSON-object attribute of ``obj``, bounded in size and depth.

    Raises
    ------
    StoreError
        Missing (without ``default``), not a string, over :data:`MAX_JSON_BYTES`, not JSON,
        nested deeper than :data:`MAX_JSON_DEPTH`, or not a JSON object.
    """
    where = f"{obj.name}@{key}"
    with guarded(path, where):
        raw = obj.attrs.get(key, default)
    if raw is None:
        raise StoreError(os.fspath(path), where, "missing attribute")
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8", "replace")
    if not isinstance(raw, str):
        raise StoreError(os.fspath(path), where, f"must be a JSON string; got {type(raw).__name__}")
    if len(raw) > MAX_JSON_BYTES:
        raise StoreError(os.fspath(path), where, f"{len(raw)} characters exceeds {MAX_JSON_BYTES}")
    try:
        value = json.loads(raw)
    except (ValueError, RecursionError) as exc:
        raise StoreError(os.fspath(path), where, f"not JSON: {str(exc)[:200]}") from None
    if not isinstance(value, dict):
        raise StoreError(os.fspath(path), where, f"must be a JSON object; got {type(value).__name__}")
    if _depth(value, MAX_JSON_DEPTH) > MAX_JSON_DEPTH:
        raise StoreError(os.fspath(path), where, f"nested deeper than {MAX_JSON_DEPTH}")
    return value
