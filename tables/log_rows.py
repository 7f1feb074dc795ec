"""The row format of a campaign's measurement log (``docs/file-format.md``).

:func:`reading_dtype` is the row type, :func:`new_batch` a batch to append, and
:func:`verified_prefix` the leading rows a reader may trust after a crash: ``seq`` equal
to the row index and every batch complete.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tables.errors import StoreError

LOG = "/log/readings"
#: Reading flags (bit values of the ``flags`` field).
FLAG_SATURATED, FLAG_BLIND, FLAG_DARK, FLAG_CALIBRATION, FLAG_RETRIED = 1, 2, 4, 8, 16
POSE = ("theta_i", "phi_i", "theta_o", "phi_o")
#: Most channels a log may hold (a bound on what a file can make a reader allocate).
MAX_CHANNELS = 4096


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
