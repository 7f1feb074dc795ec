"""Exceptions of the serial driver layer; all derive from :class:`DriverError` (an OSError).

The tree mirrors what a client must do next (see ``docs/protocol.md``, "Faults"):

- :class:`ProtocolError` -- a byte string is not a valid frame (never raised past a retry
  loop for idempotent requests; a corrupted reply counts as a lost reply).
- :class:`ChecksumError` -- a frame whose LRC does not match (a :class:`ProtocolError`).
- :class:`DriverTimeoutError` -- no matching reply before the whole-call deadline, after
  the bounded retries.
- :class:`ConnectionLostError` -- the port vanished and could not be reopened.
- :class:`RejectedError` -- the device answered ``RJ`` with a reason code; subclasses
  :class:`BusyError` and :class:`NotHomedError` name the two a client can act on.
- :class:`DeviceFaultError` -- a latched warning flag (stall, limit, driver fault, device
  reset, detector saturation); subclasses name each one.
"""

from __future__ import annotations

from typing import Iterable


class DriverError(OSError):
    """Root of every error raised by the :mod:`drivers` package."""


class ProtocolError(DriverError):
    """A byte string that is not a valid frame of ``docs/protocol.md``."""


class ChecksumError(ProtocolError):
    """A frame whose ``:XX`` LRC checksum does not match its body."""


class DriverTimeoutError(DriverError, TimeoutError):
    """No matching reply arrived before the deadline (after any bounded retries)."""


class ConnectionLostError(DriverError):
    """The port closed or failed and could not be reopened within the retry bound."""


class RejectedError(DriverError):
    """The device answered ``RJ``: the command was not executed.

    Parameters
    ----------
    reason : str
        The reason code of the reply (``BADCOMMAND``, ``BADDATA``, ``BADAXIS``, ...).
    command : str
        The request line that was rejected, for the message.
    """

    def __init__(self, reason: str, command: str = "") -> None:
        super().__init__(f"device rejected {command!r}: {reason}")
        self.reason = reason
        self.command = command


class BusyError(RejectedError):
    """``RJ BUSY``: the device cannot take this command while an operation runs."""


class NotHomedError(RejectedError):
    """The axes have no reference position (never homed, or the controller was reset)."""


class DeviceFaultError(DriverError):
    """A latched fault flag reported by the device.

    Parameters
    ----------
    flags : iterable of str
        The warning flags of the reply (two-letter codes, see ``docs/protocol.md``).
    message : str
        What happened, for the message.
    """

    def __init__(self, flags: Iterable[str], message: str = "device fault") -> None:
        self.flags = tuple(flags)
        super().__init__(f"{message} (flags {' '.join(self.flags) or '--'})")


class StallError(DeviceFaultError):
    """An axis stalled during a move (flag ``FS``); positions are no longer trustworthy."""


class LimitError(DeviceFaultError):
    """An axis hit a limit switch during a move (flag ``WL``)."""


class DeviceResetError(DeviceFaultError):
    """The device reset itself since the last clear (flag ``WR``); its settings are lost."""


class SaturationError(DeviceFaultError):
    """A detector reading overflowed its range (reading flag ``OVER``).

    The offending reading is kept in :attr:`reading`.
    """

    def __init__(self, flags: Iterable[str], reading: object = None, message: str = "detector saturated") -> None:
        super().__init__(flags, message)
        self.reading = reading
