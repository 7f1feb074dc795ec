"""Exceptions of the virtual instrument.

Every error derives from :class:`sim.errors.SimError` (itself a ``ValueError``).  Messages
name the axis, the offending value and the limit it broke, in degrees *and* radians where an
angle is involved, so that a firmware log line is enough to find the cause.
"""

from __future__ import annotations

import math

from sim.errors import SimError


def angle_text(value_rad: float) -> str:
    """``"12.5° (0.218166 rad)"``: an angle written for error messages."""
    return f"{math.degrees(value_rad):.6g}° ({value_rad:.6g} rad)"


class InstrumentError(SimError):
    """Root of the errors raised by :mod:`sim.instrument`."""


class LimitError(InstrumentError):
    """A commanded position is outside an axis's soft limits (or is not a finite number).

    Attributes
    ----------
    axis : str
    value : float
        Commanded position in radians.
    limit : tuple of float
        The allowed interval ``(low, high)`` in radians.
    """

    def __init__(self, axis: str, value: float, limit: tuple[float, float]) -> None:
        self.axis, self.value, self.limit = axis, value, limit
        lo, hi = limit
        super().__init__(
            f"{axis}: target {angle_text(value)} is outside the soft limits "
            f"[{angle_text(lo)}, {angle_text(hi)}]"
        )


class UnreachablePoseError(InstrumentError):
    """The four-axis pose cannot be taken by the machine (see :func:`blind_reason`).

    Attributes
    ----------
    pose : tuple of float
        (θi, φi, θo, φo) in radians.
    reason : str
        One of :data:`sim.instrument.geometry.BLIND_REASONS`.
    detail : str
        The quantity and the limit that decided it.
    """

    def __init__(self, pose: tuple[float, ...], reason: str, detail: str, index: int | None = None) -> None:
        self.pose, self.reason, self.detail, self.index = pose, reason, detail, index
        where = f"pose[{index}] " if index is not None else "pose "
        text = ", ".join(angle_text(p) for p in pose)
        super().__init__(f"{where}({text}) is unreachable: {reason}: {detail}")


class NotHomedError(InstrumentError):
    """A move or a reading was requested before the axis was homed."""

    def __init__(self, axis: str, action: str) -> None:
        self.axis = axis
        super().__init__(f"{axis}: cannot {action}: the axis is not homed (call home() first)")


class BusyError(InstrumentError):
    """A command that needs the stages at rest was sent while an axis is still moving."""

    def __init__(self, axis: str, until: float) -> None:
        self.axis, self.until = axis, until
        super().__init__(f"{axis}: still in motion until t = {until:.6f} s; wait() or stop() first")


class DriverFaultError(InstrumentError):
    """The axis's motor driver is in a fault state; only :meth:`reset` clears it."""

    def __init__(self, axis: str) -> None:
        self.axis = axis
        super().__init__(f"{axis}: motor driver fault; reset() the instrument to clear it")


class TimeValueError(InstrumentError):
    """A duration (clock advance, integration time, ...) is negative, zero or not finite."""

    def __init__(self, name: str, value: float, limit: str) -> None:
        self.name, self.value = name, value
        super().__init__(f"{name} = {value!r} s is not allowed; it must be {limit}")


class SettingError(InstrumentError):
    """A lamp, shutter, filter-wheel or detector setting is not one the device offers."""
