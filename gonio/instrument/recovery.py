"""Fault recovery (``docs/protocol.md`` section 8): classify a driver error, repair, try again.

:class:`Recovery` runs a step up to ``max_attempts`` times.  After a failure it brings the
instrument back according to the error: a controller that reset, stalled or hit a limit is
cleared and re-homed; a driver fault resets the controller; a saturated reading puts the
detector in auto-range; a dark reading (:class:`Dark`: the lamp reset) relights the lamp;
timeouts, lost lines, busy or rejected commands and garbled frames are simply retried.
Anything else is not recoverable and ends the step with an
:class:`~gonio.errors.InstrumentError`.
"""

from __future__ import annotations

from typing import Callable, TypeVar

from drivers import errors as derr
from gonio.errors import InstrumentError
from gonio.instrument.optics import Optics
from gonio.instrument.stages import Stages

T = TypeVar("T")

#: Driver errors recovered from by re-homing and repeating the step.
REHOME = (derr.NotHomedError, derr.StallError, derr.LimitError)
#: Driver errors recovered from by repeating the step alone.
RETRY = (derr.DriverTimeoutError, derr.ConnectionLostError, derr.BusyError, derr.ProtocolError, derr.RejectedError)


class Dark(Exception):
    """A reading came back dark: the lamp is off (it reset)."""


class Recovery:
    """Bounded retries with repair between attempts, counting what was repaired.

    Parameters
    ----------
    stages, optics : Stages, Optics
        What a repair acts on.
    max_attempts : int
        Attempts per step before giving up with :class:`~gonio.errors.InstrumentError`.

    Attributes
    ----------
    counts : dict of str to int
        Recoveries done, by kind (for the summary and tests).
    """

    def __init__(self, stages: Stages, optics: Optics, max_attempts: int = 6) -> None:
        self.stages, self.optics = stages, optics
        self.max_attempts = int(max_attempts)
        self.counts: dict[str, int] = {}

    def run(self, what: str, step: Callable[[bool], T], passthrough: tuple[type[Exception], ...] = ()) -> T:
        """``step(retried)`` until it succeeds, recovering between attempts.

        Parameters
        ----------
        what : str
            The step, for the error message (``"<what> failed after N attempt(s): ..."``).
        step : callable
            Called with ``retried``: whether an earlier attempt failed and was recovered.
        passthrough : tuple of exception types
            Raised at once, never recovered (e.g. an unreachable pose).

        Raises
        ------
        InstrumentError
            The last attempt failed, or an attempt failed in a way that is not recoverable.
        """
        retried = False
        for attempt in range(self.max_attempts):
            try:
                return step(retried)
            except passthrough:
                raise
            except Exception as exc:  # noqa: BLE001 - classified by recover, re-raised if unknown
                if attempt == self.max_attempts - 1 or not self.try_recover(exc):
                    raise InstrumentError(f"{what} failed after {attempt + 1} attempt(s): {exc}") from exc
                retried = True
        raise AssertionError("unreachable")  # pragma: no cover

    def recover(self, exc: Exception) -> bool:
        """Bring the instrument back after ``exc``; False when it is not recoverable."""
        if isinstance(exc, REHOME):
            self._count(type(exc).__name__)
            self.stages.home()
        elif isinstance(exc, derr.DeviceResetError) or isinstance(exc, Dark):
            self._count("lamp_reset")
            self.optics.light()
        elif isinstance(exc, derr.SaturationError):
            self._count("saturated")
            self.optics.auto_range()
        elif isinstance(exc, derr.DeviceFaultError):
            self._count("driver_fault")
            self.stages.reset()
        elif isinstance(exc, RETRY):
            self._count(type(exc).__name__)
        else:
            return False
        return True

    def try_recover(self, exc: Exception) -> bool:
        """:meth:`recover`; a recovery step that itself fails on the line counts as done
        (the next attempt starts over and recovers again)."""
        try:
            return self.recover(exc)
        except derr.DriverError as again:
            self._count(f"recovery {type(again).__name__}")
            return True

    def _count(self, kind: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1


__all__ = ["Recovery", "Dark", "REHOME", "RETRY"]
