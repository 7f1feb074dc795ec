"""The request/reply engine shared by the motion, detector and lamp drivers.

:meth:`Device.request` sends one command with a fresh message id and returns the reply
carrying that id, skipping stale, duplicated and corrupted lines.  Ids come from
:class:`~drivers.ids.MessageIds`, which keeps each id out of use for ``id_quarantine_s``
after it was sent, so a late reply cannot carry the id of a later request.  A request that
is *idempotent* (a query, an absolute move, a setting) is simply resent on a timeout or a
corrupted reply, at most ``retries`` times.  A request that is not (a trigger, a homing run)
is resent only after its ``verify`` callback, which asks the device with idempotent queries,
says it did not take effect.  ``RJ AGAIN`` means "not executed, send again" and is retried in
both cases.  Every wait is bounded by ``timeout`` per attempt, so a call returns or raises
within ``(retries + 1) * timeout`` plus the verify queries (plus, only above 100,000
requests per ``id_quarantine_s``, a wait of at most ``id_quarantine_s`` per attempt for a
free id).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

from drivers.errors import (
    BusyError,
    DeviceFaultError,
    DeviceResetError,
    DriverError,
    DriverTimeoutError,
    LimitError,
    NotHomedError,
    ProtocolError,
    RejectedError,
    StallError,
)
from drivers.ids import ID_QUARANTINE_S, MessageIds
from drivers.protocol import Reply, Request, decode_reply, encode_request
from drivers.transport import Transport

#: Pause before resending after ``RJ AGAIN``.
AGAIN_PAUSE_S = 0.005


@dataclass
class Stats:
    """Counters of what the retry machinery absorbed (for tests and diagnostics)."""

    requests: int = 0
    retries: int = 0
    timeouts: int = 0
    bad_lines: int = 0
    stale_replies: int = 0
    verified: int = 0
    #: Times pending input was discarded before an id was reused (see :mod:`drivers.ids`).
    flushes: int = 0


def fault_error(flags: tuple[str, ...], message: str) -> DeviceFaultError:
    """The most specific :class:`DeviceFaultError` for a set of warning flags."""
    if "FS" in flags:
        return StallError(flags, f"{message}: axis stalled")
    if "WL" in flags:
        return LimitError(flags, f"{message}: limit switch hit")
    if "WR" in flags:
        return DeviceResetError(flags, f"{message}: device was reset")
    return DeviceFaultError(flags, f"{message}: device fault")


def rejection(reply: Reply, line: str) -> DriverError:
    """The typed error for an ``RJ`` reply."""
    reason = reply.reason or "BADCOMMAND"
    if reason == "BUSY":
        return BusyError(reason, line)
    if reason == "NOTHOMED":
        return NotHomedError(reason, line)
    if reason == "FAULT":
        return fault_error(reply.flags, f"{line!r} refused")
    return RejectedError(reason, line)


class Device:
    """One addressed device on a serial line.

    A reply is accepted only if it answers the request outstanding, provided the link
    never holds a reply longer than ``id_quarantine_s`` (from the request being sent to the
    reply reaching the host).  A message id is not sent again until ``id_quarantine_s`` has
    passed since its last use (the driver waits for it, at most ``id_quarantine_s``, when
    more than 100,000 requests go out within one quarantine), and input that may have come
    in meanwhile and is still unread is discarded first.  Late and duplicated replies are
    then never taken for another request's, at any speed (``docs/protocol.md``, "Message
    ids").

    Parameters
    ----------
    port : str or Transport
        A pyserial URL (opened here, closed by :meth:`close`) or an open transport (shared,
        left open).
    address : int
        The device address, 1-99.
    checksum : bool
        Send LRC checksums (the device then checksums its replies).
    timeout : float
        Seconds to wait for each attempt's reply.
    retries : int
        How many times a lost or corrupted exchange is retried.
    id_quarantine_s : float
        Seconds a message id stays out of use after it was sent (default 30 s, above the
        20 s the mock's faults may hold a reply); 0 turns the quarantine off.

    Attributes
    ----------
    stats : Stats
        What the retry machinery absorbed.
    ids : MessageIds
        The message ids, with their quarantine (``ids.waits``: how often it was felt).
    """

    #: Warning flags that raise :func:`fault_error` on any reply (set by subclasses).
    raise_flags: frozenset[str] = frozenset()

    def __init__(
        self,
        port: str | Transport,
        address: int,
        checksum: bool = True,
        timeout: float = 0.5,
        retries: int = 3,
        id_quarantine_s: float = ID_QUARANTINE_S,
    ) -> None:
        if isinstance(address, bool) or not isinstance(address, int) or not 1 <= address <= 99:
            raise DriverError(f"device address {address!r} must be an integer in [1, 99]")
        if not timeout > 0 or not isinstance(retries, int) or retries < 0:
            raise DriverError(f"need timeout > 0 and retries >= 0, got {timeout!r}, {retries!r}")
        self.ids = MessageIds(id_quarantine_s)
        self._owns = not isinstance(port, Transport)
        self.transport = Transport(port) if self._owns else port
        self.address = address
        self.checksum = checksum
        self.timeout = timeout
        self.retries = retries
        self.stats = Stats()

    def close(self) -> None:
        """Close the port if this device opened it."""
        if self._owns:
            self.transport.close()

    def __enter__(self) -> "Device":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the engine ------------------------------------------------------------------------
    def request(
        self,
        command: str,
        *args: object,
        axis: int = 0,
        idempotent: bool = True,
        verify: Callable[[], bool] | None = None,
        check_flags: bool = True,
    ) -> Reply | None:
        """Send a command and return its ``OK`` reply.

        Parameters
        ----------
        command : str
            The command word (empty for a status poll).
        *args
            Argument tokens (formatted with ``str``).
        axis : int
            The axis, 0 = whole device.
        idempotent : bool
            Whether resending is harmless.
        verify : callable, optional
            For non-idempotent commands: returns True when the lost command did take effect.
            Without it a non-idempotent command is never resent.
        check_flags : bool
            Raise on any of :attr:`raise_flags` in the reply (off while recovering).

        Returns
        -------
        Reply or None
            The reply, or None when ``verify`` established that a command whose reply was
            lost took effect.

        Raises
        ------
        RejectedError, DeviceFaultError
            The device answered ``RJ``.
        DriverTimeoutError
            No valid reply after the allowed attempts.
        """
        self.stats.requests += 1
        tokens = tuple(map(str, args))
        last: DriverError | None = None
        for attempt in range(self.retries + 1):
            if attempt:
                self.stats.retries += 1
                if not idempotent:
                    if verify is None:
                        break
                    if verify():
                        self.stats.verified += 1
                        return None
            msg_id, flush = self.ids.take()
            req = Request(self.address, axis, msg_id, command, tokens, self.checksum)
            try:
                reply = self._exchange(req, flush)
            except (DriverTimeoutError, ProtocolError) as exc:
                last = exc
                continue
            if check_flags and self.raise_flags and self.raise_flags.intersection(reply.flags):
                raise fault_error(reply.flags, f"{' '.join((command, *tokens))!r}")
            if reply.ok:
                return reply
            if reply.reason != "AGAIN":
                raise rejection(reply, " ".join((command, *tokens)))
            last = RejectedError("AGAIN", command)
            time.sleep(AGAIN_PAUSE_S)
        if isinstance(last, RejectedError):
            raise last
        error = type(last) if isinstance(last, ProtocolError) else DriverTimeoutError
        raise error(
            f"{' '.join((command, *tokens))!r} to device {self.address} failed after "
            f"{attempt + 1} attempt(s): {last}"
        )

    def call(self, command: str, *args: object, axis: int = 0) -> Reply:
        """Send an idempotent command (resent on loss) and return its ``OK`` reply."""
        reply = self.request(command, *args, axis=axis)
        assert reply is not None  # only verified non-idempotent requests return None
        return reply

    def _exchange(self, req: Request, flush: bool = False) -> Reply:
        """One attempt: write the request, return the reply with its id.

        With ``flush``, pending input is discarded first (a stale line may wait there for
        the id being reused).  A corrupted line raises :class:`ProtocolError` at once (it
        most likely was the reply), so the caller retries without waiting out the deadline.
        """
        transport, ids = self.transport, self.ids
        start = ids.now()
        if flush:
            transport.flush_input()
            self.stats.flushes += 1
        line = encode_request(req)
        try:
            transport.write(line)
        finally:
            ids.sent(req.msg_id)
        try:
            reply = self._await(req, time.monotonic() + self.timeout)
        except DriverTimeoutError:
            ids.drained(start)  # read until the deadline: nothing from before the request is left
            raise
        ids.drained(start)  # the reply came after the request, and everything before it was read
        return reply

    def _await(self, req: Request, deadline: float) -> Reply:
        """Read lines until the reply to ``req``, skipping stale ones."""
        transport = self.transport
        while True:
            remaining = deadline - time.monotonic()
            try:
                line = transport.read_line(max(remaining, 0.0))
            except DriverTimeoutError:
                self.stats.timeouts += 1
                raise
            try:
                reply = decode_reply(line)
            except ProtocolError:
                self.stats.bad_lines += 1
                raise
            if reply.msg_id == req.msg_id and reply.address == self.address and reply.axis == req.axis:
                if req.checksum and not reply.checksum:
                    self.stats.bad_lines += 1
                    raise ProtocolError(f"reply {line!r} lost its checksum")
                return reply
            self.stats.stale_replies += 1
