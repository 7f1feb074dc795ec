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
    """Make the next move of the axis of ``targets`` that travels farthest stall or hit a
    limit switch (an axis whose encoder differs from its target by a step may not move at
    all, and a fault armed on it would wait silently for a later move)."""
    here = inst.positions()
    axis = max(sorted(targets), key=lambda a: abs(targets[a] - here[a]))
    getattr(inst, FAULT_HOOKS[kind])(axis, fraction)


def reset_motion(inst: Any) -> None:
    """Power-cycle the controller: stop, forget the reference, clear faults.

    The instrument's :meth:`reset` also restores the *detector* defaults; the detector
    firmware re-applies its own settings through the clock's reset hooks.
    """
    inst.reset()


# -- detector ------------------------------------------------------------------------------
#: Instrument reading flags -> protocol reading flags (the rest are upper-cased).
READING_FLAGS = {"saturated": "OVER"}


def default_integration(inst: Any) -> float:
    """The detector's power-up integration time (s)."""
    return float(inst.config.detector.integration_time)


def n_ranges(inst: Any) -> int:
    """How many gain ranges the detector has (0 = least sensitive)."""
    return int(inst.config.detector.n_ranges)


def unpack_reading(inst: Any, reading: Any, saturate: bool = False) -> dict[str, list]:
    """A :class:`sim.instrument.Reading` as plain lists, keyed by protocol field.

    With ``saturate`` the reading is shown overflowed, as a picoammeter shows it: each
    channel at its range's full scale (converted to f_r units) and the flag ``OVER``.
    """
    values = [float(v) for v in reading.value]
    flags = {READING_FLAGS.get(f, f.upper()) for f in reading.flags}
    if saturate:
        values = _full_scale_values(inst.config.detector, reading)
        flags.add("OVER")
    return {
        "R": [int(r) for r in reading.gain_range],
        "F": sorted(flags),
        "V": values,
        "U": [float(u) for u in reading.uncertainty],
        "P": [float(p) for p in reading.pose],
        "T": [float(reading.timestamp)],
    }


def _full_scale_values(detector: Any, reading: Any) -> list[float]:
    out = []
    for value, signal, gain_range in zip(reading.value, reading.signal, reading.gain_range):
        full = detector.full_scale(int(gain_range))
        out.append(float(value) * full / float(signal) if signal > 0 else full)
    return out


# -- lamp ----------------------------------------------------------------------------------
def n_channels(inst: Any) -> int:
    """How many source channels (filter-wheel positions besides ``ALL``)."""
    return int(inst.channels)


def monitor_values(inst: Any) -> list[float]:
    """A monitor photodiode reading (A), one value per selected channel."""
    return [float(v) for v in inst.monitor()]


# -- start-up ------------------------------------------------------------------------------
#: A pose inside every default soft limit, for the warm-up.
_WARM_POSE = {"light_theta": 0.6, "light_phi": 0.5, "detector_theta": 0.5, "detector_phi": 3.6}


def warm_kernels(inst: Any) -> None:
    """Run a throwaway twin of ``inst`` through a home, a move, a stalled move, a reading
    and a batch, so that the numba kernels behind the firmware's commands are compiled (or
    loaded from the cache) before the first client command arrives.

    On a fresh clone that costs seconds (0.3-1 s with a warm cache), which a real
    controller's first reply never does: without it, a client's first command with a
    short timeout would time out on the mock alone.  ``inst`` itself is not touched.
    """
    twin = type(inst)(inst.sample, config=inst.config, seed=inst.seed)
    twin.home()
    twin.wait()
    twin.move_to(_WARM_POSE)
    twin.wait()
    twin.set_lamp(True)
    twin.set_shutter(True)
    twin.measure()
    twin.measure_batch([[0.5, 0.4, 0.4, 3.5]])
    twin.inject_stall(sorted(_WARM_POSE)[0], 0.5)
    twin.move_to({a: v - 0.1 for a, v in _WARM_POSE.items()})
    twin.wait()

