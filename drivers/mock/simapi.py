"""The firmware's view of :class:`sim.instrument.VirtualInstrument`, in one place.

Everything the mock firmware needs from the simulated instrument goes through these small
functions, so the firmware modules state *what* they do and this module states *how* the
instrument does it.  Instrument errors become protocol reason codes in
:func:`mapped_errors`.
"""

from __future__ import annotations

import contextlib
from typing import Any, Iterator

from sim.errors import SimError
from sim.instrument import errors as sim_errors

from drivers.mock.firmware import Reject

#: Instrument exception -> reason code (first match wins; SimError is a ValueError).
_REASONS = (
    (sim_errors.NotHomedError, "NOTHOMED"),
    (sim_errors.BusyError, "BUSY"),
    (sim_errors.DriverFaultError, "FAULT"),
    (sim_errors.LimitError, "BADDATA"),
    (sim_errors.UnreachablePoseError, "BADDATA"),
    (SimError, "BADDATA"),
)


@contextlib.contextmanager
def mapped_errors() -> Iterator[None]:
    """Turn instrument errors raised inside the block into :class:`Reject`."""
    try:
        yield
    except SimError as exc:
        for kind, reason in _REASONS:
            if isinstance(exc, kind):
                raise Reject(reason) from exc
        raise


# -- motion --------------------------------------------------------------------------------
#: Instrument warnings -> protocol flags ("not_homed" is reported per axis as ``WH``).
WARNING_FLAGS = {"stalled": "FS", "limit": "WL", "driver_fault": "FD"}
#: Protocol fault names -> instrument fault hooks.
FAULT_HOOKS = {"stall": "inject_stall", "limit": "inject_limit_hit"}


def positions(inst: Any) -> dict[str, float]:
    """Encoder positions per axis, radians."""
    return inst.positions()


def stage(inst: Any, axis: str) -> Any:
    """The :class:`~sim.instrument.config.StageConfig` of ``axis``."""
    return inst.config.stage(axis)


def busy(inst: Any) -> bool:
    """Whether any axis is moving or settling."""
    return inst.is_busy()


def fault_flags(inst: Any) -> set[str]:
    """Protocol flags of the instrument's stall, limit and driver-fault warnings."""
    return {WARNING_FLAGS[w] for w in inst.warnings() if w in WARNING_FLAGS}


def clear_faults(inst: Any) -> None:
    """Acknowledge the instrument's stall and limit events."""
    inst.clear_warnings()


def arm_fault(inst: Any, kind: str, targets: dict[str, float], fraction: float) -> None:
    """Make the next move of the first of ``targets`` stall or hit a limit switch."""
    getattr(inst, FAULT_HOOKS[kind])(sorted(targets)[0], fraction)


def reset_motion(inst: Any) -> None:
    """Power-cycle the controller: stop, forget the reference, clear faults.

    The instrument's :meth:`reset` also restores the *detector* defaults; the detector
    firmware re-applies its own settings through the clock's reset hooks.
    """
    inst.reset()


# -- detector ------------------------------------------------------------------------------
def default_integration(inst: Any) -> float:
    return float(inst.config.detector.integration_time)


def n_ranges(inst: Any) -> int:
    return int(inst.config.detector.n_ranges)


def reading_values(reading: Any) -> tuple[list[float], list[float]]:
    return [float(v) for v in reading.value], [float(u) for u in reading.uncertainty]


#: Instrument reading flags -> protocol reading flags.
READING_FLAGS = {"saturated": "OVER"}


def reading_flags(reading: Any) -> list[str]:
    return sorted(READING_FLAGS.get(f, f.upper()) for f in reading.flags)


def reading_ranges(reading: Any) -> list[int]:
    return [int(r) for r in reading.gain_range]


def reading_pose(reading: Any) -> list[float]:
    return [float(p) for p in reading.pose]


def reading_time(inst: Any, reading: Any) -> float:
    return float(reading.timestamp)


def saturated_values(inst: Any, reading: Any) -> list[float]:
    """What an overflowed reading shows: each channel's range full scale, in f_r units."""
    detector = inst.config.detector
    out = []
    for value, signal, gain_range in zip(reading.value, reading.signal, reading.gain_range):
        full = detector.full_scale(int(gain_range))
        out.append(float(value) * full / float(signal) if signal > 0 else full)
    return out


# -- lamp ----------------------------------------------------------------------------------
def n_channels(inst: Any) -> int:
    return int(inst.channels)


def monitor_values(inst: Any) -> list[float]:
    return [float(v) for v in inst.monitor()]
