"""The light path: the lamp (output, shutter, filter wheel) and the detector that reads it."""

from __future__ import annotations

from drivers import Detector, Lamp
from drivers import errors as derr
from gonio.instrument.readings import joined


class Optics:
    """Lamp and detector, read all channels at once or one filter-wheel position at a time.

    Parameters
    ----------
    detector, lamp : driver instances
        The connected drivers.

    Attributes
    ----------
    sequential : int or None
        Channels read one filter-wheel position at a time (None: all at once, wheel open).
    """

    def __init__(self, detector: Detector, lamp: Lamp) -> None:
        self.detector, self.lamp = detector, lamp
        self.sequential: int | None = None
        self._wheel_forward = True

    def light(self) -> None:
        """Lamp on, shutter open, every channel through (clears a lamp reset)."""
        self.lamp.clear()
        self.lamp.set_output(True)
        self.lamp.set_shutter(True)
        self.lamp.set_channel(None)

    def configure(self, integration_time: float | None = None, gain_range: int | str = "auto",
                  sequential: int | None = None) -> None:
        """Detector settings (kept by the driver across detector resets); see
        :meth:`gonio.instrument.Gonioreflectometer.configure`."""
        if integration_time is not None:
            self.detector.set_integration_time(float(integration_time))
        self.detector.set_gain_range(gain_range)
        self.sequential = sequential

    def auto_range(self) -> None:
        """Put the detector back in auto-range (after a saturated reading)."""
        self.detector.set_gain_range("auto")

    def read(self) -> object:
        """One reading of every channel (driver :class:`drivers.Reading`).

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
        return joined([parts[k] for k in range(self.sequential)], first=parts[order[0]])

    def shutter_closed(self) -> None:
        """Close the shutter, best effort (the line may be gone)."""
        try:
            self.lamp.set_shutter(False)
        except derr.DriverError:
            pass


__all__ = ["Optics"]
