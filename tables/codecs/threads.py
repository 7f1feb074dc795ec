"""Run the codecs' linear algebra and small kernels on one thread.

The codecs make many calls that are either small (an optimizer's 6000 x 7 matrix-vector
products, numba kernels over a few thousand rows) or BLAS-3 on a machine whose two cores
are shared with other work.  Thread start-up and synchronisation then cost more than the
arithmetic: measured here, an 8100 x 540 SVD took 48 s threaded and 4.7 s on one thread
under a load average of 9.  :func:`single_threaded` pins numba and every loaded OpenBLAS
to one thread for the duration of a block and restores the previous counts.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Callable, Iterator

from tables.interpolate import set_threads


def _openblas_handles() -> list[tuple[Callable, Callable]]:
    """(get, set) thread-count functions of every OpenBLAS loaded in this process (Linux)."""
    import ctypes

    try:
        with open("/proc/self/maps") as fh:
            paths = sorted({line.split()[-1] for line in fh if "openblas" in line.rsplit("/", 1)[-1]})
    except OSError:
        return []
    handles = []
    for path in paths:
        lib = ctypes.CDLL(path)
        for suffix in ("64_", ""):
            for prefix in ("scipy_openblas", "openblas"):
                get, put = f"{prefix}_get_num_threads{suffix}", f"{prefix}_set_num_threads{suffix}"
                if hasattr(lib, get) and hasattr(lib, put):
                    handles.append((getattr(lib, get), getattr(lib, put)))
    return handles


@contextmanager
def single_threaded() -> Iterator[None]:
    """Run numba kernels and OpenBLAS on one thread (restored afterwards).

    The optimizer makes thousands of small calls (a few thousand rows, matrix-vector
    products with 7 columns) for which thread start-up and synchronisation cost more than
    the arithmetic, by 3-10x on a busy 2-core machine.
    """
    previous = set_threads(1)
    blas = _openblas_handles()
    counts = [get() for get, _ in blas]
    for _, put in blas:
        put(1)
    try:
        yield
    finally:
        for (_, put), n in zip(blas, counts):
            put(n)
        set_threads(previous)


