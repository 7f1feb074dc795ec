"""What the instrument hands back: a :class:`Measurement` per pose, built from driver readings.

A driver reading (:class:`drivers.Reading`) is the detector's raw answer; :func:`measurement`
attaches the commanded pose and the recovery flag, and :func:`joined` merges the
single-channel readings of a sequential (filter-wheel) acquisition into one.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from gonio.poses import Pose


@dataclass(frozen=True)
class Measurement:
    """One reading of all channels at one pose.

    Attributes
    ----------
    pose : Pose
        The commanded pose (rad).
    actual : tuple of float
        The pose the instrument reports for the reading (rad).
    value, uncertainty : ndarray, shape (C,)
        f_r (1/sr, uncalibrated) and its one-sigma uncertainty.
    gain_range : int
        Detector range of the first channel.
    flags : tuple of str
        Reading flags (``OVER``, ``BLIND``, ``UNSTABLE``, ``UNRESOLVED``, ``DARK``).
    time : float
        Instrument time at the start of the integration (s).
    retried : bool
        The facade had to recover from a fault to take it.
    """

    pose: Pose
    actual: tuple[float, ...]
    value: NDArray[np.float64]
    uncertainty: NDArray[np.float64]
    gain_range: int
    flags: tuple[str, ...]
    time: float
    retried: bool = False


def measurement(pose: Pose, reading: object, retried: bool) -> Measurement:
    """The :class:`Measurement` of a driver ``reading`` taken at the commanded ``pose``."""
    return Measurement(
        pose=pose, actual=tuple(reading.pose), value=np.asarray(reading.value, dtype=np.float64),
        uncertainty=np.asarray(reading.uncertainty, dtype=np.float64), gain_range=int(reading.gain_range[0]),
        flags=tuple(reading.flags), time=float(reading.time), retried=retried,
    )


def joined(parts: list, first: object) -> object:
    """One all-channel reading from single-channel readings (in channel order); the pose and
    time are those of the first one taken."""
    fields = dict(value=tuple(p.value[0] for p in parts), uncertainty=tuple(p.uncertainty[0] for p in parts),
                  gain_range=tuple(p.gain_range[0] for p in parts),
                  flags=tuple(sorted({f for p in parts for f in p.flags})))
    if hasattr(first, "_replace"):  # drivers.Reading is a NamedTuple
        return first._replace(**fields)
    return replace(first, **fields)


__all__ = ["Measurement", "measurement", "joined"]
