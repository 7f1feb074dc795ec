"""Driver of the detector (SCPI-like commands, ``docs/protocol.md``).

A reading is a trigger (``INIT``, not idempotent: verified with ``COUN?`` before any resend)
followed by a fetch (``FETC?``, idempotent).  The driver remembers the settings it made; when
a reply shows that the detector reset itself (flag ``WR``) it restores them, clears the flag
and repeats the operation, so a reset is recovered transparently.
"""

from __future__ import annotations

import time
from typing import Callable, NamedTuple, TypeVar

from drivers.device import Device
from drivers.errors import BusyError, DeviceResetError, DriverError, DriverTimeoutError, ProtocolError, SaturationError
from drivers.protocol import Reply, format_float, parse_fields, parse_float, parse_floats, parse_int
from drivers.transport import Transport

T = TypeVar("T")
#: Reading flag of an overflowed (saturated) range.
OVERFLOW = "OVER"


class Reading(NamedTuple):
    """One detector reading as sent by the device.

    Attributes
    ----------
    count : int
        Trigger number since power-on (1 for the first).
    value, uncertainty : tuple of float
        Per channel, in detector units; the uncertainty is one standard deviation.
    gain_range : tuple of int
        The range each channel was read in (0 = least sensitive).
    flags : tuple of str
        Reading flags, empty when clean: ``OVER`` (overflowed range), ``BLIND`` (pose
        shadowed), ``UNSTABLE`` (lamp warming up), ``UNRESOLVED``, ``DARK``.
    pose : tuple of float
        The actual stage angles during the reading, radians, in axis order.
    time : float
        Instrument time at the start of the integration, seconds.
    """

    count: int
    value: tuple[float, ...]
    uncertainty: tuple[float, ...]
    gain_range: tuple[int, ...]
    flags: tuple[str, ...]
    pose: tuple[float, ...]
    time: float

    @property
    def saturated(self) -> bool:
        return OVERFLOW in self.flags


def _floats(text: str, what: str) -> tuple[float, ...]:
    return parse_floats(text, what) if text else ()


def parse_reading(data: tuple[str, ...]) -> Reading:
    """Decode the data tokens of a ``FETC?`` reply.

    Raises
    ------
    ProtocolError
        A missing or malformed field.
    """
    fields = parse_fields(data)
    try:
        reading = Reading(
            count=parse_int(fields["N"], "N"),
            value=_floats(fields["V"], "V"),
            uncertainty=_floats(fields["U"], "U"),
            gain_range=tuple(parse_int(tok, "R") for tok in fields["R"].split(",")),
            flags=() if fields["F"] == "-" else tuple(fields["F"].split(",")),
            pose=_floats(fields["P"], "P"),
            time=parse_float(fields["T"], "T"),
        )
    except KeyError as exc:
        raise ProtocolError(f"reading {data} lacks field {exc}") from None
    channels = len(reading.value)
    if not channels or len(reading.uncertainty) != channels or len(reading.gain_range) != channels:
        raise ProtocolError(f"reading {data}: V, U and R must have one entry per channel")
    return reading


