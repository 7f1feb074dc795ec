"""The BRDF protocol and the machinery every model shares.

A model subclasses :class:`BRDF` and implements :meth:`BRDF._eval_rows`, which receives
C-contiguous float64 arrays ``wi``, ``wo`` of shape (M, 3) and writes f_r into ``out`` of
shape (M, C).  :meth:`BRDF.eval` validates the directions once, broadcasts the leading axes
and feeds the kernel in bounded chunks when the inputs do not share one shape, so the only
large allocation is the output itself.
"""

from __future__ import annotations

from typing import Callable, Iterator, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.errors import DirectionError, ParameterError
from sim.numerics import UNIT_TOLERANCE, first_invalid_direction, threads_for


#: Rows per chunk when inputs must be gathered through broadcasting, and of every
#: kernel's bounded scratch.
CHUNK_ROWS = 1 << 16


def row_chunks(rows: int, step: int = CHUNK_ROWS) -> Iterator[slice]:
    """Slices covering ``range(rows)`` in chunks of at most ``step`` rows, for bounded scratch.

    A buffer of ``min(rows, step)`` rows holds any chunk: use ``buffer[: s.stop - s.start]``.
    """
    for start in range(0, rows, step):
        yield slice(start, min(start + step, rows))


def as_directions(w: ArrayLike, name: str, check_rows: bool = True, dtype: type = np.float64) -> NDArray:
    """Validate a direction array and return it as ``dtype`` (float64) of shape ``(..., 3)``.

    ``check_rows=False`` checks only dtype and shape, for callers whose kernel tests every
    row itself (see :attr:`BRDF.checks_rows`).  ``dtype=np.float32`` serves the float32
    kernels.

    Raises
    ------
    DirectionError
        Wrong shape, a non-finite entry, or a length off 1 by more than
        :data:`UNIT_TOLERANCE`; the message names the argument and the first bad index.
    """
    arr = np.asarray(w)
    if arr.dtype.kind not in "fiu":
        raise DirectionError(f"{name} must be a real numeric array; got dtype {arr.dtype}")
    arr = arr.astype(dtype, copy=False)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise DirectionError(f"{name} must have shape (..., 3); got shape {arr.shape}")
    if not check_rows:
        return arr
    flat = np.ascontiguousarray(arr).reshape(-1, 3)
    with threads_for(flat.shape[0]):
        bad = first_invalid_direction(flat, UNIT_TOLERANCE)
    if bad >= 0:
        index = [int(i) for i in np.unravel_index(bad, arr.shape[:-1])] if arr.ndim > 1 else []
        v = flat[bad]
        raise DirectionError(
            f"{name}{index} = {v.tolist()} is not a finite unit vector "
            f"(length must be 1 within {UNIT_TOLERANCE:g}; got {float(np.sqrt(v @ v)):.9g})"
        )
    return arr


def _gather(w: NDArray, shape: tuple[int, ...], flat_index: NDArray) -> NDArray:
    """Rows of ``w`` (broadcast to ``shape + (3,)``) at flat indices of ``shape``, contiguous."""
    lead = w.shape[:-1]
    w_b = w.reshape((1,) * (len(shape) - len(lead)) + w.shape)
    multi = np.unravel_index(flat_index, shape) if shape else ()
    idx = tuple(m if s > 1 else 0 for m, s in zip(multi, w_b.shape[:-1]))
    rows = w_b[idx]  # a single row when every leading axis of w has length 1
    return np.ascontiguousarray(rows) if rows.ndim == 2 else np.tile(rows, (flat_index.size, 1))


