"""Driver of the light source: lamp output, shutter, filter channel, monitor photodiode.

Commands are SCPI-like (``docs/protocol.md``, "Lamp").  Every setting is idempotent and
resent on a lost reply.  A lamp that reset itself (flag ``WR``) is dark with its shutter
closed; that is raised as :class:`~drivers.errors.DeviceResetError`, because switching a
lamp back on needs a warm-up the caller must plan for (then :meth:`Lamp.clear`).
"""

from __future__ import annotations

import time

from drivers.device import Device
from drivers.errors import DriverError, DriverTimeoutError, ProtocolError
from drivers.protocol import parse_float, parse_int
from drivers.transport import Transport


class Lamp(Device):
    """The light source at ``address`` (3 by default) on ``port``.

    Parameters
    ----------
    port : str or Transport
        A pyserial URL or an open transport.
    address : int
        Device address.
    poll_s : float
        Interval between status polls while an actuation runs.
    **options
        ``checksum``, ``timeout``, ``retries``, ``id_quarantine_s`` of :class:`~drivers.device.Device`.
    """

    raise_flags = frozenset({"WR"})

    def __init__(self, port: str | Transport, address: int = 3, poll_s: float = 0.002, **options: object) -> None:
        super().__init__(port, address, **options)  # type: ignore[arg-type]
        self.poll_s = poll_s

    def identify(self) -> str:
        """The ``*IDN?`` string."""
        return " ".join(self.call("*IDN?").data)

    def set_output(self, on: bool) -> None:
        """Switch the lamp on or off."""
        self._set("OUTP", "ON" if self._flag(on, "output") else "OFF")

    def output(self) -> bool:
        """Whether the lamp is on."""
        return self._word("OUTP?", "ON", "OFF")

    def set_shutter(self, open_: bool) -> None:
        """Open or close the shutter."""
        self._set("SHUT", "OPEN" if self._flag(open_, "shutter") else "CLOSE")

    def shutter_open(self) -> bool:
        """Whether the shutter is open."""
        return self._word("SHUT?", "OPEN", "CLOSE")

    def set_channel(self, channel: int | None) -> None:
        """Select one filter-wheel channel (0-based), or None for all channels at once."""
        if channel is not None and (isinstance(channel, bool) or not isinstance(channel, int) or channel < 0):
            raise DriverError(f"channel {channel!r} must be None or an integer >= 0")
        self._set("CHAN", "ALL" if channel is None else channel)

    def channel(self) -> int | None:
        """The selected channel, None for all channels."""
        token = self._data("CHAN?")[0]
        return None if token == "ALL" else parse_int(token, "channel")

    def monitor(self) -> tuple[float, ...]:
        """The monitor photodiode current (A), one value per selected channel."""
        self.wait()
        return tuple(parse_float(tok, "monitor") for tok in self._data("MON?")[0].split(","))

    def clear(self) -> None:
        """``*CLS``: clear latched flags (after handling a reset)."""
        self.request("*CLS", check_flags=False)

    def reset(self) -> None:
        """``*RST``: lamp off, shutter closed, all channels."""
        self.call("*RST")

    def wait(self, timeout: float = 10.0) -> None:
        """Poll until the lamp is idle (a lamp, shutter or filter-wheel actuation ended).

        Raises
        ------
        DriverTimeoutError
            Still busy after ``timeout`` seconds.
        """
        deadline = time.monotonic() + timeout
        while self.call("").busy:
            if time.monotonic() > deadline:
                raise DriverTimeoutError(f"lamp still busy after {timeout:.3g} s")
            time.sleep(self.poll_s)

    # -- helpers ---------------------------------------------------------------------------
    def _set(self, command: str, token: object) -> None:
        """A setting, sent once the previous actuation has ended."""
        self.wait()
        self.call(command, token)

    def _data(self, command: str) -> tuple[str, ...]:
        data = self.call(command).data
        if not data:
            raise ProtocolError(f"{command} answered no data")
        return data

    def _word(self, command: str, true: str, false: str) -> bool:
        token = self._data(command)[0]
        if token not in (true, false):
            raise ProtocolError(f"{command} answered {token!r}, expected {true} or {false}")
        return token == true

    @staticmethod
    def _flag(value: bool, what: str) -> bool:
        if not isinstance(value, bool):
            raise DriverError(f"{what} must be True or False, not {value!r}")
        return value
