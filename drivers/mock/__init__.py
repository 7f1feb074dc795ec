"""Mock firmware for the motion controller, detector and lamp, served on ptys."""

from drivers.mock.echo import EchoPort
from drivers.mock.faults import FaultConfig, FaultInjector

__all__ = ["EchoPort", "FaultConfig", "FaultInjector"]
