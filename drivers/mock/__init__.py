"""Mock firmware for the motion controller, detector and lamp, served on ptys.

:func:`serve` builds one :class:`sim.instrument.VirtualInstrument` around a sample, binds
the three firmwares to it and serves them on pty pairs (and optionally TCP) until closed::

    with drivers.mock.serve(sim.brdf.Lambertian(0.5)) as server:
        motion = drivers.MotionController(server.ports["motion"])
"""

from __future__ import annotations

from typing import Any, Mapping

from drivers.errors import DriverError
from drivers.mock.echo import EchoPort
from drivers.mock.faults import FaultConfig, FaultInjector
from drivers.mock.firmware import Firmware, VirtualClock
from drivers.mock.server import MockServer

#: Device name -> default address.
ADDRESSES = {"motion": 1, "detector": 2, "lamp": 3}


def _fault_config(spec: FaultConfig | Mapping[str, float] | None, name: str) -> FaultConfig:
    if spec is None:
        return FaultConfig()
    if isinstance(spec, FaultConfig):
        return spec
    if isinstance(spec, Mapping):
        return FaultConfig.from_dict(dict(spec))
    raise DriverError(f"faults for {name} must be a FaultConfig or a dict, not {type(spec).__name__}")


def build_firmwares(
    instrument: Any, time_scale: float = 0.0, faults: Mapping[str, Any] | None = None
) -> list[Firmware]:
    """The three firmwares bound to ``instrument`` through one virtual clock."""
    from drivers.mock.detector import DetectorFirmware
    from drivers.mock.lamp import LampFirmware
    from drivers.mock.motion import MotionFirmware

    faults = dict(faults or {})
    unknown = set(faults) - set(ADDRESSES)
    if unknown:
        raise DriverError(f"faults for unknown devices {sorted(unknown)}; devices: {sorted(ADDRESSES)}")
    clock = VirtualClock(instrument, time_scale)
    kinds = {"motion": MotionFirmware, "detector": DetectorFirmware, "lamp": LampFirmware}
    return [
        kind(ADDRESSES[name], clock, FaultInjector(_fault_config(faults.get(name), name)))
        for name, kind in kinds.items()
    ]


def serve(
    sample: Any = None,
    *,
    instrument: Any = None,
    config: Any = None,
    seed: int = 0,
    time_scale: float = 0.0,
    baudrate: int | None = None,
    faults: Mapping[str, Any] | None = None,
    tcp: bool = False,
    host: str = "127.0.0.1",
    tcp_ports: dict[str, int] | None = None,
    chain: bool = False,
) -> MockServer:
    """Serve the motion controller, detector and lamp of one simulated instrument.

    Parameters
    ----------
    sample : object with ``eval(wi, wo)``, optional
        The sample under test (default: a Lambertian of albedo 0.5).
    instrument : VirtualInstrument, optional
        Use this instrument instead of building one from ``sample``, ``config``, ``seed``.
    config : sim.instrument.InstrumentConfig, optional
        Instrument configuration (default: the instrument's default).
    seed : int
        Instrument noise seed.
    time_scale : float
        Instrument seconds per wall second: 0 = instant, 1 = real time.
    baudrate : int, optional
        Emulate a line of this speed (per-byte delays); None = memory speed.
    faults : dict, optional
        Device name (``motion``, ``detector``, ``lamp``) -> :class:`FaultConfig` or dict.
    tcp : bool
        Also listen on TCP (``host``, 127.0.0.1 by default), one port per device.
    host : str
        TCP bind address.
    tcp_ports : dict, optional
        Fixed TCP ports per device name.
    chain : bool
        Also serve all three devices daisy-chained on one pty, ``ports["chain"]``.

    Returns
    -------
    MockServer
        Running; ``.ports`` maps device names to pty paths, ``.urls`` adds ``socket://``
        URLs; close it (or use it as a context manager) to stop.
    """
    if instrument is None:
        from sim.instrument import VirtualInstrument

        if sample is None:
            from sim.brdf import Lambertian

            sample = Lambertian(0.5)
        instrument = VirtualInstrument(sample, config=config, seed=seed)
    from drivers.mock import simapi

    simapi.warm_kernels(instrument)  # compile before a client's first, short-timeout command
    server = MockServer(build_firmwares(instrument, time_scale, faults), baudrate, tcp, host, tcp_ports, chain)
    server.instrument = instrument
    return server


__all__ = ["ADDRESSES", "EchoPort", "FaultConfig", "FaultInjector", "MockServer", "build_firmwares", "serve"]
