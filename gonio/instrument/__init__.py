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

Modules: :mod:`~gonio.instrument.facade` (:class:`Gonioreflectometer`: connection and the
campaign's calls), :mod:`~gonio.instrument.stages` (the four axes and the pose they were
sent to), :mod:`~gonio.instrument.optics` (lamp and detector, the filter wheel),
:mod:`~gonio.instrument.recovery` (bounded retries with repair),
:mod:`~gonio.instrument.calibration` (the reference standard) and
:mod:`~gonio.instrument.readings` (:class:`Measurement`).

Imports: ``drivers``, and of ``gonio`` only :mod:`gonio.poses` and :mod:`gonio.errors`;
never ``sim`` or ``tables`` (the facade must run real hardware).
"""

from gonio.instrument.calibration import CalibrationResult, calibration_factor
from gonio.instrument.facade import DEVICES, Gonioreflectometer
from gonio.instrument.readings import Measurement

__all__ = ["Gonioreflectometer", "Measurement", "CalibrationResult", "calibration_factor", "DEVICES"]