class Detector(Device):
    """The detector at ``address`` (2 by default) on ``port``.

    Parameters
    ----------
    port : str or Transport
        A pyserial URL or an open transport.
    address : int
        Device address.
    poll_s : float
        Interval between fetches while an integration runs.
    **options
        ``checksum``, ``timeout``, ``retries``, ``id_quarantine_s`` of :class:`~drivers.device.Device`.
    """

    raise_flags = frozenset({"WR"})

    def __init__(self, port: str | Transport, address: int = 2, poll_s: float = 0.002, **options: object) -> None:
        super().__init__(port, address, **options)  # type: ignore[arg-type]
        self.poll_s = poll_s
        self._settings: dict[str, str] = {}
        self._count: int | None = None
        #: How many device resets were recovered.
        self.resets_recovered = 0

    # -- settings --------------------------------------------------------------------------
    def identify(self) -> str:
        """The ``*IDN?`` string."""
        return " ".join(self._recover(lambda: self.call("*IDN?")).data)

    def set_integration_time(self, seconds: float) -> None:
        """Set the integration time in seconds (kept and restored after a reset)."""
        if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not seconds > 0:
            raise DriverError(f"integration time {seconds!r} must be a positive number of seconds")
        self._setting("CONF:INT", format_float(seconds))

    def integration_time(self) -> float:
        """The integration time in seconds."""
        return parse_float(self._query("CONF:INT?"), "integration time")

    def set_gain_range(self, gain_range: int | str) -> None:
        """Set the gain range (an integer, or ``"auto"``)."""
        if isinstance(gain_range, str) and gain_range.lower() == "auto":
            token = "AUTO"
        elif isinstance(gain_range, int) and not isinstance(gain_range, bool) and gain_range >= 0:
            token = str(gain_range)
        else:
            raise DriverError(f"gain range {gain_range!r} must be an integer >= 0 or 'auto'")
        self._setting("CONF:RANG", token)

    def gain_range(self) -> int | str:
        """The gain range: an integer, or ``"auto"``."""
        token = self._query("CONF:RANG?")
        return "auto" if token == "AUTO" else parse_int(token, "gain range")

    def count(self) -> int:
        """Triggers accepted since power-on."""
        return parse_int(self._query("COUN?"), "count")

    def reset(self) -> None:
        """``*RST``: defaults restored, remembered settings forgotten."""
        self.call("*RST")
        self._settings.clear()

    # -- readings --------------------------------------------------------------------------
    def trigger(self) -> int:
        """Start an integration; return its trigger number.

        A lost reply is resolved with ``COUN?``: resent only if the count did not move.
        """
        before = self._count if self._count is not None else self.count()
        resets = self.resets_recovered

        def applied() -> bool:
            count = self.count()
            if self.resets_recovered != resets:  # the count restarted: start over
                raise DeviceResetError(("WR",), "detector reset while triggering")
            return count > before

        reply = self.request("INIT", idempotent=False, verify=applied)
        self._count = before + 1 if reply is None else parse_int(self._first(reply), "count")
        return self._count

    def fetch(self, wait_s: float | None = None) -> Reading:
        """The latest reading, waiting (bounded) while an integration runs."""
        limit = wait_s if wait_s is not None else 2.0 * float(self._settings.get("CONF:INT", "1")) + 5.0
        deadline = time.monotonic() + limit
        while True:
            try:
                return parse_reading(self.call("FETC?").data)
            except BusyError:
                if time.monotonic() > deadline:
                    raise DriverTimeoutError(f"integration still running after {limit:.3g} s") from None
                time.sleep(self.poll_s)

    def read(self, allow_saturated: bool = False) -> Reading:
        """Trigger, wait and fetch one reading.

        Raises
        ------
        SaturationError
            The reading overflowed its range (unless ``allow_saturated``); the reading is
            attached.  Choose a higher range or ``"auto"`` and read again.
        """

        def once() -> Reading:
            number = self.trigger()
            reading = self.fetch()
            if reading.count != number:
                raise ProtocolError(f"fetched reading {reading.count}, expected {number}")
            return reading

        reading = self._recover(once)
        if reading.saturated and not allow_saturated:
            raise SaturationError(reading.flags, reading)
        return reading

    # -- reset recovery --------------------------------------------------------------------
    def _recover(self, action: Callable[[], T], attempts: int = 4) -> T:
        for _ in range(attempts - 1):
            try:
                return action()
            except DeviceResetError:
                self._restore()
        return action()

    def _restore(self) -> None:
        """After a reset: clear ``WR``, re-apply every remembered setting."""
        self.call_unchecked("*CLS")
        for command, token in self._settings.items():
            self.call_unchecked(command, token)
        self._count = None
        self.resets_recovered += 1

    def call_unchecked(self, command: str, *args: object) -> Reply:
        """An idempotent command whose reply flags are not checked (recovery)."""
        reply = self.request(command, *args, check_flags=False)
        assert reply is not None
        return reply

    def _setting(self, command: str, token: str) -> None:
        self._recover(lambda: self.call(command, token))
        self._settings[command] = token

    def _query(self, command: str) -> str:
        return self._first(self._recover(lambda: self.call(command)))

    @staticmethod
    def _first(reply: Reply) -> str:
        if not reply.data:
            raise ProtocolError(f"reply {reply} carries no data")
        return reply.data[0]
