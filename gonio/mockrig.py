"""The embedded mock: the simulated instrument's firmware on ptys, for campaigns with no hardware.

This is the only module of the acquisition layer that knows the simulation.
:func:`start_mock` serves :func:`drivers.mock.serve` firmware bound to a
:class:`sim.instrument.VirtualInstrument` measuring ``sample``; the campaign then connects a
:class:`gonio.instrument.Gonioreflectometer` to :attr:`MockRig.urls` exactly as it would to
``/dev/ttyUSB0``.  :func:`mock_gonioreflectometer` does both in one ``with``.
:meth:`MockRig.exchange` is the rig's sample changer (it mounts the
Spectralon reference for calibration) and :meth:`MockRig.reference_fr` the reference's f_r
at the instrument's channel wavelengths.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Iterator, Mapping

import numpy as np
from numpy.typing import NDArray

from drivers.mock import MockServer, serve
from sim.instrument import CALIBRATION_POSES, InstrumentConfig, spectralon_reference


@dataclass
class MockRig:
    """A running embedded mock; close it (or use ``with``) to stop its thread and ptys."""

    server: MockServer
    _sample: Any = field(default=None, repr=False)

    @property
    def urls(self) -> dict[str, str]:
        """pty path per device (``motion``, ``detector``, ``lamp``)."""
        return {name: self.server.ports[name] for name in ("motion", "detector", "lamp")}

    @property
    def instrument(self) -> Any:
        """The simulated instrument behind the firmware."""
        return self.server.instrument

    def reference_fr(self) -> NDArray[np.float64]:
        """f_r (1/sr) of the Spectralon reference at each channel's wavelength, shape (C,)."""
        return spectralon_reference(self.instrument.channel_wavelengths).albedo / math.pi

    def exchange(self, reference: bool) -> None:
        """Mount the reference (True) or put the sample back (False)."""
        with self.server.lock:
            inst = self.instrument
            if reference:
                self._sample = inst.sample
                inst.sample = spectralon_reference(inst.channel_wavelengths)
            elif self._sample is not None:
                inst.sample, self._sample = self._sample, None

    def close(self) -> None:
        """Stop serving (idempotent)."""
        self.server.close()

    def __enter__(self) -> "MockRig":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def start_mock(sample: Any, *, seed: int = 0, time_scale: float = 0.0, ideal: bool = False,
               faults: Mapping[str, Any] | None = None, baudrate: int | None = None,
               config: InstrumentConfig | None = None) -> MockRig:
    """Serve the three devices of a simulated instrument measuring ``sample`` on ptys.

    Parameters
    ----------
    sample : object with ``eval(wi, wo)``
        The sample under test (any :mod:`sim.brdf` model or table).
    seed : int
        Instrument noise seed.
    time_scale : float
        Instrument seconds per wall second (0 = instant).
    ideal : bool
        Use :meth:`sim.instrument.InstrumentConfig.ideal` (no noise, drift, backlash).
    faults : dict, optional
        Fault injection per device, as :func:`drivers.mock.serve` takes it.
    baudrate : int, optional
        Emulated line speed.
    config : InstrumentConfig, optional
        The instrument (default :func:`instrument_config` of ``ideal``).
    """
    config = config or instrument_config(ideal)
    warm_up(sample, config)
    server = serve(sample, config=config, seed=seed, time_scale=time_scale, faults=faults, baudrate=baudrate)
    return MockRig(server)


@contextmanager
def mock_gonioreflectometer(sample: Any = None, *, timeout: float = 0.5, retries: int = 3,
                            **mock_options: Any) -> Iterator[tuple[Any, MockRig]]:
    """A :class:`~gonio.instrument.Gonioreflectometer` connected to a fresh embedded mock.

    ``with mock_gonioreflectometer(sample) as (gonio, rig): gonio.prepare(); ...``; the
    sample defaults to a Lambertian of albedo 0.5, ``mock_options`` go to :func:`start_mock`.
    Both are closed on exit.
    """
    from gonio.instrument import Gonioreflectometer
    from sim.brdf import Lambertian

    with start_mock(sample if sample is not None else Lambertian(0.5), **mock_options) as rig:
        with Gonioreflectometer.connect(rig.urls, timeout=timeout, retries=retries) as gonio:
            yield gonio, rig


def warm_up(sample: Any, config: InstrumentConfig) -> None:
    """Take one reading of ``sample`` on a throwaway instrument, so that the kernels are
    compiled before the firmware serves (a first-reading compile would time out requests)."""
    from sim.instrument import VirtualInstrument

    inst = VirtualInstrument(sample, config=config)
    inst.home()
    inst.wait()
    inst.set_lamp(True)
    inst.set_shutter(True)
    inst.measure()


def instrument_config(ideal: bool = False, divergence_deg: float = 0.0,
                      aperture_deg: float = 0.0) -> InstrumentConfig:
    """The configuration :func:`start_mock` uses: the default instrument (or the ideal one),
    with the beam divergence and the detector's aperture half-angle (deg) replaced where
    given (> 0).  A narrower aperture smears less and collects less light: the detector's
    signal falls as its solid angle, so the same noise needs a longer integration."""
    config = InstrumentConfig.ideal() if ideal else InstrumentConfig()
    if divergence_deg or aperture_deg:
        beam = math.radians(divergence_deg) if divergence_deg else config.source.divergence
        aperture = math.radians(aperture_deg) if aperture_deg else config.detector.aperture_half_angle
        config = config.with_cones(beam, aperture)
    return config


def mock_config(mock: Mapping[str, Any]) -> InstrumentConfig:
    """The configuration of a campaign's ``[instrument.mock]`` table (``ideal``, ``divergence_deg``,
    ``aperture_deg``)."""
    return instrument_config(bool(mock.get("ideal", False)), float(mock.get("divergence_deg", 0.0)),
                             float(mock.get("aperture_deg", 0.0)))


__all__ = ["MockRig", "start_mock", "mock_gonioreflectometer", "instrument_config", "mock_config", "warm_up",
           "CALIBRATION_POSES"]
