"""Trapezoidal motion profiles, backlash and repeatability of the four stages.

Each move accelerates at ``a`` to the cruise speed ``v``, cruises and decelerates at ``a``
(a triangular profile when the distance is shorter than ``v²/a``).  Its duration is exact:

    T(D) = D/v + v/a            if D >= v²/a
    T(D) = 2 sqrt(D/a)          otherwise

(e.g. L. Biagiotti and C. Melchiorri, *Trajectory Planning for Automatic Machines and
Robots*, Springer 2008, Sec. 3.2, Eqs. 3.8-3.9 with zero boundary velocities).

The motor reaches the commanded position exactly (a stepper counts its steps).  The load
lags the motor by the backlash after a move in the negative direction (relative to a
positive approach, the homing direction) and carries a seeded positioning error of standard
deviation ``repeatability`` drawn at every move that changes the position:

    load = motor + backlash (1 - s) / 2 + ε,     s = sign of the last move's direction.
"""

from __future__ import annotations

import math

import numpy as np

from sim.instrument.rng import STREAM_STAGE, normal_pair
from sim.numerics import JIT, njit


@njit(inline="always", **JIT)
def trapezoid_time(distance: float, speed: float, accel: float) -> float:
    """Duration (s) of a rest-to-rest move over ``distance`` (rad, >= 0)."""
    if distance <= 0.0:
        return 0.0
    if distance * accel >= speed * speed:
        return distance / speed + speed / accel
    return 2.0 * math.sqrt(distance / accel)


@njit(inline="always", **JIT)
def _ramp(distance: float, speed: float, accel: float) -> float:
    """Duration of the acceleration phase (s)."""
    return min(speed / accel, math.sqrt(distance / accel))


@njit(**JIT)
def trapezoid_distance(t: float, distance: float, speed: float, accel: float) -> float:
    """Distance covered (rad) at time ``t`` (s) after the start of the move."""
    if t <= 0.0 or distance <= 0.0:
        return 0.0
    total = trapezoid_time(distance, speed, accel)
    if t >= total:
        return distance
    ramp = _ramp(distance, speed, accel)
    if t <= ramp:
        return 0.5 * accel * t * t
    if t <= total - ramp:
        return 0.5 * accel * ramp * ramp + accel * ramp * (t - ramp)
    left = total - t
    return distance - 0.5 * accel * left * left


@njit(**JIT)
def trapezoid_speed(t: float, distance: float, speed: float, accel: float) -> float:
    """Speed (rad/s) at time ``t`` after the start of the move."""
    total = trapezoid_time(distance, speed, accel)
    if t <= 0.0 or t >= total:
        return 0.0
    ramp = _ramp(distance, speed, accel)
    return accel * min(t, ramp, total - t)


@njit(**JIT)
def trapezoid_time_at(covered: float, distance: float, speed: float, accel: float) -> float:
    """Inverse of :func:`trapezoid_distance`: the time (s) at which ``covered`` is reached."""
    if covered <= 0.0:
        return 0.0
    total = trapezoid_time(distance, speed, accel)
    if covered >= distance:
        return total
    ramp = _ramp(distance, speed, accel)
    ramp_distance = 0.5 * accel * ramp * ramp
    if covered <= ramp_distance:
        return math.sqrt(2.0 * covered / accel)
    if covered <= distance - ramp_distance:
        return ramp + (covered - ramp_distance) / (accel * ramp)
    return total - math.sqrt(2.0 * (distance - covered) / accel)


@njit(**JIT)
def plan_moves(motor, side, eps, targets, speed, accel, settle, backlash, repeat, seed, serial0,
               load_out, motion_out, ready_out):
    """Execute a sequence of concurrent four-axis moves; update the axis state in place.

    Parameters
    ----------
    motor, side, eps : ndarray, shape (4,)
        Motor position (rad), last direction (+1/-1) and positioning error (rad) per axis.
    targets : ndarray, shape (N, 4)
        Commanded positions of move k; an axis whose target equals its motor position
        does not move.
    speed, accel, settle, backlash, repeat : ndarray, shape (4,)
        Stage figures (rad/s, rad/s², s, rad, rad).
    seed, serial0 : int
        Random seed and serial number of the first move.
    load_out : ndarray, shape (N, 4)
        Actual (load) positions after move k.
    motion_out, ready_out : ndarray, shape (N,)
        Duration of move k (slowest axis) and time until every moved axis has settled (s).
    """
    for k in range(targets.shape[0]):
        motion = 0.0
        ready = 0.0
        z0, z1 = normal_pair(seed, STREAM_STAGE, (serial0 + k) * 2)
        z2, z3 = normal_pair(seed, STREAM_STAGE, (serial0 + k) * 2 + 1)
        for a in range(4):
            delta = targets[k, a] - motor[a]
            if delta != 0.0:
                duration = trapezoid_time(abs(delta), speed[a], accel[a])
                motion = max(motion, duration)
                ready = max(ready, duration + settle[a])
                side[a] = 1.0 if delta > 0.0 else -1.0
                z = z0 if a == 0 else (z1 if a == 1 else (z2 if a == 2 else z3))
                eps[a] = repeat[a] * z
                motor[a] = targets[k, a]
            load_out[k, a] = motor[a] + 0.5 * backlash[a] * (1.0 - side[a]) + eps[a]
        motion_out[k] = motion
        ready_out[k] = ready


def stage_arrays(stages) -> dict[str, np.ndarray]:
    """Per-axis figure arrays (shape (4,)) from four :class:`StageConfig` objects."""
    names = ("max_speed", "acceleration", "settle_time", "backlash", "repeatability")
    return {n: np.array([getattr(s, n) for s in stages], dtype=np.float64) for n in names}
