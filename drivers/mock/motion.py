"""Mock firmware of the four-axis motion controller (``docs/protocol.md``, "Motion").

Axes 1-4 are the instrument's :data:`~drivers.motion.AXES`; positions cross the wire as
integer steps of 1 µrad.  The firmware validates every command, then hands it to the
simulated instrument and maps the instrument's errors to reason codes.  Injected stalls and
limit hits use the instrument's fault hooks, so the move really ends early and the
instrument reports where the stage stopped.
"""

from __future__ import annotations

from typing import Any, Callable

from drivers.mock import simapi
from drivers.mock.firmware import Firmware, Reject, expect_args, integer
from drivers.motion import AXES, STEPS_PER_RAD
from drivers.protocol import Request

#: Latched flags that refuse moves until ``warnings clear``.
BLOCKING = frozenset({"FS", "WL", "FD"})
#: Steps beyond which no axis can be commanded (a 32-bit controller register).
MAX_STEPS = 2**31 - 1


#: ``get`` settings read from the stage configuration (steps, steps/s, steps/s²).
STAGE_SETTINGS = {"limit.min": "soft_min", "limit.max": "soft_max", "maxspeed": "max_speed", "accel": "acceleration"}
#: Every ``get`` setting.
GET_SETTINGS = ("device.id", "pos", *STAGE_SETTINGS)
#: Commands that act on the whole controller: axis 0 only (``RJ BADAXIS`` on axes 1-4, so a
#: ``system reset`` meant for one axis cannot reset all four).
DEVICE_SCOPE = ("get device.id", "warnings clear", "system reset")
#: Where along its distance an injected stall or limit hit stops the axis.
FAULT_FRACTION = 0.5


def steps(angle: float) -> int:
    """Radians to the nearest step."""
    return round(angle * STEPS_PER_RAD)


