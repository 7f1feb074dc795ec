"""Storage precision of table values: float32 for tables we build, the file's for tables read.

A measured BRDF carries nowhere near the 16 digits of float64 (detector noise is 1e-3 to
1e-2 relative), so the tables this project builds, by gridding readings
(:func:`tables.gridding.grid`), from a model (:meth:`tables.Table.from_brdf`) or by
decoding a codec, store **float32** by default: half the memory, half the bytes a query
pulls from RAM.  ``dtype=np.float64`` asks for full precision.  A table read from a file
(MERL ``.binary``, an HDF5 store) keeps the file's precision, so it round-trips exactly.

Queries (``eval``, ``lookup``) compute in float64 and return float64 whatever the storage.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tables.errors import PrecisionError

#: The precisions a table may store.
VALUE_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))
#: Precision of the tables this project builds (gridding, from a model, codec decodes).
DEFAULT_DTYPE = np.dtype(np.float32)


def value_dtype(dtype: Any) -> np.dtype:
    """The storage dtype ``dtype`` names, validated.

    Parameters
    ----------
    dtype : dtype-like
        ``np.float32``, ``np.float64``, ``"float32"``, ``"f8"``, ... (None is not a dtype here).

    Returns
    -------
    numpy.dtype
        float32 or float64 (native byte order).

    Raises
    ------
    PrecisionError
        Anything else (float16, integers, complex, an unknown name), naming the value.
    """
    try:
        dt = np.dtype(dtype).newbyteorder("=") if dtype is not None else None
    except TypeError:
        dt = None
    if dt is None or not any(dt == ok for ok in VALUE_DTYPES):  # (np.dtype == None is True)
        raise PrecisionError(f"table values must be stored as float32 or float64; got dtype={dtype!r}")
    return dt


def kept_dtype(dtype: Any) -> np.dtype:
    """The precision a table keeps for data of ``dtype`` (a file's, an array's): float32 or
    float64 in native byte order for float32/float64 data in either order, float64 for
    anything else (integers and float16 are exact in float64)."""
    dt = np.dtype(dtype)
    if dt.kind == "f" and dt.itemsize in (4, 8):
        return dt.newbyteorder("=")
    return np.dtype(np.float64)


def round_bound(dtype: Any) -> float:
    """Largest relative change of a float64 value rounded to ``dtype`` (its unit roundoff):
    2^-24 for float32, 0 for float64 (already float64, no rounding)."""
    dt = value_dtype(dtype)
    return 0.0 if dt == np.float64 else float(np.finfo(dt).eps) / 2.0
