"""A reliability soak: random driver commands over faulty links, every value against the truth.

:class:`Soak` drives a :class:`~drivers.motion.MotionController`, a
:class:`~drivers.detector.Detector` and a :class:`~drivers.lamp.Lamp` served by a
:class:`~drivers.mock.server.MockServer` at time scale 0 with random commands, and compares
every value a driver returns with what the simulated instrument and the firmware really
hold once the call has returned (at time scale 0 nothing changes between commands).
Three outcomes count:

- a *wrong value*: a driver returned something that is not the truth (a stale reply taken
  for the answer, say);
- a *typed error*: a driver raised a :class:`~drivers.errors.DriverError`, reporting a lost
  command or a device fault honestly; the soak then brings the devices back (clears
  latched flags, homes, relights the lamp) and goes on;
- an *untyped error*: any other exception out of a driver.

A correct driver stack has no wrong values and no untyped errors.  Used by
``tests/drivers/test_drivers_soak.py`` and ``bench/bench_reliability_serial.py``.
"""

from __future__ import annotations

import math
import random
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from drivers.detector import Detector
from drivers.device import Device
from drivers.errors import DriverError
from drivers.lamp import Lamp
from drivers.mock import simapi
from drivers.mock.faults import FaultConfig
from drivers.mock.server import MockServer
from drivers.motion import AXES, STEPS_PER_RAD, MotionController

DEG = math.pi / 180.0
#: How close (rad) a finished move must end to its target (repeatability and backlash).
MOVE_TOLERANCE = 2e-3
#: Flags after which the motion controller is cleared and homed again.
MOTION_TROUBLE = frozenset({"FS", "WL", "FD", "WR", "WH"})
#: Attempts to bring the devices back after an error before giving up until the next one.
RECOVERY_ATTEMPTS = 5
#: Wrong values described in the report (the count is always complete).
EXAMPLES = 10
DEVICES = ("motion", "detector", "lamp")


def random_pose(rng: random.Random) -> dict[str, float]:
    """A reachable pose: both arms 20-60° up, the detector on the far side."""
    return {
        "light_theta": rng.uniform(20, 60) * DEG,
        "light_phi": rng.uniform(0, 90) * DEG,
        "detector_theta": rng.uniform(20, 60) * DEG,
        "detector_phi": rng.uniform(180, 270) * DEG,
    }


def configure_faults(server: MockServer, config: Mapping[str, Any], seed: int = 0) -> None:
    """Give every device the fault probabilities ``config``, each with its own seed."""
    with server.lock:
        for k, name in enumerate(DEVICES):
            server.firmware[name].faults.configure(FaultConfig(**{**config, "seed": seed + k}))


def fault_counts(server: MockServer) -> Counter:
    """Injected faults so far, by kind, summed over the devices."""
    with server.lock:
        return sum((Counter(server.firmware[name].faults.counts) for name in DEVICES), Counter())


@dataclass
class SoakReport:
    """What a soak did and found.

    Attributes
    ----------
    commands : int
        Driver requests sent (``Device.stats.requests``, every device).
    operations, checked : int
        Soak operations run, and values compared with the truth.
    wrong : int
        Values that differed from the truth; the first few are described in ``examples``.
    errors, recovery_errors, untyped : Counter
        Typed driver errors by class name (during operations, during recovery), and any
        other exceptions by class name; the first few are described in ``error_examples``.
    faults : Counter
        Faults injected during the soak, by kind.
    hangs : int
        Operations that took longer than the soak's hang bound; ``slowest_s`` the longest.
    wall_s : float
        Wall time of :meth:`Soak.run`, seconds.
    driver : Counter
        Summed driver counters (retries, timeouts, stale replies, id waits, ...).
    """

    commands: int = 0
    operations: int = 0
    checked: int = 0
    wrong: int = 0
    examples: list[str] = field(default_factory=list)
    error_examples: list[str] = field(default_factory=list)
    errors: Counter = field(default_factory=Counter)
    recovery_errors: Counter = field(default_factory=Counter)
    untyped: Counter = field(default_factory=Counter)
    faults: Counter = field(default_factory=Counter)
    hangs: int = 0
    slowest_s: float = 0.0
    wall_s: float = 0.0
    driver: Counter = field(default_factory=Counter)

    def lines(self) -> list[str]:
        """The figures, one per line, for printing."""
        rate = self.commands / self.wall_s if self.wall_s else 0.0
        return [
            f"commands        {self.commands} in {self.wall_s:.1f} s wall ({rate:.0f}/s), {self.operations} operations",
            f"faults injected {_counts(self.faults)}",
            f"checked values  {self.checked}",
            f"wrong values    {self.wrong}" + "".join(f"\n  {e}" for e in self.examples),
            f"typed errors    {_counts(self.errors)}",
            f"  in recovery   {_counts(self.recovery_errors)}",
            f"untyped errors  {_counts(self.untyped)}",
            "first errors" + "".join(f"\n  {e}" for e in self.error_examples),
            f"hangs           {self.hangs} (slowest operation {self.slowest_s:.2f} s)",
            f"message ids     {self.driver['id waits']} waits for a free id ({self.driver['id wait ms']} ms), "
            f"{self.driver['flushes']} input drains before reuse",
            f"drivers         {_counts(self.driver)}",
        ]


