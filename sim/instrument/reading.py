"""Result records of the instrument: one :class:`Reading`, or a :class:`Readings` batch."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim.instrument.readout import flag_names


@dataclass(frozen=True)
class Reading:
    """One detector reading.

    Attributes
    ----------
    value : ndarray, shape (C',)
        BRDF estimate f_r (1/sr) per measured channel, monitor-corrected when the source's
        ``monitor_correction`` is on (the instrument's nominal radiometry; apply a
        :class:`~sim.instrument.calibration.Calibration` for absolute values).
    uncertainty : ndarray, shape (C',)
        Standard uncertainty of ``value`` from the noise model (1/sr).
    raw_value : ndarray, shape (C',)
        f_r estimate without the monitor correction (1/sr).
    signal : ndarray, shape (C',)
        Dark-subtracted detector current (A).
    monitor : ndarray, shape (C',)
        Monitor photodiode current during the integration (A).
    channels : tuple of int
        Which source channels the entries belong to.
    pose : ndarray, shape (4,)
        Actual (θi, φi, θo, φo) of the stages during the reading (rad).
    encoder_pose : ndarray, shape (4,)
        What the encoders reported (rad).
    gain_range : ndarray of int, shape (C',)
        Current range used (0 = least sensitive, full scale ``full_scale_max``).
    flags : frozenset of str
        Any of "saturated", "blind", "unstable", "unresolved", "dark".
    timestamp : float
        Instrument time at the start of the integration (s).
    integration_time : float
        (s).
    points : int
        BRDF evaluations the cone cubature used (0 for delta models).
    """

    value: NDArray[np.float64]
    uncertainty: NDArray[np.float64]
    raw_value: NDArray[np.float64]
    signal: NDArray[np.float64]
    monitor: NDArray[np.float64]
    channels: tuple[int, ...]
    pose: NDArray[np.float64]
    encoder_pose: NDArray[np.float64]
    gain_range: NDArray[np.int64]
    flags: frozenset[str]
    timestamp: float
    integration_time: float
    points: int

    @property
    def saturated(self) -> bool:
        return "saturated" in self.flags

    @property
    def blind(self) -> bool:
        return "blind" in self.flags

    @property
    def unstable(self) -> bool:
        return "unstable" in self.flags


@dataclass(frozen=True)
class Readings:
    """A batch of N readings (all channels), as arrays; see :class:`Reading` for the fields.

    Shapes: ``value``, ``uncertainty``, ``raw_value``, ``signal``, ``monitor``,
    ``gain_range`` (N, C); ``pose``, ``encoder_pose`` (N, 4); ``flag_bits``, ``timestamp``,
    ``points`` (N,).  Flag bits are those of :data:`sim.instrument.readout.FLAG_NAMES`.
    """

    value: NDArray[np.float64]
    uncertainty: NDArray[np.float64]
    raw_value: NDArray[np.float64]
    signal: NDArray[np.float64]
    monitor: NDArray[np.float64]
    pose: NDArray[np.float64]
    encoder_pose: NDArray[np.float64]
    gain_range: NDArray[np.int64]
    flag_bits: NDArray[np.int64]
    timestamp: NDArray[np.float64]
    points: NDArray[np.int64]
    integration_time: float

    def __len__(self) -> int:
        return int(self.value.shape[0])

    def reading(self, k: int, channels: tuple[int, ...] | None = None) -> Reading:
        """Reading ``k`` as a :class:`Reading` (optionally only some channels)."""
        sel = list(channels) if channels is not None else list(range(self.value.shape[1]))
        return Reading(
            value=self.value[k, sel].copy(), uncertainty=self.uncertainty[k, sel].copy(),
            raw_value=self.raw_value[k, sel].copy(), signal=self.signal[k, sel].copy(),
            monitor=self.monitor[k, sel].copy(), channels=tuple(sel), pose=self.pose[k].copy(),
            encoder_pose=self.encoder_pose[k].copy(), gain_range=self.gain_range[k, sel].copy(),
            flags=flag_names(int(self.flag_bits[k])), timestamp=float(self.timestamp[k]),
            integration_time=self.integration_time, points=int(self.points[k]),
        )
