"""Driver of the four-axis motion controller (Zaber-ASCII-like commands, ``docs/protocol.md``).

Positions cross the wire as integer steps of 1 µrad (:data:`STEPS_PER_RAD`) on axes 1-4, named
:data:`AXES`; the API takes and returns radians.  Absolute moves, homing and stops are
issued on axis 0 (the whole controller) so that several axes start together.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Mapping, Sequence

from drivers.device import Device, fault_error
from drivers.errors import DriverError, DriverTimeoutError, NotHomedError, ProtocolError
from drivers.protocol import parse_int
from drivers.transport import Transport

#: Axis names in protocol order: axis 1 is ``light_theta`` ... axis 4 ``detector_phi``.
AXES = ("light_theta", "light_phi", "detector_theta", "detector_phi")
#: Steps per radian (one step is 1 µrad).
STEPS_PER_RAD = 1_000_000
#: Flags that end a wait with an error: stall, limit hit, driver fault.
FAULT_FLAGS = frozenset({"FS", "WL", "FD"})


def to_steps(angle: float, axis: str = "angle") -> int:
    """Radians to integer steps, rejecting non-finite values with :class:`DriverError`."""
    if isinstance(angle, bool) or not isinstance(angle, (int, float)) or not math.isfinite(angle):
        raise DriverError(f"{axis}: position {angle!r} must be a finite number of radians")
    return round(angle * STEPS_PER_RAD)


@dataclass(frozen=True)
class MotionStatus:
    """Controller state from one status poll.

    Attributes
    ----------
    busy : bool
        Some axis is moving or homing.
    flags : tuple of str
        Warning flags (``WH`` not homed, ``FS`` stall, ``WL`` limit, ``FD`` driver fault,
        ``WR`` reset since the last clear).
    """

    busy: bool
    flags: tuple[str, ...]

    @property
    def homed(self) -> bool:
        return "WH" not in self.flags


class MotionController(Device):
    """The motion controller at ``address`` (1 by default) on ``port``.

    Parameters
    ----------
    port : str or Transport
        A pyserial URL or an open transport.
    address : int
        Device address.
    poll_s : float
        Interval between status polls while waiting for motion to end.
    **options
        ``checksum``, ``timeout``, ``retries``, ``id_quarantine_s`` of :class:`~drivers.device.Device`.
    """

    def __init__(self, port: str | Transport, address: int = 1, poll_s: float = 0.005, **options: object) -> None:
        super().__init__(port, address, **options)  # type: ignore[arg-type]
        self.poll_s = poll_s

    def identify(self) -> str:
        """The controller's identity string."""
        return " ".join(self.call("get", "device.id").data)

    def status(self) -> MotionStatus:
        """Poll BUSY/IDLE and the warning flags."""
        reply = self.call("")
        return MotionStatus(reply.busy, reply.flags)

    def warnings(self) -> tuple[str, ...]:
        """All active warning flags."""
        return tuple(self.call("warnings").data[1:])

    def clear_warnings(self) -> tuple[str, ...]:
        """Clear latched flags (``FS``, ``WL``, ``FD``, ``WR``); returns those that were set."""
        return tuple(self.call("warnings", "clear").data[1:])

    def positions(self, require_homed: bool = True) -> dict[str, float]:
        """Current positions in radians.

        Raises
        ------
        NotHomedError
            The controller has no reference (never homed, or reset) and ``require_homed``.
        """
        reply = self.call("get", "pos")
        if require_homed and "WH" in reply.flags:
            raise NotHomedError("NOTHOMED", "get pos")
        if len(reply.data) != len(AXES):
            raise ProtocolError(f"get pos answered {reply.data}, expected {len(AXES)} positions")
        return {axis: parse_int(tok, axis) / STEPS_PER_RAD for axis, tok in zip(AXES, reply.data)}

    def limits(self) -> dict[str, tuple[float, float]]:
        """Soft travel limits per axis in radians."""
        low = self.call("get", "limit.min").data
        high = self.call("get", "limit.max").data
        if len(low) != len(AXES) or len(high) != len(AXES):
            raise ProtocolError(f"limit queries answered {low} / {high}")
        return {a: (parse_int(lo) / STEPS_PER_RAD, parse_int(hi) / STEPS_PER_RAD) for a, lo, hi in zip(AXES, low, high)}

    def home(self, axes: Sequence[str] | None = None, wait: bool = True, timeout: float = 120.0) -> None:
        """Home ``axes`` (default all) and, with ``wait``, block until they are idle.

        Homing restarts when resent, so a lost reply is verified (BUSY, or homed) first.
        """
        numbers = [0] if axes is None else [self._axis_number(a) for a in axes]
        was_homed = self.status().homed

        def started() -> bool:
            state = self.status()
            return state.busy or (state.homed and not was_homed)

        for number in numbers:
            self.request("home", axis=number, idempotent=False, verify=started)
        if wait:
            self.wait(timeout)

    def move_to(self, targets: Mapping[str, float], wait: bool = True, timeout: float = 120.0) -> None:
        """Move axes to absolute positions in radians, all starting together.

        Axes not in ``targets`` keep their present position.  The move is idempotent, so
        it is resent on a lost or corrupted reply.

        Raises
        ------
        NotHomedError
            The axes are not homed.
        RejectedError
            ``BADDATA``: a target outside the soft limits or an unreachable pose;
            ``BUSY``: another move is still running.
        DeviceFaultError
            ``FAULT``: a latched stall, limit or driver fault must be cleared first.
        """
        unknown = set(targets) - set(AXES)
        if unknown:
            raise DriverError(f"unknown axes {sorted(unknown)}; known: {list(AXES)}")
        steps = {axis: to_steps(value, axis) for axis, value in targets.items()}
        if len(steps) < len(AXES):
            here = self.positions()
            steps = {axis: steps.get(axis, to_steps(here[axis])) for axis in AXES}
        self.call("move", "abs", *(steps[a] for a in AXES))
        if wait:
            self.wait(timeout)

    def stop(self) -> None:
        """Decelerate every axis to a stop."""
        self.call("stop")

    def reset(self) -> None:
        """Reset the controller: it forgets its reference (re-home afterwards).

        A lost reply is resolved by the status flags: ``WR`` set means the reset happened.
        """
        self.request("system", "reset", idempotent=False, verify=lambda: "WR" in self.status().flags)

    def wait(self, timeout: float = 120.0) -> MotionStatus:
        """Poll until every axis is idle.

        Raises
        ------
        StallError, LimitError, DeviceFaultError
            The move ended with a latched fault flag.
        NotHomedError
            The controller lost its reference (reset) during the wait.
        DriverTimeoutError
            Still busy after ``timeout`` seconds (the axes are then stopped).
        """
        deadline = time.monotonic() + timeout
        while True:
            state = self.status()
            if FAULT_FLAGS.intersection(state.flags):
                raise fault_error(state.flags, "move ended")
            if not state.busy:
                if not state.homed:
                    raise NotHomedError("NOTHOMED", "wait (controller lost its reference)")
                return state
            if time.monotonic() > deadline:
                self.stop()
                raise DriverTimeoutError(f"axes still moving after {timeout:.3g} s; stopped them")
            time.sleep(self.poll_s)

    # -- helpers ---------------------------------------------------------------------------
    @staticmethod
    def _axis_number(axis: str) -> int:
        try:
            return AXES.index(axis) + 1
        except ValueError:
            raise DriverError(f"unknown axis {axis!r}; known: {list(AXES)}") from None
