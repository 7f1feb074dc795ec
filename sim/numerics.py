"""Numba building blocks shared by the BRDF kernels.

All kernels in :mod:`sim` are compiled with :data:`JIT` (``cache=True`` so compiled code is
reused across runs, ``error_model="numpy"`` so division does not raise and loops can be
vectorized).  Scalar helpers are inlined into the kernels that call them.
"""

from __future__ import annotations

import math
import os
import types as types_module
from contextlib import contextmanager
from typing import Callable, Iterator

# numba's OpenMP workers spin after every parallel region by default, which on a shared
# 2-core machine steals the CPU from the next (often serial) step: measured, the test suite
# took 96 s wall with spinning and 40 s with passive waiting.  Big kernels lose nothing (a
# wake-up costs microseconds).  A user's own setting wins; libgomp reads it when numba
# first loads its OpenMP pool, after this import.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


#: The four packages whose sources key the compiled-kernel cache.
PACKAGES = ("sim", "tables", "drivers", "gonio")
_HASHES: dict[str, str] = {}


def source_hash(root: str | None = None) -> str:
    """SHA-256 (hex) of every ``.py`` file of :data:`PACKAGES` under ``root`` (default: this
    checkout), names included: it changes with any edit or upgrade of the sources."""
    import hashlib

    root = root or os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if root not in _HASHES:
        digest = hashlib.sha256()
        for package in PACKAGES:
            for folder, dirs, files in sorted(os.walk(os.path.join(root, package))):
                dirs.sort()
                for name in sorted(f for f in files if f.endswith(".py")):
                    path = os.path.join(folder, name)
                    digest.update(os.path.relpath(path, root).encode())
                    with open(path, "rb") as fh:
                        digest.update(fh.read())
        _HASHES[root] = digest.hexdigest()
    return _HASHES[root]


def _source_cache_dir() -> str:
    """numba's cache folder for this exact source tree: ``~/.cache/gonio-numba/<hash>``.

    numba keys a cached kernel on its own file's time stamp only, so a kernel that inlines
    a helper from another module (every BRDF kernel inlines :func:`pow_cos` and friends)
    kept its stale machine code after the helper changed, and returned the old values.
    Keying the folder on :func:`source_hash` makes any edit or upgrade start from a fresh
    cache.  A user's own ``NUMBA_CACHE_DIR`` wins (one this module set for a parent
    process running another checkout does not: ``GONIO_NUMBA_CACHE_AUTO`` marks those).
    """
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "gonio-numba", source_hash()[:16])


def _prune(folder: str, days: float = 14.0) -> None:
    """Remove sibling cache folders of ``folder`` untouched for ``days`` (older source trees)."""
    import shutil
    import time

    parent = os.path.dirname(folder)
    for name in os.listdir(parent):
        other = os.path.join(parent, name)
        try:
            if other != folder and time.time() - os.stat(other).st_mtime > days * 86400:
                shutil.rmtree(other, ignore_errors=True)
        except OSError:
            pass


if "NUMBA_CACHE_DIR" not in os.environ or os.environ.get("GONIO_NUMBA_CACHE_AUTO") == os.environ["NUMBA_CACHE_DIR"]:
    try:
        _cache = _source_cache_dir()
        fresh = not os.path.isdir(_cache)
        os.makedirs(_cache, exist_ok=True)
        os.environ["NUMBA_CACHE_DIR"] = os.environ["GONIO_NUMBA_CACHE_AUTO"] = _cache
        if fresh:
            _prune(_cache)
    except OSError:  # no writable home: numba's own __pycache__ placement
        pass

import numba  # noqa: E402

if os.environ.get("NUMBA_CACHE_DIR", "") != numba.config.CACHE_DIR:  # numba was imported before us
    numba.config.reload_config()
import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

#: Options for every compiled kernel of the project (see the developers' brief).
JIT = dict(cache=True, error_model="numpy", nogil=True)

njit = numba.njit


def variant(func: Callable, name: str, **names: object) -> Callable:
    """A copy of ``func`` under the name ``name``, whose globals add ``names``.

    Use it to compile several variants of one kernel source, each cached by numba in its
    own file (numba's cache files are named by qualified name and first line).  The callee
    kernels a variant needs are passed as globals, never as closure cells: numba's cache
    key pickles closure cells, and a compiled dispatcher pickles differently in every
    process, so a closure over one misses the cache on every run and adds an entry to it.
    """
    copy = types_module.FunctionType(func.__code__, {**func.__globals__, **names}, name, func.__defaults__)
    copy.__qualname__ = name
    copy.__module__ = func.__module__
    copy.__doc__ = func.__doc__
    return copy

#: Directions may be off unit length by at most this much (float32 input within it is fine).
UNIT_TOLERANCE = 1e-5
prange = numba.prange


#: Below this many rows a parallel kernel runs on the calling thread only: waking the
#: thread pool costs more than the work (measured: 49 µs vs 1.4 ms per single-pair eval on a
#: loaded 2-core machine).
SERIAL_BELOW_ROWS = 4096


@contextmanager
def threads_for(rows: int) -> Iterator[None]:
    """Run the enclosed ``prange`` kernels on one thread when ``rows`` is small."""
    current = numba.get_num_threads()
    if rows >= SERIAL_BELOW_ROWS or current == 1:
        yield
        return
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(current)