def eval_pairs(
    kernel: Callable[[NDArray, NDArray, NDArray], None],
    wi: NDArray,
    wo: NDArray,
    channels: int,
    dtype: type = np.float64,
) -> NDArray:
    """Apply a row kernel to broadcast direction pairs.

    Parameters
    ----------
    kernel : callable
        ``kernel(wi_rows, wo_rows, out_rows)`` on (M, 3), (M, 3), (M, C) float64 arrays.
    wi, wo : ndarray, shape (..., 3)
        Validated directions.
    channels : int
        C, the size of the output's last axis.
    dtype : {np.float64, np.float32}
        The output's dtype.

    Returns
    -------
    ndarray, shape ``broadcast(wi.shape[:-1], wo.shape[:-1]) + (C,)``
    """
    try:
        shape = np.broadcast_shapes(wi.shape[:-1], wo.shape[:-1])
    except ValueError:
        raise DirectionError(
            f"wi and wo leading shapes {wi.shape[:-1]} and {wo.shape[:-1]} do not broadcast"
        ) from None
    out = np.empty(shape + (channels,), dtype=dtype)
    rows = out.reshape(-1, channels)
    with threads_for(rows.shape[0]):
        _feed(kernel, wi, wo, shape, rows)
    return out


def _feed(kernel: Callable[[NDArray, NDArray, NDArray], None], wi: NDArray, wo: NDArray,
          shape: tuple[int, ...], rows: NDArray) -> None:
    """Call ``kernel`` on contiguous rows: directly when shapes agree, else in gathered chunks."""
    if wi.shape == wo.shape:
        kernel(np.ascontiguousarray(wi).reshape(-1, 3), np.ascontiguousarray(wo).reshape(-1, 3), rows)
        return
    for part in row_chunks(rows.shape[0]):
        index = np.arange(part.start, part.stop)
        kernel(_gather(wi, shape, index), _gather(wo, shape, index), rows[part])


def output_dtype(dtype: object) -> type:
    """np.float64 or np.float32 for ``dtype``; a :class:`ParameterError` for anything else."""
    try:
        kind = np.dtype(dtype).type
    except TypeError:
        kind = None
    if kind not in (np.float64, np.float32):
        raise ParameterError(f"dtype must be float64 or float32; got {dtype!r}")
    return kind


def _in_float64_chunks(kernel: Callable[[NDArray, NDArray, NDArray], None]) -> Callable:
    """Wrap a float64 row kernel to fill a float32 output, through a bounded float64 chunk.

    Values beyond float32's range (only at extreme grazing angles of sharp lobes) saturate at
    its largest finite value, so the output stays finite.
    """
    largest = np.finfo(np.float32).max

    def run(wi: NDArray, wo: NDArray, out: NDArray) -> None:
        for rows in row_chunks(out.shape[0]):
            part = np.empty((rows.stop - rows.start, out.shape[1]))
            kernel(wi[rows], wo[rows], part)
            out[rows] = np.minimum(part, largest, out=part)

    return run


