"""Serial-protocol layer: framing, transports, device drivers and mock firmware on ptys.

`drivers` may import `sim` (the mock firmware measures a simulated sample), nothing else.
"""

from drivers.errors import DriverError

__all__ = ["DriverError"]
