"""Absolute calibration against a near-Lambertian Spectralon reference standard.

The reference's BRDF is ρ(λ)/π with ρ the panel's diffuse reflectance at each channel's
wavelength (:func:`sim.instrument.spectral.spectralon_reflectance`).  Measuring it at a few
standard geometries (the 0°/45° geometry of ASTM E1767 and its neighbours) with the
instrument's nominal radiometry gives, per channel, the factor k = (ρ/π) / mean(value) that
turns readings into absolute f_r: the relative method of BRDF calibration (Nicodemus et
al., NBS Monograph 160, 1977, Sec. 5; Early et al., NIST Technical Note 1413, 1995, Sec. 3).
The factor absorbs the unknown responsivity error; errors that depend on the pose (sample
tilt, overfill at grazing) remain, as they would on a real instrument.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.brdf import Lambertian
from sim.instrument.config import DEG

#: (θi, φi, θo, φo) of the default calibration poses: 0°/45° and 45°/0°, and 10°/30°.
CALIBRATION_POSES = np.array([
    [0.0, 0.0, 45.0 * DEG, 180.0 * DEG],
    [45.0 * DEG, 0.0, 0.0, 180.0 * DEG],
    [10.0 * DEG, 0.0, 30.0 * DEG, 180.0 * DEG],
])


def spectralon_reference(wavelengths_nm: ArrayLike) -> Lambertian:
    """The reference panel as a Lambertian BRDF with the Spectralon reflectance per channel."""
    from sim.instrument.spectral import spectralon_reflectance

    return Lambertian(spectralon_reflectance(np.asarray(wavelengths_nm, dtype=np.float64)))


@dataclass(frozen=True)
class Calibration:
    """Per-channel factors from a reference measurement.

    Attributes
    ----------
    factor : ndarray, shape (C,)
        Multiply instrument values by this to get absolute f_r.
    uncertainty : ndarray, shape (C,)
        Standard uncertainty of the factor (from the reading uncertainties).
    reference : ndarray, shape (C,)
        The reference's f_r = ρ/π (1/sr).
    """

    factor: NDArray[np.float64]
    uncertainty: NDArray[np.float64]
    reference: NDArray[np.float64]

    def apply(self, values: ArrayLike) -> NDArray[np.float64]:
        """Calibrated f_r of instrument values ``(..., C)``."""
        return np.asarray(values, dtype=np.float64) * self.factor


def calibrate(instrument, poses: ArrayLike | None = None, repeats: int = 4) -> Calibration:
    """Measure the Spectralon reference on ``instrument`` and return the calibration.

    The instrument's sample is exchanged for the reference and put back afterwards; the
    measurement advances the instrument clock like any batch.  The instrument must be
    homed with the lamp on and the shutter open.
    """
    poses = CALIBRATION_POSES if poses is None else np.asarray(poses, dtype=np.float64).reshape(-1, 4)
    wavelengths = instrument.channel_wavelengths
    reference = spectralon_reference(wavelengths)
    truth = reference.albedo / math.pi
    sample = instrument.sample
    instrument.sample = reference
    try:
        batch = instrument.measure_batch(np.repeat(poses, repeats, axis=0))
    finally:
        instrument.sample = sample
    u = np.asarray(batch.uncertainty, dtype=np.float64)
    noisy = np.all(u > 0.0, axis=0)  # per channel; otherwise the exact (u = 0) readings alone
    weights = np.where(noisy, 1.0 / np.where(u > 0.0, u, 1.0) ** 2, u == 0.0)
    mean = np.sum(weights * batch.value, axis=0) / np.sum(weights, axis=0)
    mean_u = np.where(noisy, 1.0 / np.sqrt(np.sum(weights, axis=0)), 0.0)
    factor = truth / mean
    return Calibration(factor=factor, uncertainty=factor * mean_u / mean, reference=truth)
