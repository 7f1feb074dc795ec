"""The instrument facade: one gonio-reflectometer over its three serial devices.

:class:`Gonioreflectometer` drives the motion controller, the detector and the lamp through
:mod:`drivers` and knows nothing of the simulation: the same class runs real hardware on
``/dev/ttyUSB0`` and the mock firmware on ptys (:mod:`gonio.mockrig` starts the latter and
hands over its port URLs; ``gonio.mockrig.mock_gonioreflectometer()`` is the one-line
version).  It offers what a campaign needs::

    with Gonioreflectometer.connect(urls) as gonio:
        gonio.prepare(integration_time=0.05)          # home, lamp on, shutter open
        cal = gonio.calibrate(reference_fr, poses)    # the reference standard
        m = gonio.measure_at(Pose(...))               # move + read, recovering faults
        gonio.move(pose); m = gonio.measure()         # the same without recovery

Recovery (``docs/protocol.md`` section 8) is done here, bounded by ``max_attempts``: a
controller that reset, stalled or hit a limit is cleared and re-homed and the move is
re-issued; a driver fault resets the controller; a saturated reading is taken again in
auto-range; a dark reading (the lamp reset) relights the lamp.  A reading that needed any of
this carries ``retried=True``.  A pose the controller refuses as unreachable raises
:class:`~gonio.errors.UnreachablePoseError` at once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from drivers import AXES, Detector, Lamp, MotionController
from drivers import errors as derr
from gonio.errors import InstrumentError, UnreachablePoseError
from gonio.poses import Pose

DEVICES = ("motion", "detector", "lamp")
#: Driver errors the facade recovers from by re-homing and repeating the step.
_REHOME = (derr.NotHomedError, derr.StallError, derr.LimitError)


@dataclass(frozen=True)
class Measurement:
    """One reading of all channels at one pose.

    Attributes
    ----------
    pose : Pose
        The commanded pose (rad).
    actual : tuple of float
        The pose the instrument reports for the reading (rad).
    value, uncertainty : ndarray, shape (C,)
        f_r (1/sr, uncalibrated) and its one-sigma uncertainty.
    gain_range : int
        Detector range of the first channel.
    flags : tuple of str
        Reading flags (``OVER``, ``BLIND``, ``UNSTABLE``, ``UNRESOLVED``, ``DARK``).
    time : float
        Instrument time at the start of the integration (s).
    retried : bool
        The facade had to recover from a fault to take it.
    """

    pose: Pose
    actual: tuple[float, ...]
    value: NDArray[np.float64]
    uncertainty: NDArray[np.float64]
    gain_range: int
    flags: tuple[str, ...]
    time: float
    retried: bool = False


@dataclass(frozen=True)
class CalibrationResult:
    """Per-channel factors from the reference standard (absolute f_r = factor x value).

    Attributes
    ----------
    factor, uncertainty : ndarray, shape (C,)
    reference : ndarray, shape (C,)
        The reference's known f_r (1/sr).
    readings : list of Measurement
        The readings of the reference.
    """

    factor: NDArray[np.float64]
    uncertainty: NDArray[np.float64]
    reference: NDArray[np.float64]
    readings: list[Measurement]


def calibration_factor(reference: ArrayLike, values: ArrayLike, sigmas: ArrayLike) -> tuple[NDArray, NDArray]:
    """Factor k = reference / (inverse-variance mean of the values), and its uncertainty.

    ``values`` and ``sigmas`` are ``(N, C)`` readings of the reference; ``reference`` ``(C,)``.
    Uncertainties are floored at 1e-9 of the largest value, so zero ones give equal weights.
    """
    v = np.atleast_2d(np.asarray(values, dtype=np.float64))
    floor = 1e-9 * np.max(np.abs(v), axis=0) + 1e-300  # a noise-free instrument reports σ = 0
    s = np.maximum(np.atleast_2d(sigmas), floor)
    w = 1.0 / s**2
    mean = np.sum(w * v, axis=0) / np.sum(w, axis=0)
    mean_u = 1.0 / np.sqrt(np.sum(w, axis=0))
    factor = np.asarray(reference, dtype=np.float64) / mean
    return factor, np.abs(factor) * mean_u / np.abs(mean)


class Gonioreflectometer:
    """The four-axis gonio-reflectometer: motion controller, detector and lamp.

    Parameters
    ----------
    motion, detector, lamp : driver instances
        Connected drivers (see :meth:`connect`).
    max_attempts : int
        Attempts per step before giving up with :class:`~gonio.errors.InstrumentError`.
    """

    def __init__(self, motion: MotionController, detector: Detector, lamp: Lamp, max_attempts: int = 6) -> None:
        self.motion, self.detector, self.lamp = motion, detector, lamp
        self.max_attempts = int(max_attempts)
        #: Recoveries done, by kind (for the summary and tests).
        self.recoveries: dict[str, int] = {}
        #: Channels read one filter-wheel position at a time (None: all at once, wheel open).
        self.sequential: int | None = None
        self._wheel_forward = True
        self._pose: Pose | None = None

    # -- lifecycle -------------------------------------------------------------------------
    @classmethod
    def connect(cls, urls: Mapping[str, str], *, timeout: float = 0.5, retries: int = 3,
                max_attempts: int = 6) -> "Gonioreflectometer":
        """Open the three devices at pyserial URLs ``{"motion": ..., "detector": ..., "lamp": ...}``.

        One URL may serve several devices (a daisy chain): each driver opens it.
        """
        missing = [d for d in DEVICES if d not in urls]
        if missing:
            raise InstrumentError(f"no port URL for {', '.join(missing)}; give one per device {DEVICES}")
        opened = []
        try:
            for kind, name in ((MotionController, "motion"), (Detector, "detector"), (Lamp, "lamp")):
                opened.append(kind(urls[name], timeout=timeout, retries=retries))
        except derr.DriverError as exc:
            for dev in opened:
                dev.close()
            raise InstrumentError(f"cannot open {name} at {urls[name]!r}: {exc}") from exc
        return cls(*opened, max_attempts=max_attempts)

    def close(self) -> None:
        """Close the shutter (best effort) and the three ports."""
        try:
            self.lamp.set_shutter(False)
        except derr.DriverError:
            pass
        for dev in (self.motion, self.detector, self.lamp):
            dev.close()

    def __enter__(self) -> "Gonioreflectometer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- set-up ----------------------------------------------------------------------------
    def home(self) -> None:
        """Clear latched motion faults and home all four axes (blocks until done)."""
        self.motion.clear_warnings()
        self.motion.home()

    def light(self) -> None:
        """Lamp on, shutter open, every channel through (clears a lamp reset)."""
        self.lamp.clear()
        self.lamp.set_output(True)
        self.lamp.set_shutter(True)
        self.lamp.set_channel(None)

    def configure(self, integration_time: float | None = None, gain_range: int | str = "auto",
                  sequential: int | None = None) -> None:
        """Detector settings (kept by the driver across detector resets).

        ``sequential = C`` reads the C channels one filter-wheel position at a time (a
        monochromatic detector, or readings too long for one line); None reads all at once.
        """
        if integration_time is not None:
            self.detector.set_integration_time(float(integration_time))
        self.detector.set_gain_range(gain_range)
        self.sequential = sequential

    def prepare(self, integration_time: float | None = None, gain_range: int | str = "auto",
                sequential: int | None = None) -> None:
        """:meth:`home`, :meth:`light` and :meth:`configure` in one call."""
        self._attempt("prepare", lambda: (self.home(), self.light(),
                                          self.configure(integration_time, gain_range, sequential)))

    def read_channels(self) -> object:
        """One reading of every channel at the present pose (driver :class:`drivers.Reading`).

        Sequentially, the wheel visits the channels in alternating order (serpentine), so
        consecutive poses share the wheel position between them.
        """
        if not self.sequential:
            return self.detector.read()
        order = range(self.sequential) if self._wheel_forward else range(self.sequential - 1, -1, -1)
        parts = {}
        for k in order:
            self.lamp.set_channel(k)
            parts[k] = self.detector.read()
        self._wheel_forward = not self._wheel_forward
        return _joined([parts[k] for k in range(self.sequential)], first=parts[order[0]])

    # -- motion and readings ---------------------------------------------------------------
    def move(self, pose: Sequence[float]) -> None:
        """Move the four axes to ``pose`` (θi, φi, θo, φo, rad) and wait until settled."""
        try:
            self.motion.move_to(dict(zip(AXES, (float(x) for x in pose))))
            self._pose = Pose.of(pose)
        except derr.RejectedError as exc:
            if exc.reason == "BADDATA":
                raise UnreachablePoseError(f"pose {tuple(np.degrees(pose).round(3))} deg refused: {exc}") from exc
            raise

    def measure(self) -> Measurement:
        """Read all channels at the present pose (no motion, no fault recovery)."""
        reading = self.read_channels()
        return _measurement(self._pose or Pose.of(reading.pose), reading, False)

    def measure_at(self, pose: Sequence[float]) -> Measurement:
        """Move to ``pose`` and read all channels, recovering from faults (module docstring)."""
        pose = Pose.of(pose)
        retried = False

        def once() -> Measurement:
            self.move(pose)
            reading = self.read_channels()
            if "DARK" in reading.flags:
                raise _Dark()
            return _measurement(pose, reading, retried)

        for attempt in range(self.max_attempts):
            try:
                return once()
            except UnreachablePoseError:
                raise
            except Exception as exc:  # noqa: BLE001 - classified by _recover, re-raised if unknown
                if attempt == self.max_attempts - 1 or not self._try_recover(exc):
                    raise InstrumentError(f"measuring at {pose} failed after {attempt + 1} attempt(s): {exc}") from exc
                retried = True
        raise AssertionError("unreachable")  # pragma: no cover

    def calibrate(self, reference: ArrayLike, poses: ArrayLike, repeats: int = 2,
                  exchange: Callable[[bool], None] | None = None) -> CalibrationResult:
        """Measure the reference standard and return per-channel factors.

        Parameters
        ----------
        reference : array_like, shape (C,) or scalar
            The reference's f_r (1/sr), e.g. ρ/π of a Spectralon panel.
        poses : array_like, shape (N, 4)
            Calibration poses (rad), e.g. 0°/45° geometries.
        repeats : int
            Readings per pose.
        exchange : callable, optional
            ``exchange(True)`` puts the reference in the beam, ``exchange(False)`` the sample
            back (a sample changer, or a prompt to the operator); None: the reference is
            already mounted.
        """
        rows = np.repeat(np.asarray(poses, dtype=np.float64).reshape(-1, 4), int(repeats), axis=0)
        if exchange is not None:
            exchange(True)
        try:
            readings = [self.measure_at(p) for p in rows]
        finally:
            if exchange is not None:
                exchange(False)
        values = np.array([m.value for m in readings])
        sigmas = np.array([m.uncertainty for m in readings])
        ref = np.broadcast_to(np.asarray(reference, dtype=np.float64), values.shape[1:])
        factor, unc = calibration_factor(ref, values, sigmas)
        return CalibrationResult(factor, unc, np.array(ref), readings)

    # -- recovery --------------------------------------------------------------------------
    def _count(self, kind: str) -> None:
        self.recoveries[kind] = self.recoveries.get(kind, 0) + 1

    def _recover(self, exc: Exception) -> bool:
        """Bring the instrument back after ``exc``; False when it is not recoverable."""
        if isinstance(exc, _REHOME):
            self._count(type(exc).__name__)
            self.home()
        elif isinstance(exc, derr.DeviceResetError) or isinstance(exc, _Dark):
            self._count("lamp_reset")
            self.light()
        elif isinstance(exc, derr.SaturationError):
            self._count("saturated")
            self.detector.set_gain_range("auto")
        elif isinstance(exc, derr.DeviceFaultError):
            self._count("driver_fault")
            self.motion.reset()
            self.home()
        elif isinstance(exc, (derr.DriverTimeoutError, derr.ConnectionLostError, derr.BusyError,
                              derr.ProtocolError, derr.RejectedError)):
            self._count(type(exc).__name__)
        else:
            return False
        return True

    def _try_recover(self, exc: Exception) -> bool:
        """:meth:`_recover`; a recovery step that itself fails on the line counts as done
        (the next attempt starts over and recovers again)."""
        try:
            return self._recover(exc)
        except derr.DriverError as again:
            self._count(f"recovery {type(again).__name__}")
            return True

    def _attempt(self, what: str, action: Callable[[], object]) -> None:
        for attempt in range(self.max_attempts):
            try:
                action()
                return
            except Exception as exc:  # noqa: BLE001
                if attempt == self.max_attempts - 1 or not self._try_recover(exc):
                    raise InstrumentError(f"{what} failed after {attempt + 1} attempt(s): {exc}") from exc


class _Dark(Exception):
    """A reading came back dark: the lamp is off (it reset)."""


def _joined(parts: list, first) -> object:
    """One all-channel reading from single-channel readings (in channel order); the pose and
    time are those of the first one taken."""
    fields = dict(value=tuple(p.value[0] for p in parts), uncertainty=tuple(p.uncertainty[0] for p in parts),
                  gain_range=tuple(p.gain_range[0] for p in parts),
                  flags=tuple(sorted({f for p in parts for f in p.flags})))
    if hasattr(first, "_replace"):  # drivers.Reading is a NamedTuple
        return first._replace(**fields)
    from dataclasses import replace

    return replace(first, **fields)


def _measurement(pose: Pose, reading, retried: bool) -> Measurement:
    return Measurement(
        pose=pose, actual=tuple(reading.pose), value=np.asarray(reading.value, dtype=np.float64),
        uncertainty=np.asarray(reading.uncertainty, dtype=np.float64), gain_range=int(reading.gain_range[0]),
        flags=tuple(reading.flags), time=float(reading.time), retried=retried,
    )


__all__ = ["Gonioreflectometer", "Measurement", "CalibrationResult", "calibration_factor", "DEVICES"]
