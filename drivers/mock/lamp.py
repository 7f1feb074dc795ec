"""Mock firmware of the light source (``docs/protocol.md``, "Lamp").

The lamp output, shutter and filter-wheel channel are set on the simulated instrument, whose
clock each command advances by its actuation time; the lamp is BUSY until the virtual clock
catches up.  The firmware remembers what it set so that queries do not touch the
instrument.  Power-up, ``*RST`` and an injected reset leave the lamp off, the shutter closed
and the wheel on ``ALL`` (every channel at once).
"""

from __future__ import annotations

from typing import Callable

from drivers.mock import simapi
from drivers.mock.firmware import Firmware, Reject, expect_args, integer
from drivers.protocol import Request, format_float

#: Channel word for "no filter: every channel".
ALL = "ALL"


class LampFirmware(Firmware):
    """The light source (default address 3)."""

    name = "lamp"
    identity = ("GONIO,QTH-100,0003,fw1.0",)

    def register(self) -> None:
        inst = self.instrument
        self.handlers = {
            "": self.poll,
            "*IDN?": lambda req: self.identity,
            "*RST": self.rst,
            "*CLS": self.clear,
            "OUTP": lambda req: self._switch(req, "output", {"ON": True, "OFF": False}, inst.set_lamp),
            "OUTP?": lambda req: ("ON" if self.state["output"] else "OFF",),
            "SHUT": lambda req: self._switch(req, "shutter", {"OPEN": True, "CLOSE": False}, inst.set_shutter),
            "SHUT?": lambda req: ("OPEN" if self.state["shutter"] else "CLOSE",),
            "CHAN": self.set_channel,
            "CHAN?": lambda req: (ALL if self.state["channel"] is None else str(self.state["channel"]),),
            "MON?": self.monitor,
        }
        self.state: dict[str, object] = {"output": False, "shutter": False, "channel": None}
        self.busy_until = float("-inf")

    def busy(self, axis: int) -> bool:
        return self.clock.now() < self.busy_until

    def reset_device(self) -> None:
        self._defaults()
        self.latched = {"WR"}

    def _defaults(self) -> None:
        self._apply("output", False, self.instrument.set_lamp, check_busy=False)
        self._apply("shutter", False, self.instrument.set_shutter, check_busy=False)
        self._apply("channel", None, self.instrument.set_channel, check_busy=False)

    def _apply(self, key: str, value: object, setter: Callable[[object], None], check_busy: bool = True) -> None:
        if check_busy:
            self._idle()
        with simapi.mapped_errors():
            setter(value)
        self.state[key] = value
        self.busy_until = float(self.instrument.now)

    def _idle(self) -> None:
        if self.busy(0):
            raise Reject("BUSY")

    def rst(self, req: Request) -> tuple[str, ...]:
        expect_args(req, 0)
        self._defaults()
        return ()

    def _switch(self, req: Request, key: str, words: dict[str, bool], setter) -> tuple[str, ...]:
        (token,) = expect_args(req, 1)
        value = words.get(token.upper())
        if value is None:
            raise Reject("BADDATA")
        self._apply(key, value, setter)
        return ()

    def set_channel(self, req: Request) -> tuple[str, ...]:
        (token,) = expect_args(req, 1)
        channel = None if token.upper() == ALL else integer(token, 0, simapi.n_channels(self.instrument) - 1)
        self._apply("channel", channel, self.instrument.set_channel)
        return ()

    def monitor(self, req: Request) -> tuple[str, ...]:
        expect_args(req, 0)
        self._idle()
        with simapi.mapped_errors():
            values = simapi.monitor_values(self.instrument)
        self.busy_until = float(self.instrument.now)
        return (",".join(format_float(v) for v in values),)
