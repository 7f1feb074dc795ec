"""The firmware skeleton shared by the mock devices: framing, dispatch, flags, clock.

A :class:`Firmware` turns one received line into at most one reply line.  Lines that are not
requests, carry a wrong checksum or another device's address are ignored (no reply), as a
device on a shared line must.  Valid requests are dispatched on their command word to a
handler that returns data tokens or raises :class:`Reject` with a reason code; the reply
carries the device's BUSY/IDLE status and warning flags at the time it is sent.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

from drivers.errors import DriverError, ProtocolError
from drivers.mock.faults import FaultInjector
from drivers.protocol import Reply, Request, decode_request, encode_reply, parse_float, parse_int

Handler = Callable[[Request], tuple[str, ...]]


class Reject(Exception):
    """Raised by a command handler: the command is refused with ``reason``."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class VirtualClock:
    """Maps wall time to instrument time with a time scale.

    Parameters
    ----------
    instrument : object
        The simulated instrument (``now``, ``advance(dt)``, ``is_busy()``, ``wait()``).
    scale : float
        Instrument seconds per wall second; 0 makes every operation complete before the
        next command is handled (instant), 1 is real time.
    """

    def __init__(self, instrument: Any, scale: float = 0.0) -> None:
        if not isinstance(scale, (int, float)) or not 0.0 <= scale < math.inf:
            raise DriverError(f"time scale {scale!r} must be a finite number >= 0")
        self.instrument = instrument
        self.scale = float(scale)
        #: Called after the instrument is reset (its reset restores detector defaults too).
        self.reset_hooks: list[Callable[[], None]] = []
        self._motion_pending = False
        self._wall0 = time.monotonic()
        self._virtual0 = float(instrument.now)

    def after_reset(self) -> None:
        """Run :attr:`reset_hooks` (firmwares re-apply what an instrument reset undid)."""
        for hook in self.reset_hooks:
            hook()

    def motion_started(self) -> None:
        """A move or homing run was started (at scale 0 the next :meth:`now` completes it)."""
        self._motion_pending = True

    def now(self) -> float:
        """Bring the instrument up to the current virtual time and return that time."""
        inst = self.instrument
        if self.scale == 0.0:
            if self._motion_pending:
                inst.wait()
                self._motion_pending = False
            return inst.now
        target = self._virtual0 + self.scale * (time.monotonic() - self._wall0)
        lag = target - inst.now
        if lag > 0:
            inst.advance(lag)
        return target


class Firmware:
    """Base class of a mock device.

    Parameters
    ----------
    address : int
        The device address it answers to (and 0, broadcast).
    clock : VirtualClock
        The shared clock (and, through it, the instrument).
    faults : FaultInjector, optional
        This device's fault stream.
    """

    #: Short device name used for ports and fault configuration.
    name = "device"
    #: Axes this device accepts (0 = the device itself).
    axes: tuple[int, ...] = (0,)

    def __init__(self, address: int, clock: VirtualClock, faults: FaultInjector | None = None) -> None:
        self.address = address
        self.clock = clock
        self.instrument = clock.instrument
        self.faults = faults or FaultInjector()
        self.latched: set[str] = set()
        self.handlers: dict[str, Handler] = {}
        self.register()

    # -- to override -----------------------------------------------------------------------
    def register(self) -> None:
        """Fill :attr:`handlers` (command word -> handler)."""

    def busy(self, axis: int) -> bool:
        """Whether an operation is running on ``axis`` (0 = any)."""
        return False

    def flags(self, axis: int) -> tuple[str, ...]:
        """Active warning flags for ``axis`` (latched ones included)."""
        return tuple(sorted(self.latched))

    def rejected(self, reason: str) -> None:
        """Called when a command is refused (hook; no-op here)."""

    def reset_device(self) -> None:
        """Power-cycle: forget settings; the ``WR`` flag records it."""
        self.latched = {"WR"}

    # -- framing ---------------------------------------------------------------------------
    def handle(self, line: bytes) -> bytes | None:
        """Process one received line and return the reply line (None: stay silent)."""
        try:
            req = decode_request(self.faults.corrupt(line))
        except ProtocolError:
            return None
        if req.address not in (0, self.address):
            return None
        self.clock.now()
        if self.faults.fires("again"):
            return self.reply(req, False, ("AGAIN",))
        if self.faults.fires("reset"):
            self.reset_device()
        try:
            data = self._dispatch(req)
            ok = True
        except Reject as rej:
            data, ok = (rej.reason,), False
            self.rejected(rej.reason)
        return self.reply(req, ok, data)

    def reply(self, req: Request, ok: bool, data: tuple[str, ...]) -> bytes:
        """Encode the reply to ``req`` with the current status and flags."""
        axis = req.axis
        state = axis if axis in self.axes else 0  # BADAXIS: report the device's state
        rep = Reply(self.address, axis, req.msg_id, ok, self.busy(state), self.flags(state), data, req.checksum)
        return encode_reply(rep)

    def too_long(self) -> bytes:
        """The reply to a line over the length bound (its message id is unknown)."""
        rep = Reply(self.address, 0, None, False, self.busy(0), self.flags(0), ("TOOLONG",))
        return encode_reply(rep)

    def _dispatch(self, req: Request) -> tuple[str, ...]:
        if req.axis not in self.axes:
            raise Reject("BADAXIS")
        handler = self.handlers.get(self.normalize(req.command))
        if handler is None:
            raise Reject("BADCOMMAND")
        return handler(req)

    def normalize(self, command: str) -> str:
        """Command words are case-insensitive; handlers are keyed upper case."""
        return command.upper()

    # -- shared handlers -------------------------------------------------------------------
    def poll(self, req: Request) -> tuple[str, ...]:
        """The empty command: status only."""
        return ()

    def clear(self, req: Request) -> tuple[str, ...]:
        """Clear latched flags; answers the flags that were set."""
        before = self.flags(req.axis)
        self.latched.clear()
        return before


def expect_args(req: Request, *counts: int) -> tuple[str, ...]:
    """The request's arguments, or :class:`Reject` ``BADDATA`` when their number is wrong."""
    if len(req.args) not in counts:
        raise Reject("BADDATA")
    return req.args


def number(token: str, low: float, high: float) -> float:
    """A finite numeric argument within [low, high], or :class:`Reject` ``BADDATA``."""
    try:
        value = parse_float(token)
    except ProtocolError:
        raise Reject("BADDATA") from None
    if not low <= value <= high:
        raise Reject("BADDATA")
    return value


def integer(token: str, low: int, high: int) -> int:
    """An integer argument within [low, high], or :class:`Reject` ``BADDATA``."""
    try:
        value = parse_int(token)
    except ProtocolError:
        raise Reject("BADDATA") from None
    if not low <= value <= high:
        raise Reject("BADDATA")
    return value