class BRDF:
    """Base class of every BRDF: ``eval(wi, wo)`` returns f_r in 1/sr without the cosine.

    Attributes
    ----------
    channels : int
        Number of output channels C (1, 3 for RGB, or one per wavelength).
    wavelengths_nm : tuple of float or None
        Wavelength each channel stands for, when known.
    is_delta : bool
        True for ideal specular models (their ``eval`` is 0 off the delta; the instrument's
        aperture model measures them).
    is_reciprocal : bool
        True when f(wi, wo) = f(wo, wi) holds for the model.
    is_isotropic : bool
        True when f is unchanged by turning both directions about the normal.  False unless
        the model guarantees it: tables fold only the symmetries a sample declares.
    conserves_energy : bool
        True when the directional albedo never exceeds 1 for valid parameters.
    checks_rows : bool
        True when :meth:`_eval_rows` tests every row for a finite unit vector itself and
        returns the number of bad rows; :meth:`eval` then reads the inputs once and runs
        the full check (for its error message) only when that number is not 0.
    has_float32_kernel : bool
        True when :meth:`_eval_rows` also takes float32 rows and output and computes in
        float32 (``eval(..., dtype=np.float32)``).
    """

    channels: int = 1
    wavelengths_nm: tuple[float, ...] | None = None
    is_delta: bool = False
    is_reciprocal: bool = True
    is_isotropic: bool = False
    conserves_energy: bool = True
    checks_rows: bool = False
    has_float32_kernel: bool = False

    def eval(self, wi: ArrayLike, wo: ArrayLike, dtype: type = np.float64) -> NDArray:
        """Evaluate f_r(wi, wo) in 1/sr.

        Parameters
        ----------
        wi, wo : array_like, shape (..., 3)
            Unit directions toward the light and toward the detector (local frame, z =
            normal).  Leading axes broadcast.
        dtype : {np.float64, np.float32}, optional
            Opt-in float32: models with :attr:`has_float32_kernel` then compute in float32
            (within 1e-5 relative of float64 on the same directions, and faster); the others
            compute in float64 and round the result (saturating at float32's largest value).

        Returns
        -------
        ndarray, shape ``broadcast(wi.shape[:-1], wo.shape[:-1]) + (channels,)``, ``dtype``
            Zero where either direction is at or below the horizon.  Never NaN or Inf.

        Raises
        ------
        DirectionError
            Bad shapes, non-finite entries, or directions off unit length by more than 1e-5.
        ParameterError
            ``dtype`` is neither float64 nor float32.
        """
        out_type = output_dtype(dtype)
        in_type = np.float32 if out_type == np.float32 and self.has_float32_kernel else np.float64
        wi_arr = as_directions(wi, "wi", not self.checks_rows, in_type)
        wo_arr = as_directions(wo, "wo", not self.checks_rows, in_type)
        bad = [0]

        def counted(wi_rows: NDArray, wo_rows: NDArray, out_rows: NDArray) -> None:
            bad[0] += self._eval_rows(wi_rows, wo_rows, out_rows) or 0

        kernel = counted if in_type == out_type else _in_float64_chunks(counted)
        out = eval_pairs(kernel, wi_arr, wo_arr, self.channels, out_type)
        if bad[0]:
            as_directions(wi, "wi")  # raises, naming the first bad row
            as_directions(wo, "wo")
            raise DirectionError(f"{bad[0]} rows of wi or wo are not finite unit vectors")
        return out

    def _eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        raise NotImplementedError

    def __call__(self, wi: ArrayLike, wo: ArrayLike) -> NDArray[np.float64]:
        return self.eval(wi, wo)


def channel_array(name: str, value: ArrayLike, lo: float = 0.0, hi: float = np.inf) -> NDArray[np.float64]:
    """Validate a per-channel parameter (scalar or sequence) into a 1-D float64 array.

    Raises
    ------
    ParameterError
        Non-numeric, non-finite, empty, multi-dimensional, or outside ``[lo, hi]``.
    """
    try:
        arr = np.atleast_1d(np.asarray(value, dtype=np.float64))
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number or a list of numbers; got {value!r}") from None
    if arr.ndim != 1 or arr.size == 0:
        raise ParameterError(f"{name} must be a number or a flat list of numbers; got shape {arr.shape}")
    bad = ~np.isfinite(arr) | (arr < lo) | (arr > hi)
    if np.any(bad):
        raise ParameterError(f"{name} must lie in [{lo:g}, {hi:g}]; got {arr.tolist()}")
    return arr.copy()


def scalar_param(name: str, value: object, lo: float, hi: float = np.inf, lo_open: bool = False) -> float:
    """Validate one scalar parameter in ``[lo, hi]`` (or ``(lo, hi]`` with ``lo_open``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ParameterError(f"{name} must be a number; got {value!r}")
    v = float(value)
    if not np.isfinite(v) or v > hi or v < lo or (lo_open and v == lo):
        bracket = "(" if lo_open else "["
        raise ParameterError(f"{name} must lie in {bracket}{lo:g}, {hi:g}]; got {v!r}")
    return v


def common_channels(named: Sequence[tuple[str, NDArray]]) -> int:
    """The channel count shared by several per-channel arrays (length 1 broadcasts).

    Raises
    ------
    ParameterError
        When two arrays have different lengths greater than 1.
    """
    sizes = {name: arr.shape[0] for name, arr in named}
    counts = {s for s in sizes.values() if s != 1}
    if len(counts) > 1:
        raise ParameterError(f"per-channel parameters disagree in length: {sizes}")
    return counts.pop() if counts else 1


def broadcast_channels(arr: NDArray, channels: int) -> NDArray[np.float64]:
    """Repeat a length-1 per-channel array to ``channels`` entries (contiguous copy)."""
    return np.array(np.broadcast_to(arr, (channels,)), dtype=np.float64)  # a copy, never a read-only view
