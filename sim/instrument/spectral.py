"""Per-channel radiometric figures and the Spectralon reference reflectance.

The source has one channel per sample channel (an RGB filter wheel for C = 3, spectral
bands otherwise).  Channel wavelengths come from the source config, else from the sample's
``wavelengths_nm``, else the CIE 1931 RGB primaries (700, 546.1, 435.8 nm) for three
channels and 550 nm for one; they select the reference reflectance used for calibration.
"""

from __future__ import annotations

import math
from functools import lru_cache
from importlib import resources

import numpy as np
from numpy.typing import NDArray

from sim.errors import ParameterError
from sim.instrument.config import InstrumentConfig

#: Wavelengths (nm) of three RGB channels: the CIE 1931 RGB primaries.
RGB_NM = (700.0, 546.1, 435.8)


def _per_channel(name: str, values: tuple[float, ...], channels: int) -> NDArray[np.float64]:
    if len(values) not in (1, channels):
        raise ParameterError(f"{name} has {len(values)} entries; the sample has {channels} channels (give 1 or {channels})")
    return np.ascontiguousarray(np.broadcast_to(np.asarray(values, dtype=np.float64), (channels,)))


def channel_wavelengths(config: InstrumentConfig, channels: int, sample_nm: tuple[float, ...] | None) -> NDArray:
    """Centre wavelength (nm) of each channel, shape (C,)."""
    chosen = config.source.wavelengths_nm or sample_nm
    if chosen is None:
        chosen = RGB_NM if channels == 3 else (550.0,) * channels if channels == 1 else None
    if chosen is None:
        chosen = tuple(np.linspace(400.0, 700.0, channels))
    return _per_channel("wavelengths_nm", tuple(chosen), channels)


def channel_figures(config: InstrumentConfig, channels: int, sample_nm: tuple[float, ...] | None) -> dict[str, NDArray]:
    """Beam flux Φ = E π r_b² (W), datasheet and true responsivity (A/W) and nominal monitor
    current (A), each shape (C,), plus the wavelengths."""
    src, det = config.source, config.detector
    irradiance = _per_channel("SourceConfig.irradiance", src.irradiance, channels)
    responsivity = _per_channel("DetectorConfig.responsivity", det.responsivity, channels)
    return {
        "flux": irradiance * math.pi * src.beam_radius ** 2,
        "responsivity": responsivity,
        "responsivity_true": responsivity * (1.0 + det.responsivity_error),
        "monitor": irradiance * src.monitor_gain,
        "wavelengths_nm": channel_wavelengths(config, channels, sample_nm),
    }


@lru_cache(maxsize=1)
def _spectralon_table() -> tuple[NDArray, NDArray]:
    text = resources.files("sim").joinpath("data/spectralon_diffuse_reflectance.txt").read_text()
    rows = [line.split(",") for line in text.splitlines() if line.strip() and not line.startswith("#")]
    table = np.array(rows, dtype=np.float64)
    return table[:, 0], table[:, 1]


def spectralon_reflectance(wavelengths_nm: NDArray) -> NDArray[np.float64]:
    """Diffuse reflectance of the Spectralon panel at the given wavelengths (linear interpolation).

    Data: RIT GRIT lab Spectralon panel model (``sim/data/SOURCES.md``), 350-2500 nm.
    """
    wl, refl = _spectralon_table()
    w = np.asarray(wavelengths_nm, dtype=np.float64)
    if np.any((w < wl[0]) | (w > wl[-1])):
        raise ParameterError(f"wavelengths {w.tolist()} nm are outside the reference table [{wl[0]:g}, {wl[-1]:g}] nm")
    return np.interp(w, wl, refl)
