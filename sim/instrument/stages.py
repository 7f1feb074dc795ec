"""State machine of the four stages: moves in time, homing, stop, faults, encoders.

Positions are radians, times instrument seconds.  The motion of each axis is a piece of a
trapezoidal profile (:mod:`sim.instrument.motion`) that may be cut short by :meth:`stop`, a
stall or a limit switch; :meth:`StageSet.load_at` gives the actual position at any time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.instrument.config import AXES, InstrumentConfig
from sim.instrument.errors import BusyError, DriverFaultError, LimitError, NotHomedError
from sim.instrument.motion import plan_moves, stage_arrays, trapezoid_distance, trapezoid_time, trapezoid_time_at
from sim.instrument.rng import STREAM_SETUP, uniform


@dataclass
class Segment:
    """One axis's motion: ``load(t) = start + (end - start) s(min(t - t0, cut)) / D``."""

    t0: float = 0.0
    distance: float = 0.0
    speed: float = 1.0
    accel: float = 1.0
    start: float = 0.0
    end: float = 0.0
    cut: float = math.inf
    settle: float = 0.0
    moved: bool = False

    def fraction(self, t: float) -> float:
        if self.distance <= 0.0:
            return 1.0
        tau = min(t - self.t0, self.cut)
        return trapezoid_distance(tau, self.distance, self.speed, self.accel) / self.distance

    def position(self, t: float) -> float:
        f = self.fraction(t)
        return self.end if f >= 1.0 else self.start + (self.end - self.start) * f

    @property
    def motion_end(self) -> float:
        return self.t0 + min(trapezoid_time(self.distance, self.speed, self.accel), self.cut)

    @property
    def ready(self) -> float:
        if not self.moved:
            return self.t0
        # t0 + (T + settle), the same rounding as plan_moves' delays
        return self.t0 + (min(trapezoid_time(self.distance, self.speed, self.accel), self.cut) + self.settle)


