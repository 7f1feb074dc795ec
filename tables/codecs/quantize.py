"""Quantized codecs: log-encoded uint16, float16, and float64 mantissa rounding.

Each stores per-channel scalars plus an integer or float array (through shuffle + gzip) and
claims a pointwise bound at every valid node, ``|f̂ - f| <= rel·f + abs`` (f >= 0, 1/sr),
returned by :meth:`QuantizedTable.error_bound` and verified by the tests.  The bound is that
of the decoded table in the precision asked for: float16 codes and mantissas of up to 23
bits are exact in float32, the log-u16 decode adds float32's rounding (2^-24) to ``rel``.  Linear
interpolation is a convex combination of node values, so the same bound holds for every
query between nodes.

``log-u16``
    ℓ = ln(f + ε_c), q = round((ℓ - ln ε_c)/s), s = (ln(max_c + ε_c) - ln ε_c)/65535 (or a
    coarser ``step``; codes then fit in uint8 when they can), with
    ε_c = ``eps``·m_c, m_c the median positive value of channel c (robust to a few huge
    grazing values in measured data; f = 0 maps to code 0 exactly).  |ℓ̂ - ℓ| <= s/2 gives
    |f̂ - f| <= (f + ε_c)(e^{s/2} - 1): rel = e^{s/2} - 1, abs = ε_c (e^{s/2} - 1).  The
    log mapping spends the 16 bits evenly over the dynamic range (Ward's LogLuv, 1998,
    uses the same idea for HDR pixels).
``float16``
    h = fp16(f / σ_c) with σ_c a power of two putting max_c at or below 2^15 (no overflow;
    exact scaling).  IEEE 754 binary16 rounding: rel = 2^-11 in the normal range, and
    abs = 2^-25·σ_c (half the subnormal spacing) below it.
``mantissa``
    float64 with the significand rounded to ``bits`` explicit bits (round half up on the bit
    pattern; a carry moves to the next binade correctly): rel = 2^-(bits+1), abs = 0.  The
    zeroed low bytes cost almost nothing after shuffle + gzip.
"""

from __future__ import annotations

import math
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from tables.codecs.base import (
    GZIP_LEVEL, EncodedTable, channel_scale, dense_values, read_array, read_mask, table_like, write_array, write_mask,
)
from tables.codecs.errors import CodecError
from tables.precision import DEFAULT_DTYPE, round_bound
from tables.table import Table

U16_MAX = 65535
#: Slack on the claimed bounds for float64 rounding in the encoder/decoder arithmetic.
ROUNDING_SLACK = 1e-12


def channel_max(values: NDArray, mask: NDArray) -> NDArray[np.float64]:
    """Largest valid value per channel, floored at the smallest normal float64: (C,)."""
    valid = values[mask] if values.ndim > 1 else values
    top = valid.max(axis=0) if valid.size else np.zeros(values.shape[-1])
    return np.maximum(top, np.finfo(np.float64).tiny)


def round_mantissa(x: NDArray[np.float64], bits: int) -> NDArray[np.float64]:
    """Round float64 significands to ``bits`` explicit bits (0-52), to nearest (ties up)."""
    if bits >= 52:
        return x.copy()
    drop = 52 - bits
    raw = np.ascontiguousarray(x, dtype=np.float64).view(np.uint64)
    rounded = (raw + np.uint64(1 << (drop - 1))) & ~np.uint64((1 << drop) - 1)
    return rounded.view(np.float64)


class QuantizedTable(EncodedTable):
    """A table stored as quantized codes plus per-channel scalars (see module docstring)."""

    codec = "quantized"

    def _write(self, group: h5py.Group) -> None:
        write_array(group, "codes", self._codes, GZIP_LEVEL)
        write_array(group, "scalars", self._scalars, GZIP_LEVEL)
        write_mask(group, self._mask)

    def _read(self, group: h5py.Group) -> None:
        self._codes = read_array(group, "codes")
        self._scalars = np.asarray(read_array(group, "scalars"), dtype=np.float64)
        self._mask = read_mask(group)

    @property
    def mode(self) -> str:
        return str(self.params["mode"])

    def decode(self, dtype: Any = DEFAULT_DTYPE) -> Table:
        values = DECODERS[self.mode](self._codes, self._scalars)
        values[~self._mask] = 0.0
        return table_like(self.param, values, self._mask.copy(), self.method, f"quantized-{self.mode}", dtype)

    def error_bound(self, dtype: Any = DEFAULT_DTYPE) -> tuple[float, float]:
        """(rel, abs): |decoded - original| <= rel·original + abs at every valid node of
        the table :meth:`decode` gives in ``dtype`` (the one :meth:`eval` interpolates).

        ``abs`` is the largest over channels (1/sr).
        """
        s = self._scalars
        if self.mode == "log-u16":
            grow = math.expm1(0.5 * float(np.max(s[1])))
            rel, abs_ = grow + ROUNDING_SLACK, float(np.max(s[0])) * grow
        elif self.mode == "float16":
            return 2.0 ** -11 + ROUNDING_SLACK, float(np.max(s[0])) * 2.0 ** -25  # exact in float32
        else:
            bits = int(self.params["bits"])
            rel, abs_ = 2.0 ** -(bits + 1) + ROUNDING_SLACK, 0.0
            if bits <= 23:
                return rel, abs_  # exact in float32
        u = round_bound(dtype)  # |round(g) - g| <= u·g <= u·((1 + rel)·f + abs)
        return rel + u * (1.0 + rel), abs_ * (1.0 + u)


