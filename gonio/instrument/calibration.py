"""Calibration against a reference standard: per-channel factors, absolute f_r = factor x value.

:func:`calibrate` measures the reference at a few poses through any ``measure_at`` (the
instrument's, with its fault recovery) and :func:`calibration_factor` turns the readings
into factors with their uncertainty.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gonio.instrument.readings import Measurement


@dataclass(frozen=True)
class CalibrationResult:
    """Per-channel factors from the reference standard (absolute f_r = factor x value).

    Attributes
    ----------
    factor, uncertainty : ndarray, shape (C,)
    reference : ndarray, shape (C,)
        The reference's known f_r (1/sr).
    readings : list of Measurement
        The readings of the reference.
    """

    factor: NDArray[np.float64]
    uncertainty: NDArray[np.float64]
    reference: NDArray[np.float64]
    readings: list[Measurement]


def calibration_factor(reference: ArrayLike, values: ArrayLike, sigmas: ArrayLike) -> tuple[NDArray, NDArray]:
    """Factor k = reference / (inverse-variance mean of the values), and its uncertainty.

    ``values`` and ``sigmas`` are ``(N, C)`` readings of the reference; ``reference`` ``(C,)``.
    Uncertainties are floored at 1e-9 of the largest value, so zero ones give equal weights.
    """
    v = np.atleast_2d(np.asarray(values, dtype=np.float64))
    floor = 1e-9 * np.max(np.abs(v), axis=0) + 1e-300  # a noise-free instrument reports σ = 0
    s = np.maximum(np.atleast_2d(sigmas), floor)
    w = 1.0 / s**2
    mean = np.sum(w * v, axis=0) / np.sum(w, axis=0)
    mean_u = 1.0 / np.sqrt(np.sum(w, axis=0))
    factor = np.asarray(reference, dtype=np.float64) / mean
    return factor, np.abs(factor) * mean_u / np.abs(mean)


def calibrate(measure_at: Callable[[Sequence[float]], Measurement], reference: ArrayLike, poses: ArrayLike,
              repeats: int = 2, exchange: Callable[[bool], None] | None = None) -> CalibrationResult:
    """Measure the reference standard with ``measure_at`` and return per-channel factors.

    Parameters
    ----------
    measure_at : callable
        ``measure_at(pose) -> Measurement`` (e.g. :meth:`Gonioreflectometer.measure_at`).
    reference : array_like, shape (C,) or scalar
        The reference's f_r (1/sr), e.g. ρ/π of a Spectralon panel.
    poses : array_like, shape (N, 4)
        Calibration poses (rad), e.g. 0°/45° geometries.
    repeats : int
        Readings per pose.
    exchange : callable, optional
        ``exchange(True)`` puts the reference in the beam, ``exchange(False)`` the sample
        back (a sample changer, or a prompt to the operator); None: the reference is
        already mounted.

    Returns
    -------
    CalibrationResult
    """
    rows = np.repeat(np.asarray(poses, dtype=np.float64).reshape(-1, 4), int(repeats), axis=0)
    if exchange is not None:
        exchange(True)
    try:
        readings = [measure_at(p) for p in rows]
    finally:
        if exchange is not None:
            exchange(False)
    values = np.array([m.value for m in readings])
    sigmas = np.array([m.uncertainty for m in readings])
    ref = np.broadcast_to(np.asarray(reference, dtype=np.float64), values.shape[1:])
    factor, unc = calibration_factor(ref, values, sigmas)
    return CalibrationResult(factor, unc, np.array(ref), readings)


__all__ = ["CalibrationResult", "calibration_factor", "calibrate"]