def _counts(counter: Counter) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(counter.items()) if v) or "none"


class Soak:
    """Random commands through three drivers, each result checked against the mock's truth.

    Parameters
    ----------
    server : MockServer
        The mock the drivers talk to (time scale 0).
    motion, detector, lamp : drivers
        Open drivers on the server's ports.
    seed : int
        Seed of the command sequence.
    hang_s : float
        An operation taking longer than this counts as a hang (the documented bound of a
        call, a wait for a free message id included, is well below the default).
    """

    def __init__(
        self, server: MockServer, motion: MotionController, detector: Detector, lamp: Lamp,
        seed: int = 0, hang_s: float = 60.0,
    ) -> None:
        self.server, self.motion, self.detector, self.lamp = server, motion, detector, lamp
        self.rng = random.Random(seed)
        self.hang_s = hang_s
        self.report = SoakReport()
        weighted: dict[Callable[[], None], int] = {
            self.positions: 30, self.move: 8, self.status: 10, self.motion_identity: 4,
            self.integration_time: 10, self.gain_range: 4, self.detector_identity: 6, self.count: 8,
            self.fetch: 8, self.read: 4, self.lamp_state: 6, self.lamp_identity: 2,
        }
        self._ops, self._weights = list(weighted), list(weighted.values())

    @property
    def devices(self) -> tuple[Device, ...]:
        return (self.motion, self.detector, self.lamp)

    def prepare(self) -> None:
        """Homed stages, lamp on, shutter open, 10 ms integrations, one reading (no faults yet)."""
        self.motion.home()
        self.lamp.set_output(True)
        self.lamp.set_shutter(True)
        self.detector.set_integration_time(0.01)
        self.detector.read()

    def run(self, commands: int) -> SoakReport:
        """Run operations until the drivers have sent ``commands`` requests; the report."""
        report = self.report
        faults0, driver0 = fault_counts(self.server), self._driver_counts()
        start = time.monotonic()
        while self._requests() - driver0["requests"] < commands:
            self.step()
        report.wall_s += time.monotonic() - start
        report.faults += fault_counts(self.server) - faults0
        report.driver += self._driver_counts() - driver0
        report.commands += report.driver.pop("requests", 0)
        return report

    def step(self) -> None:
        """One random operation, timed; an error is counted and the devices recovered."""
        op = self.rng.choices(self._ops, self._weights)[0]
        start = time.monotonic()
        try:
            op()
        except DriverError as exc:
            self._error(self.report.errors, op.__name__, exc)
            self.recover()
        except Exception as exc:  # a driver bug: neither a value nor a typed error
            self._error(self.report.untyped, op.__name__, exc)
            self.recover()
        elapsed = time.monotonic() - start
        self.report.operations += 1
        self.report.slowest_s = max(self.report.slowest_s, elapsed)
        self.report.hangs += int(elapsed > self.hang_s)

    # -- checking ----------------------------------------------------------------------------
    def check(self, what: str, got: object, want: object) -> None:
        """Count one value compared with the truth, and a wrong one."""
        self.report.checked += 1
        if got != want:
            self.report.wrong += 1
            self._note(f"{what}: driver returned {got!r}, truth {want!r}")

    def _note(self, text: str) -> None:
        if len(self.report.examples) < EXAMPLES:
            self.report.examples.append(text)

    def _error(self, counter: Counter, during: str, exc: Exception) -> None:
        counter[type(exc).__name__] += 1
        if len(self.report.error_examples) < EXAMPLES:
            self.report.error_examples.append(f"{during}: {type(exc).__name__}: {exc}")

    def _truth(self, read: Callable[[MockServer], Any]) -> Any:
        with self.server.lock:
            return read(self.server)

    def _firmware(self, name: str) -> Any:
        return self.server.firmware[name]

    # -- motion ------------------------------------------------------------------------------
    def _true_steps(self) -> dict[str, int]:
        return self._truth(lambda s: {a: round(p * STEPS_PER_RAD) for a, p in s.instrument.positions().items()})

    def _check_positions(self, what: str, got: dict[str, float]) -> None:
        truth = self._true_steps()
        for axis in AXES:
            self.check(f"{what}[{axis}]", round(got[axis] * STEPS_PER_RAD), truth[axis])

    def positions(self) -> None:
        self._check_positions("positions", self.motion.positions())

    def move(self) -> None:
        target = random_pose(self.rng)
        self.motion.move_to(target)
        got = self.motion.positions()
        self._check_positions("positions after move", got)
        for axis in AXES:  # a move taken for done but never made shows here
            reached = abs(got[axis] - target[axis]) <= MOVE_TOLERANCE
            self.check(f"move[{axis}] within {MOVE_TOLERANCE} rad of {target[axis]:.6f}", reached, True)

    def status(self) -> None:
        state = self.motion.status()
        homed, busy = self._truth(lambda s: (all(s.instrument.homed.values()), simapi.busy(s.instrument)))
        self.check("status.homed", state.homed, homed)
        self.check("status.busy", state.busy, busy)

    def motion_identity(self) -> None:
        self.check("motion.identify", self.motion.identify(), " ".join(self._firmware("motion").identity))

    # -- detector ----------------------------------------------------------------------------
    def integration_time(self) -> None:
        if self.rng.random() < 0.5:
            self.detector.set_integration_time(self.rng.choice([0.005, 0.01, 0.02]))
        got = self.detector.integration_time()
        self.check("detector.integration_time", got, self._truth(lambda s: s.firmware["detector"].integration))

    def gain_range(self) -> None:
        if self.rng.random() < 0.5:
            self.detector.set_gain_range(self.rng.choice(["auto", 2, 3]))
        got = self.detector.gain_range()
        self.check("detector.gain_range", got, self._truth(lambda s: s.firmware["detector"].gain_range))

    def detector_identity(self) -> None:
        self.check("detector.identify", self.detector.identify(), " ".join(self._firmware("detector").identity))

    def count(self) -> None:
        self.check("detector.count", self.detector.count(), self._truth(lambda s: s.firmware["detector"].count))

    def fetch(self) -> None:
        if self._truth(lambda s: s.firmware["detector"].last) is None:  # reset: nothing to fetch
            self.read()
            return
        self._check_reading("fetch", self.detector.fetch())

    def read(self) -> None:
        before = self._truth(lambda s: s.firmware["detector"].count)
        resets = self.detector.resets_recovered
        reading = self.detector.read()
        self._check_reading("read", reading)
        if self.detector.resets_recovered == resets:  # no reset restarted the count
            self.check("read: triggers sent", self._truth(lambda s: s.firmware["detector"].count), before + 1)

    def _check_reading(self, what: str, reading: Any) -> None:
        def latest(server: MockServer) -> tuple[int, bool, Any]:
            fw = server.firmware["detector"]
            return fw.count, fw.saturated, fw.truth.get(reading.count)

        count, saturated, real = self._truth(latest)
        self.check(f"{what}: trigger number", reading.count, count)
        self.check(f"{what}: saturated", reading.saturated, saturated)
        if real is not None and not reading.saturated:
            self.check(f"{what}: value", reading.value, tuple(real.value))
            self.check(f"{what}: uncertainty", reading.uncertainty, tuple(real.uncertainty))
            self.check(f"{what}: pose", reading.pose, tuple(real.pose))

    # -- lamp --------------------------------------------------------------------------------
    def lamp_state(self) -> None:
        state = self._truth(lambda s: dict(s.firmware["lamp"].state))
        self.check("lamp.output", self.lamp.output(), state["output"])
        self.check("lamp.shutter_open", self.lamp.shutter_open(), state["shutter"])
        self.check("lamp.channel", self.lamp.channel(), state["channel"])

    def lamp_identity(self) -> None:
        self.check("lamp.identify", self.lamp.identify(), " ".join(self._firmware("lamp").identity))

    # -- recovery ----------------------------------------------------------------------------
    def recover(self) -> None:
        """Clear and re-home the stages and relight the lamp where an error left them."""
        for _ in range(RECOVERY_ATTEMPTS):
            try:
                self._recover_motion()
                self._recover_lamp()
                return
            except DriverError as exc:
                self._error(self.report.recovery_errors, "recovery", exc)

    def _recover_motion(self) -> None:
        state = self.motion.status()
        if state.homed and not MOTION_TROUBLE.intersection(state.flags):
            return
        if "FD" in state.flags:
            self.motion.reset()
        self.motion.clear_warnings()
        self.motion.home()

    def _recover_lamp(self) -> None:
        reply = self.lamp.request("", check_flags=False)
        if reply is not None and "WR" in reply.flags:
            self.lamp.clear()
            self.lamp.set_output(True)
            self.lamp.set_shutter(True)

    # -- counters ----------------------------------------------------------------------------
    def _requests(self) -> int:
        return sum(d.stats.requests for d in self.devices)

    def _driver_counts(self) -> Counter:
        total: Counter = Counter()
        for device in self.devices:
            total.update(vars(device.stats))
            total.update({"id waits": device.ids.waits, "id wait ms": round(1e3 * device.ids.waited_s)})
        return total