@njit(inline="always", **JIT)
def pow_cos(one_minus_c: float, exponent: float) -> float:
    """``c**exponent`` for ``c = 1 - one_minus_c`` in [0, 1], stable for huge exponents.

    Evaluated as ``exp(exponent * log1p(-one_minus_c))`` so that exponents up to 1e7 and
    cosines within 1e-16 of 1 keep full precision; the caller computes ``one_minus_c``
    without cancellation (e.g. ``|a - b|^2 / 2`` for the cosine between unit vectors).
    Returns 0 when ``c <= 0`` for every exponent, 0 included: the lobe is max(0, c)^n,
    whose limit as n -> 0+ is the half-space c > 0, so the lobe is continuous in n at 0
    (0^0 would otherwise switch the other half-space on).  Returns 1 for ``exponent == 0``
    and ``c > 0``.
    """
    if one_minus_c >= 1.0:
        return 0.0
    if exponent == 0.0:
        return 1.0
    if one_minus_c <= 0.0:
        return 1.0
    return math.exp(exponent * math.log1p(-one_minus_c))


@njit(inline="always", **JIT)
def load_pair(wi: np.ndarray, wo: np.ndarray, r: int, out: np.ndarray) -> tuple:
    """Row r of (wi, wo) as (up, ix, iy, iz, ox, oy, oz); zeroes ``out[r]`` when not ``up``.

    ``up`` is False when either direction is at or below the horizon, where every BRDF of
    this project is 0 (DESIGN conventions).
    """
    ix, iy, iz = wi[r, 0], wi[r, 1], wi[r, 2]
    ox, oy, oz = wo[r, 0], wo[r, 1], wo[r, 2]
    up = iz > 0.0 and oz > 0.0
    if not up:
        for c in range(out.shape[1]):
            out[r, c] = 0.0
    return up, ix, iy, iz, ox, oy, oz


@njit(inline="always", **JIT)
def half_and_cos(ix: float, iy: float, iz: float, ox: float, oy: float, oz: float) -> tuple[float, float, float, float]:
    """Unit half vector (hx, hy, hz) of wi, wo and cos θd = wi·h.

    cos θd is written symmetrically, (wi·h + wo·h)/2, so kernels built on it are bit-exactly
    reciprocal; it equals wi·h in exact arithmetic.  For wi = -wo the half vector is 0
    (not NaN); callers evaluate only directions above the horizon, where that cannot occur.
    """
    hx, hy, hz = ix + ox, iy + oy, iz + oz
    inv = 1.0 / math.sqrt(max(hx * hx + hy * hy + hz * hz, 1e-300))
    hx *= inv
    hy *= inv
    hz *= inv
    c = min(0.5 * ((ix * hx + iy * hy + iz * hz) + (ox * hx + oy * hy + oz * hz)), 1.0)
    return hx, hy, hz, c


@njit(parallel=True, **JIT)
def first_invalid_direction(w: np.ndarray, tolerance: float) -> int:
    """Index of the first row of ``w`` (shape (M, 3)) that is non-finite or off unit length.

    A row is invalid when any component is NaN/Inf or when ``| |w|^2 - 1 | > 2 tolerance``
    (i.e. the length is off by more than about ``tolerance``).  Returns -1 when all rows are
    valid.  Threads scan blocks of rows; each block stops at its first bad row.
    """
    limit = 2.0 * tolerance
    rows = w.shape[0]
    block = 8192
    blocks = (rows + block - 1) // block
    first = np.full(blocks, -1, dtype=np.int64)
    for b in prange(blocks):
        for i in range(b * block, min((b + 1) * block, rows)):
            x = w[i, 0]
            y = w[i, 1]
            z = w[i, 2]
            n2 = x * x + y * y + z * z
            if not (abs(n2 - 1.0) <= limit):  # also catches NaN and Inf
                first[b] = i
                break
    for b in range(blocks):
        if first[b] >= 0:
            return first[b]
    return -1


@intrinsic
def prefetch(typingctx, address):
    """``prefetch(address)``: hint the CPU to load the cache line at a byte address.

    Emits LLVM's ``llvm.prefetch`` with read access and locality 2 (into L2 and the outer
    caches; ``prefetcht1`` on x86).  Measured on the 4-D table blend: 60 ns a query, against
    100 ns with locality 3 (into L1), as L2 keeps more misses in flight.  A hint only, it
    never faults, so the address may lie past an array.  Take it from
    ``array.ctypes.data + itemsize * i``: an integer, not the array, so that the hot loop
    holds no reference to count (passing arrays to inlined helpers cost two NRT calls a row).
    For loads whose addresses are known some iterations ahead but scattered over memory too
    large for the caches, where the hardware prefetchers, which follow strides, do not help.
    """
    if not isinstance(address, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        i8p = ir.IntType(8).as_pointer()
        pointer = builder.inttoptr(args[0], i8p)
        i32 = ir.IntType(32)
        hint = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]), "llvm.prefetch.p0")
        builder.call(hint, [pointer, i32(0), i32(2), i32(1)])
        return context.get_dummy_value()

    return types.void(address), codegen
