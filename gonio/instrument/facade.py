"""The facade a campaign drives: :class:`Gonioreflectometer`, one instrument over three devices.

It owns the connection (:meth:`Gonioreflectometer.connect`, :meth:`~Gonioreflectometer.close`)
and composes the parts: :class:`~gonio.instrument.stages.Stages` (the four axes and the pose
they were sent to), :class:`~gonio.instrument.optics.Optics` (lamp and detector),
:class:`~gonio.instrument.recovery.Recovery` (bounded retries with repair) and
:func:`~gonio.instrument.calibration.calibrate`.
"""

from __future__ import annotations

from typing import Callable, Mapping, Sequence

from numpy.typing import ArrayLike

from drivers import Detector, Lamp, MotionController
from drivers import errors as derr
from gonio.errors import InstrumentError, UnreachablePoseError
from gonio.instrument.calibration import CalibrationResult, calibrate
from gonio.instrument.optics import Optics
from gonio.instrument.readings import Measurement, measurement
from gonio.instrument.recovery import Dark, Recovery
from gonio.instrument.stages import Stages
from gonio.poses import Pose

DEVICES = ("motion", "detector", "lamp")


class Gonioreflectometer:
    """The four-axis gonio-reflectometer: motion controller, detector and lamp.

    Parameters
    ----------
    motion, detector, lamp : driver instances
        Connected drivers (see :meth:`connect`).
    max_attempts : int
        Attempts per step before giving up with :class:`~gonio.errors.InstrumentError`.

    Attributes
    ----------
    stages : Stages
        The four axes (:attr:`motion` their controller).
    optics : Optics
        Lamp and detector (:attr:`lamp`, :attr:`detector`).
    recovery : Recovery
        Retries and repairs; :attr:`recoveries` counts them by kind.
    """

    def __init__(self, motion: MotionController, detector: Detector, lamp: Lamp, max_attempts: int = 6) -> None:
        self.stages = Stages(motion)
        self.optics = Optics(detector, lamp)
        self.recovery = Recovery(self.stages, self.optics, max_attempts)

    @property
    def motion(self) -> MotionController:
        """The motion controller's driver."""
        return self.stages.motion

    @property
    def detector(self) -> Detector:
        """The detector's driver."""
        return self.optics.detector

    @property
    def lamp(self) -> Lamp:
        """The lamp's driver."""
        return self.optics.lamp

    @property
    def max_attempts(self) -> int:
        """Attempts per step (:class:`~gonio.instrument.recovery.Recovery`)."""
        return self.recovery.max_attempts

    @property
    def recoveries(self) -> dict[str, int]:
        """Recoveries done, by kind (for the summary and tests)."""
        return self.recovery.counts

    @property
    def sequential(self) -> int | None:
        """Channels read one filter-wheel position at a time (None: all at once, wheel open)."""
        return self.optics.sequential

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
        self.optics.shutter_closed()
        for dev in (self.motion, self.detector, self.lamp):
            dev.close()

    def __enter__(self) -> "Gonioreflectometer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- set-up ----------------------------------------------------------------------------
    def home(self) -> None:
        """Clear latched motion faults and home all four axes (blocks until done)."""
        self.stages.home()

    def light(self) -> None:
        """Lamp on, shutter open, every channel through (clears a lamp reset)."""
        self.optics.light()

    def configure(self, integration_time: float | None = None, gain_range: int | str = "auto",
                  sequential: int | None = None) -> None:
        """Detector settings (kept by the driver across detector resets).

        ``sequential = C`` reads the C channels one filter-wheel position at a time (a
        monochromatic detector, or readings too long for one line); None reads all at once.
        """
        self.optics.configure(integration_time, gain_range, sequential)

    def prepare(self, integration_time: float | None = None, gain_range: int | str = "auto",
                sequential: int | None = None) -> None:
        """:meth:`home`, :meth:`light` and :meth:`configure` in one call."""
        self.recovery.run("prepare", lambda retried: (self.home(), self.light(),
                                                      self.configure(integration_time, gain_range, sequential)))

    def read_channels(self) -> object:
        """One reading of every channel at the present pose (driver :class:`drivers.Reading`).

        Sequentially, the wheel visits the channels in alternating order (serpentine), so
        consecutive poses share the wheel position between them.
        """
        return self.optics.read()

    # -- motion and readings ---------------------------------------------------------------
    def move(self, pose: Sequence[float]) -> None:
        """Move the four axes to ``pose`` (θi, φi, θo, φo, rad) and wait until settled."""
        self.stages.move(pose)

    def measure(self) -> Measurement:
        """Read all channels at the present pose (no motion, no fault recovery)."""
        reading = self.read_channels()
        return measurement(self.stages.pose or Pose.of(reading.pose), reading, False)

    def measure_at(self, pose: Sequence[float]) -> Measurement:
        """Move to ``pose`` and read all channels, recovering from faults (:mod:`gonio.instrument`)."""
        pose = Pose.of(pose)

        def once(retried: bool) -> Measurement:
            self.move(pose)
            reading = self.read_channels()
            if "DARK" in reading.flags:
                raise Dark()
            return measurement(pose, reading, retried)

        return self.recovery.run(f"measuring at {pose}", once, passthrough=(UnreachablePoseError,))

    def calibrate(self, reference: ArrayLike, poses: ArrayLike, repeats: int = 2,
                  exchange: Callable[[bool], None] | None = None) -> CalibrationResult:
        """Measure the reference standard and return per-channel factors
        (:func:`gonio.instrument.calibration.calibrate` through :meth:`measure_at`).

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
            back; None: the reference is already mounted.
        """
        return calibrate(self.measure_at, reference, poses, repeats, exchange)


__all__ = ["Gonioreflectometer", "DEVICES"]
