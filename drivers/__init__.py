"""Serial-protocol layer: framing, transports, device drivers and mock firmware on ptys.

`drivers` may import `sim` (the mock firmware measures a simulated sample), nothing else.
The wire protocol is specified in ``docs/protocol.md``; :mod:`drivers.protocol` encodes and
decodes it, :mod:`drivers.transport` carries lines over any pyserial URL, and
:class:`MotionController`, :class:`Detector` and :class:`Lamp` are the device drivers.
:mod:`drivers.mock` serves firmware for all three on pseudo-terminals.
"""

from drivers.detector import Detector, Reading
from drivers.errors import (
    BusyError,
    ChecksumError,
    ConnectionLostError,
    DeviceFaultError,
    DeviceResetError,
    DriverError,
    DriverTimeoutError,
    LimitError,
    NotHomedError,
    ProtocolError,
    RejectedError,
    SaturationError,
    StallError,
)
from drivers.lamp import Lamp
from drivers.motion import AXES, MotionController, MotionStatus

__all__ = [
    "AXES", "MotionController", "MotionStatus", "Detector", "Reading", "Lamp",
    "DriverError", "ProtocolError", "ChecksumError", "DriverTimeoutError", "ConnectionLostError",
    "RejectedError", "BusyError", "NotHomedError", "DeviceFaultError", "StallError", "LimitError",
    "DeviceResetError", "SaturationError",
]