def _encode_log(values: NDArray, cmax: NDArray, scale: NDArray, eps: float,
                step: float | None) -> tuple[NDArray, NDArray]:
    e = np.minimum(eps * scale, cmax)
    lo = np.log(e)
    full = (np.log(cmax + e) - lo) / U16_MAX  # the finest step that covers the range in 16 bits
    if step is None:
        steps = full
    elif not step > 0.0 or np.any(full > step):
        raise CodecError(f"step must be > 0 and >= {float(full.max()):.3g} nats for 16-bit codes; got {step!r}")
    else:
        steps = np.full_like(full, float(step))
    codes = np.clip(np.rint((np.log(np.maximum(values, 0.0) + e) - lo) / steps), 0, U16_MAX)
    dtype = np.uint8 if codes.max() <= 255 else np.uint16  # one byte plane fewer when it fits
    return codes.astype(dtype), np.stack([e, steps])


def _decode_log(codes: NDArray, scalars: NDArray) -> NDArray[np.float64]:
    e, step = scalars
    return np.maximum(np.exp(np.log(e) + codes.astype(np.float64) * step) - e, 0.0)


def _encode_f16(values: NDArray, cmax: NDArray) -> tuple[NDArray, NDArray]:
    sigma = np.exp2(np.ceil(np.log2(cmax / 2.0 ** 15)))
    return (np.maximum(values, 0.0) / sigma).astype(np.float16), sigma[None, :]


def _decode_f16(codes: NDArray, scalars: NDArray) -> NDArray[np.float64]:
    return codes.astype(np.float64) * scalars[0]


DECODERS = {"log-u16": _decode_log, "float16": _decode_f16,
            "mantissa": lambda codes, scalars: np.asarray(codes, dtype=np.float64).copy()}


def encode_quantized(table: Table, mode: str = "log-u16", eps: float = 1e-6, bits: int = 10,
                     step: float | None = None) -> QuantizedTable:
    """Quantize ``table``.

    Parameters
    ----------
    table : Table
    mode : {"log-u16", "float16", "mantissa"}
    eps : float
        ``log-u16`` offset relative to the channel's median positive value, in (0, 1): sets
        the floor below which values are resolved only absolutely (default 1e-6).
    bits : int
        ``mantissa``: explicit significand bits kept, 0-52 (default 10, rel. error 2^-11).
    step : float, optional
        ``log-u16``: the code step in nats (default: the range over 65535).  A coarse step
        such as 1/16 (rel. error <= 3.2 %) leaves few distinct codes, which deflate packs
        tightly: this is the codec's compact setting.
    """
    values, mask = dense_values(table)
    values = np.where(mask[..., None], values, 0.0)
    cmax = channel_max(values, mask)
    if mode == "log-u16":
        if not 0.0 < eps < 1.0:
            raise CodecError(f"eps must lie in (0, 1); got {eps!r}")
        codes, scalars = _encode_log(values, cmax, channel_scale(values, mask), eps, step)
        params = {"mode": mode, "eps": float(eps), "step": None if step is None else float(step)}
    elif mode == "float16":
        codes, scalars = _encode_f16(values, cmax)
        params = {"mode": mode}
    elif mode == "mantissa":
        if not (isinstance(bits, (int, np.integer)) and 0 <= bits <= 52):
            raise CodecError(f"bits must be an integer in [0, 52]; got {bits!r}")
        codes, scalars = round_mantissa(values, int(bits)), np.zeros((1, values.shape[-1]))
        params = {"mode": mode, "bits": int(bits)}
    else:
        raise CodecError(f"unknown quantization mode {mode!r}; allowed {sorted(DECODERS)}")
    enc = QuantizedTable(table.param, table.channels, table.method, params)
    enc._codes, enc._scalars, enc._mask = codes, scalars, mask
    return enc