class StageSet:
    """The four axes of one instrument (see :class:`~sim.instrument.VirtualInstrument`)."""

    def __init__(self, config: InstrumentConfig, seed: int) -> None:
        self.config = config
        self.seed = seed
        self.stages = [config.stage(a) for a in AXES]
        self.figures = stage_arrays(self.stages)
        start = [s.soft_min + (s.soft_max - s.soft_min) * uniform(seed, STREAM_SETUP, i) for i, s in enumerate(self.stages)]
        self.motor = np.array(start)
        self.side = np.ones(4)
        self.eps = np.zeros(4)
        self.offset = np.array(start)  # encoders count from zero at power-up
        self.homed = np.zeros(4, dtype=bool)
        self.segments = [Segment(start=x, end=x) for x in start]
        self.serial = 0
        self.armed: dict[int, tuple[str, float]] = {}
        self.faulted: set[int] = set()
        self.events: list[tuple[float, int, str]] = []

    # --- queries -------------------------------------------------------------------------
    def load_at(self, t: float) -> np.ndarray:
        """Actual (load) positions (4,) at time ``t``."""
        return np.array([seg.position(t) for seg in self.segments])

    def encode(self, load: np.ndarray) -> np.ndarray:
        """Encoder readings of load positions ``(..., 4)``: quantized, relative to the zero."""
        res = np.array([s.encoder_resolution for s in self.stages])
        rel = load - self.offset
        return np.where(res > 0.0, np.round(rel / np.where(res > 0.0, res, 1.0)) * res, rel)

    def ready_time(self) -> float:
        """Time at which every axis has stopped and settled."""
        return max(seg.ready for seg in self.segments)

    def moving_until(self) -> float:
        return max(seg.motion_end for seg in self.segments)

    def warnings(self, now: float) -> set[str]:
        flags = {flag for (t, _, flag) in self.events if t <= now}
        if not self.homed.all():
            flags.add("not_homed")
        if self.faulted:
            flags.add("driver_fault")
        return flags

    # --- validation ----------------------------------------------------------------------
    def check_targets(self, targets: np.ndarray, mask: np.ndarray, now: float, index: int | None = None) -> None:
        """Raise for an unhomed, faulted or busy axis or a target outside the soft limits."""
        for a in np.flatnonzero(mask):
            name = AXES[a]
            if a in self.faulted:
                raise DriverFaultError(name)
            if not self.homed[a]:
                raise NotHomedError(name, "move")
            s = self.stages[a]
            column = targets[..., a].reshape(-1)
            bad = np.flatnonzero(~((column >= s.soft_min) & (column <= s.soft_max)))
            if bad.size:
                raise LimitError(name, float(column[bad[0]]), (s.soft_min, s.soft_max))
            if self.segments[a].ready > now:
                raise BusyError(name, self.segments[a].ready)

    # --- commands ------------------------------------------------------------------------
    def move(self, target: np.ndarray, now: float) -> float:
        """Start one concurrent move to ``target`` (4,) at ``now``; return its duration."""
        start = self.load_at(now)
        before = self.motor.copy()
        load, motion, ready = np.empty((1, 4)), np.empty(1), np.empty(1)
        f = self.figures
        plan_moves(self.motor, self.side, self.eps, target[None, :], f["max_speed"], f["acceleration"],
                   f["settle_time"], f["backlash"], f["repeatability"], self.seed, self.serial, load, motion, ready)
        self.serial += 1
        duration = 0.0
        for a in range(4):
            distance = abs(target[a] - before[a])
            if distance == 0.0:
                continue
            s = self.stages[a]
            seg = Segment(now, distance, s.max_speed, s.acceleration, start[a], load[0, a], math.inf, s.settle_time, True)
            self._apply_fault(a, seg, before[a], target[a])
            self.segments[a] = seg
            duration = max(duration, min(trapezoid_time(distance, s.max_speed, s.acceleration), seg.cut))
        return duration

    def _apply_fault(self, a: int, seg: Segment, before: float, target: float) -> None:
        if a not in self.armed:
            return
        kind, fraction = self.armed.pop(a)
        seg.cut = trapezoid_time_at(fraction * seg.distance, seg.distance, seg.speed, seg.accel)
        self.motor[a] = before + (target - before) * fraction
        self.events.append((seg.t0 + seg.cut, a, kind))
        if kind == "stalled":
            self.homed[a] = False

    def run_batch(self, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Moves of a batch, each followed by settling; returns loads (N, 4) and delays (N,)."""
        n = targets.shape[0]
        load, motion, ready = np.empty((n, 4)), np.empty(n), np.empty(n)
        f = self.figures
        plan_moves(self.motor, self.side, self.eps, targets, f["max_speed"], f["acceleration"],
                   f["settle_time"], f["backlash"], f["repeatability"], self.seed, self.serial, load, motion, ready)
        self.serial += n
        return load, ready

    def rest_at(self, load: np.ndarray, t: float) -> None:
        """Leave every axis at rest at ``load`` (4,) from time ``t``."""
        self.segments = [Segment(t0=t, start=x, end=x) for x in load]

    def home(self, axes: list[int], now: float) -> float:
        """Home the given axes concurrently; return the duration."""
        duration = 0.0
        for a in axes:
            if a in self.faulted:
                raise DriverFaultError(AXES[a])
            s = self.stages[a]
            here = self.segments[a].position(now)
            distance = abs(s.home_position - here)
            seg = Segment(now, distance, s.home_speed, s.acceleration, here, s.home_position, math.inf, s.home_overhead, True)
            self.segments[a] = seg
            self.motor[a], self.side[a], self.eps[a], self.offset[a] = s.home_position, 1.0, 0.0, 0.0
            self.homed[a] = True
            duration = max(duration, seg.ready - now)
        return duration

    def stop(self, now: float) -> None:
        """Halt every axis where it is at ``now`` (the deceleration distance is neglected)."""
        for a, seg in enumerate(self.segments):
            if seg.motion_end > now:
                self.motor[a] -= self.side[a] * seg.distance * (1.0 - seg.fraction(now))
                here = seg.position(now)
                self.segments[a] = Segment(t0=now, start=here, end=here)

    def reset(self, now: float) -> None:
        """Device reset: stop, forget homing and faults; encoders restart from zero."""
        self.stop(now)
        here = self.load_at(now)
        self.rest_at(here, now)
        self.offset = here.copy()
        self.homed[:] = False
        self.armed.clear()
        self.faulted.clear()
        self.events.clear()
