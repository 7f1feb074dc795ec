"""Mock firmware of the detector (``docs/protocol.md``, "Detector").

``INIT`` takes one reading from the simulated instrument at once (which advances the
instrument clock past integration and readout) and holds it back until the virtual clock
gets there: until then the detector is BUSY and ``FETC?`` answers ``RJ BUSY``.  An
injected saturation overflows that reading (flag ``OVER``, values at the range's full
scale, as a real picoammeter shows them).  The instrument's readings are kept by trigger
number in :attr:`DetectorFirmware.truth` for tests to compare with.
"""

from __future__ import annotations

from typing import Any

from drivers.mock import simapi
from drivers.mock.firmware import Firmware, Reject, expect_args, integer, number
from drivers.protocol import Request, format_float

#: Longest integration time accepted (s).
MAX_INTEGRATION_S = 100.0
#: Order of the fields of a reading after ``N`` (docs/protocol.md, "Detector").
READING_KEYS = ("R", "F", "V", "U", "P", "T")
#: Readings kept in :attr:`DetectorFirmware.truth`.
MAX_TRUTH = 100_000


class DetectorFirmware(Firmware):
    """The detector (default address 2)."""

    name = "detector"
    identity = ("GONIO,DET-1,0002,fw1.0",)

    def register(self) -> None:
        self.handlers = {
            "": self.poll,
            "*IDN?": lambda req: self.identity,
            "*RST": self.rst,
            "*CLS": self.clear,
            "CONF:INT": self.set_integration,
            "CONF:INT?": lambda req: (format_float(self.integration),),
            "CONF:RANG": self.set_range,
            "CONF:RANG?": lambda req: (str(self.gain_range).upper(),),
            "INIT": self.init,
            "FETC?": self.fetch,
            "COUN?": lambda req: (str(self.count),),
        }
        self._defaults()
        self.clock.reset_hooks.append(self._reapply)

    def _reapply(self) -> None:
        """Restore this detector's settings after an instrument-wide reset."""
        self.instrument.set_integration_time(self.integration)
        self.instrument.set_gain_range(self.gain_range)

    def _defaults(self) -> None:
        self.integration = simapi.default_integration(self.instrument)
        self.gain_range: int | str = "auto"
        self.count = 0
        self.last: tuple[str, ...] | None = None
        self.saturated = False
        #: The instrument's readings by trigger number (the truth tests compare with).
        self.truth: dict[int, Any] = {}
        self.busy_until = float("-inf")
        self.instrument.set_integration_time(self.integration)
        self.instrument.set_gain_range("auto")

    # -- state -----------------------------------------------------------------------------
    def busy(self, axis: int) -> bool:
        return self.clock.now() < self.busy_until

    def flags(self, axis: int) -> tuple[str, ...]:
        return tuple(sorted(self.latched | {"FO"})) if self.saturated else tuple(sorted(self.latched))

    def reset_device(self) -> None:
        self._defaults()
        self.latched = {"WR"}

    # -- handlers --------------------------------------------------------------------------
    def rst(self, req: Request) -> tuple[str, ...]:
        expect_args(req, 0)
        self._defaults()
        return ()

    def set_integration(self, req: Request) -> tuple[str, ...]:
        (token,) = expect_args(req, 1)
        self._idle()
        seconds = number(token, 1e-5, MAX_INTEGRATION_S)
        with simapi.mapped_errors():
            self.instrument.set_integration_time(seconds)
        self.integration = seconds
        return ()

    def set_range(self, req: Request) -> tuple[str, ...]:
        (token,) = expect_args(req, 1)
        self._idle()
        value: int | str = "auto" if token.upper() == "AUTO" else integer(token, 0, simapi.n_ranges(self.instrument) - 1)
        with simapi.mapped_errors():
            self.instrument.set_gain_range(value)
        self.gain_range = value
        return ()

    def init(self, req: Request) -> tuple[str, ...]:
        expect_args(req, 0)
        self._idle()
        with simapi.mapped_errors():
            reading = self.instrument.measure()
        self.count += 1
        fault = self.faults.fires("saturate")
        self.last = self._encode(reading, fault)
        # FO: this reading overflowed its range, injected or not (a fixed range too sensitive)
        self.saturated = fault or "OVER" in next(t for t in self.last if t.startswith("F="))[2:].split(",")
        self.truth[self.count] = reading
        self.truth.pop(self.count - MAX_TRUTH, None)
        self.busy_until = float(self.instrument.now)  # measure() advanced the clock past the readout
        return (str(self.count),)

    def fetch(self, req: Request) -> tuple[str, ...]:
        expect_args(req, 0)
        self._idle()
        if self.last is None:
            raise Reject("NODATA")
        return self.last

    def _idle(self) -> None:
        if self.busy(0):
            raise Reject("BUSY")

    def _encode(self, reading: Any, saturate: bool) -> tuple[str, ...]:
        fields = simapi.unpack_reading(self.instrument, reading, saturate)
        text = {
            "R": ",".join(str(r) for r in fields["R"]),
            "F": ",".join(fields["F"]) or "-",
            **{key: ",".join(format_float(x) for x in fields[key]) for key in ("V", "U", "P", "T")},
        }
        return (f"N={self.count}", *(f"{key}={text[key]}" for key in READING_KEYS))