class MotionFirmware(Firmware):
    """The motion controller (default address 1)."""

    name = "motion"
    axes = (0, 1, 2, 3, 4)
    identity = ("GONIO-MC4", "fw1.0")

    def register(self) -> None:
        self.handlers = {
            "": self.poll,
            "HOME": self.home,
            "MOVE": self.move,
            "STOP": self.stop,
            "GET": self.get,
            "WARNINGS": self.warnings,
            "SYSTEM": self.system,
        }
        self._targets: dict[str, int] = {}
        self._version = 0
        self._cache: dict[str, tuple[tuple[float, int], Any]] = {}

    # -- state -----------------------------------------------------------------------------
    @staticmethod
    def _device_scope(req: Request) -> None:
        """Refuse a controller-wide command sent to one axis (see :data:`DEVICE_SCOPE`)."""
        if req.axis != 0:
            raise Reject("BADAXIS")

    def _axes_of(self, axis: int) -> tuple[str, ...]:
        return AXES if axis == 0 else (AXES[axis - 1],)

    def _memo(self, name: str, compute: Callable[[], Any]) -> Any:
        """``compute()`` cached while neither the clock nor the motion state changed.

        Encoder positions, busy, homed and fault states are functions of the stage state
        (changed by this firmware's commands, which call :meth:`_moved`) and of the
        instrument time, so a repeated query between commands costs no recomputation.  A
        change made behind the firmware's back (a driver fault injected straight into the
        instrument) shows at the latest after the first refused command.
        """
        key = (self.instrument.now, self._version)
        hit = self._cache.get(name)
        if hit is not None and hit[0] == key:
            return hit[1]
        value = compute()
        self._cache[name] = (key, value)
        return value

    def _moved(self, targets: dict[str, int]) -> None:
        """A command changed the stage state: drop cached state, tell the clock."""
        self._version += 1
        self._targets = targets
        self.clock.motion_started()

    def rejected(self, reason: str) -> None:
        """A refusal may reveal a state change made behind the firmware (a driver fault)."""
        self._version += 1

    def busy(self, axis: int) -> bool:
        return self._memo("busy", lambda: simapi.busy(self.instrument))

    def flags(self, axis: int) -> tuple[str, ...]:
        # ``latched`` only changes together with the version (reset, warnings clear)
        return self._memo(f"flags{axis}", lambda: self._flags(axis))

    def _flags(self, axis: int) -> tuple[str, ...]:
        current = self.latched | simapi.fault_flags(self.instrument)
        homed = self.instrument.homed
        if not all(homed[a] for a in self._axes_of(axis)):
            current.add("WH")
        return tuple(sorted(current))

    def reset_device(self) -> None:
        simapi.reset_motion(self.instrument)
        self.clock.after_reset()
        self._moved({})
        self.latched = {"WR"}

    # -- handlers --------------------------------------------------------------------------
    def home(self, req: Request) -> tuple[str, ...]:
        expect_args(req, 0)
        if "FD" in self.flags(0):
            raise Reject("FAULT")
        axes = self._axes_of(req.axis)
        with simapi.mapped_errors():
            self.instrument.home(list(axes))
        self._moved({})
        return ()

    def move(self, req: Request) -> tuple[str, ...]:
        axes = self._axes_of(req.axis)
        if not req.args or req.args[0].lower() != "abs":
            raise Reject("BADCOMMAND")
        args = expect_args(req, 1 + len(axes))
        wanted = {axis: integer(tok, -MAX_STEPS, MAX_STEPS) for axis, tok in zip(axes, args[1:])}
        if BLOCKING.intersection(self.flags(req.axis)):
            raise Reject("FAULT")
        if self.busy(0):
            if all(self._targets.get(a) == s for a, s in wanted.items()):
                return ()  # the same move resent (its reply was lost): already under way
            raise Reject("BUSY")
        self._start(wanted)
        return ()

    def _start(self, wanted: dict[str, int]) -> None:
        here = self._steps()
        targets = {a: s / STEPS_PER_RAD for a, s in wanted.items() if s != here[a]}
        if not targets:
            return
        fault = "stall" if self.faults.fires("stall") else "limit" if self.faults.fires("limit") else None
        with simapi.mapped_errors():
            if fault:
                simapi.arm_fault(self.instrument, fault, targets, FAULT_FRACTION)
            self.instrument.move_to(targets)  # a refused move leaves the fault armed
        self._moved(dict(wanted))

    def stop(self, req: Request) -> tuple[str, ...]:
        expect_args(req, 0)
        self.instrument.stop()
        self._moved({})
        return ()

    def _steps(self) -> dict[str, int]:
        """Encoder positions in steps (cached between state changes)."""
        return self._memo("steps", lambda: {a: steps(p) for a, p in simapi.positions(self.instrument).items()})

    def get(self, req: Request) -> tuple[str, ...]:
        (setting,) = expect_args(req, 1)
        axes = self._axes_of(req.axis)
        setting = setting.lower()
        if setting == "device.id":
            self._device_scope(req)
            return self.identity
        if setting == "pos":  # the hot query: its tokens are cached with the positions
            return self._memo(f"pos{req.axis}", lambda: tuple(str(self._steps()[a]) for a in axes))
        values = self._setting(setting)
        if values is None:
            raise Reject("BADCOMMAND")
        return tuple(str(values[a]) for a in axes)

    def _setting(self, setting: str) -> dict[str, Any] | None:
        field = STAGE_SETTINGS.get(setting)
        if field is None:
            return None
        return {a: steps(getattr(simapi.stage(self.instrument, a), field)) for a in AXES}

    def warnings(self, req: Request) -> tuple[str, ...]:
        args = expect_args(req, 0, 1)
        if args and args[0].lower() != "clear":
            raise Reject("BADCOMMAND")
        active = self.flags(req.axis)
        if args:
            self._device_scope(req)
            simapi.clear_faults(self.instrument)
            self.latched.clear()
            self._version += 1  # the cached fault flags are stale now
        return ("%02d" % len(active), *active)

    def system(self, req: Request) -> tuple[str, ...]:
        (what,) = expect_args(req, 1)
        if what.lower() != "reset":
            raise Reject("BADCOMMAND")
        self._device_scope(req)
        self.reset_device()
        return ()
