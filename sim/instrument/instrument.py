"""The virtual four-axis gonio-reflectometer (see the package docstring for the contract)."""

from __future__ import annotations

import math
from numbers import Real
from typing import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from sim.errors import ParameterError
from sim.instrument.config import AXES, InstrumentConfig
from sim.instrument.cubature import cone_average, delta_average
from sim.instrument.errors import NotHomedError, SettingError, TimeValueError
from sim.instrument.geometry import as_poses, require_reachable, sample_directions, tilt_matrix
from sim.instrument.reading import Reading, Readings
from sim.instrument import readout as ro
from sim.instrument.rng import STREAM_SETUP, poisson, uniform
from sim.instrument.stages import StageSet
from sim.instrument.spectral import channel_figures


def _check_sample(sample: object) -> int:
    for attr in ("eval", "channels", "is_delta"):
        if not hasattr(sample, attr):
            raise ParameterError(f"sample must have eval(wi, wo), channels and is_delta; {sample!r} lacks {attr!r}")
    channels = sample.channels
    if isinstance(channels, bool) or not isinstance(channels, (int, np.integer)) or channels < 1:
        raise ParameterError(f"sample.channels must be a positive int; got {channels!r}")
    if sample.is_delta and not (hasattr(sample, "reflectance") and hasattr(sample, "specular_direction")):
        raise ParameterError("a delta sample (is_delta=True) needs reflectance(wi) and specular_direction(wi)")
    return int(channels)


class VirtualInstrument:
    """A simulated gonio-reflectometer measuring ``sample`` (any object with ``eval``).

    Parameters
    ----------
    sample : object
        ``eval(wi, wo) -> (..., C)`` f_r in 1/sr, ``channels`` (C), ``is_delta``; delta
        samples also ``reflectance(wi)`` and ``specular_direction(wi)``.
    config : InstrumentConfig, optional
        Default :class:`InstrumentConfig()`.
    seed : int
        Seed of every random figure (stage errors, noise, the start position, the drift
        phase); the same seed and commands reproduce every value bit for bit.
    """

    def __init__(self, sample: object, config: InstrumentConfig | None = None, seed: int = 0) -> None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ParameterError(f"seed must be a non-negative int; got {seed!r}")
        self.config = config if config is not None else InstrumentConfig()
        self.seed = int(seed)
        self.channels = _check_sample(sample)
        self._sample = sample
        self._figures = channel_figures(self.config, self.channels, getattr(sample, "wavelengths_nm", None))
        self._stages = StageSet(self.config, self.seed)
        self._rotation = tilt_matrix(self.config.sample_tilt, self.config.sample_tilt_azimuth)
        self._now = 0.0
        self._lamp, self._t_on, self._shutter = False, 0.0, False
        self._channel: int | None = None
        self._integration = self.config.detector.integration_time
        self._fixed_range = -1
        self._ranges = np.zeros(self.channels, dtype=np.int64)
        self._full_scales = np.array([self.config.detector.full_scale(r) for r in range(self.config.detector.n_ranges)])
        self._serial = 0
        self._monitor_serial = 0
        self._phase = 2.0 * math.pi * uniform(self.seed, STREAM_SETUP, 100)

    # --- sample and clock ----------------------------------------------------------------
    @property
    def sample(self) -> object:
        """The object being measured; assign to exchange it (same channel count)."""
        return self._sample

    @sample.setter
    def sample(self, sample: object) -> None:
        if _check_sample(sample) != self.channels:
            raise ParameterError(f"the new sample has {sample.channels} channels; the source has {self.channels}")
        self._sample = sample

    @property
    def channel_wavelengths(self) -> np.ndarray:
        """Centre wavelength of each source channel (nm), shape (C,)."""
        return self._figures["wavelengths_nm"].copy()

    @property
    def now(self) -> float:
        """Instrument time (s)."""
        return self._now

    def advance(self, dt: float) -> None:
        """Let ``dt`` >= 0 seconds of instrument time pass."""
        if isinstance(dt, bool) or not (isinstance(dt, Real) and math.isfinite(dt) and dt >= 0.0):
            raise TimeValueError("dt", dt, "finite and >= 0")
        self._now += float(dt)

    # --- motion --------------------------------------------------------------------------
    @property
    def homed(self) -> dict[str, bool]:
        return {a: bool(h) for a, h in zip(AXES, self._stages.homed)}

    def home(self, axes: Sequence[str] | None = None) -> float:
        """Start homing ``axes`` (default all) concurrently; return the duration (s)."""
        index = [self._axis_index(a) for a in (axes if axes is not None else AXES)]
        return self._stages.home(index, self._now)

    def move_to(self, targets: Mapping[str, float]) -> float:
        """Start a concurrent move; return its duration (s) without the settling time.

        Raises :class:`LimitError`, :class:`NotHomedError`, :class:`BusyError`,
        :class:`DriverFaultError` or :class:`UnreachablePoseError` (the end pose) before
        anything moves.
        """
        target, mask = self._stages.motor.copy(), np.zeros(4, dtype=bool)
        for name, value in targets.items():
            a = self._axis_index(name)
            target[a], mask[a] = float(value), True
        self._stages.check_targets(target, mask, self._now)
        require_reachable(target, self.config)
        return self._stages.move(target, self._now)

    def is_busy(self) -> bool:
        """True while an axis is moving or settling at :attr:`now`."""
        return self._stages.ready_time() > self._now

    def wait(self) -> float:
        """Advance the clock to the end of the motion and settling; return the time waited."""
        waited = max(self._stages.ready_time() - self._now, 0.0)
        self._now = max(self._now, self._stages.ready_time())
        return waited

    def stop(self) -> None:
        """Halt all axes where they are."""
        self._stages.stop(self._now)

    def positions(self) -> dict[str, float]:
        """Encoder positions at :attr:`now` (rad)."""
        enc = self._stages.encode(self._stages.load_at(self._now))
        return {a: float(x) for a, x in zip(AXES, enc)}

    def warnings(self) -> set[str]:
        """Active flags: "not_homed", "stalled", "limit", "driver_fault"."""
        return self._stages.warnings(self._now)

    def clear_warnings(self) -> None:
        """Acknowledge the "stalled" and "limit" events."""
        self._stages.events.clear()

    def reset(self) -> None:
        """Device reset: stops, forgets homing and faults, restores the detector defaults."""
        self._stages.reset(self._now)
        self._fixed_range = -1
        self._integration = self.config.detector.integration_time

    def inject_stall(self, axis: str, fraction: float = 0.5) -> None:
        """Make the next move of ``axis`` stall after ``fraction`` of its distance."""
        self._arm(axis, "stalled", fraction)

    def inject_limit_hit(self, axis: str, fraction: float = 0.5) -> None:
        """Make the next move of ``axis`` hit a limit switch after ``fraction`` of its distance."""
        self._arm(axis, "limit", fraction)

    def inject_driver_fault(self, axis: str) -> None:
        """Put the driver of ``axis`` in a fault state (cleared by :meth:`reset`)."""
        self._stages.faulted.add(self._axis_index(axis))

    def _arm(self, axis: str, kind: str, fraction: float) -> None:
        if isinstance(fraction, bool) or not (isinstance(fraction, Real) and 0.0 <= fraction < 1.0):
            raise ParameterError(f"fraction must lie in [0, 1); got {fraction!r}")
        self._stages.armed[self._axis_index(axis)] = (kind, float(fraction))

    @staticmethod
    def _axis_index(name: str) -> int:
        if name not in AXES:
            raise ParameterError(f"unknown axis {name!r}; the axes are {AXES}")
        return AXES.index(name)

    # --- source and detector settings ----------------------------------------------------
    def set_lamp(self, on: bool) -> None:
        """Switch the lamp; the warm-up starts when it is switched on."""
        self._now += self.config.source.lamp_time
        if bool(on) and not self._lamp:
            self._t_on = self._now
        self._lamp = bool(on)

    def set_shutter(self, open_: bool) -> None:
        """Open or close the shutter (the monitor sees the lamp either way)."""
        self._now += self.config.source.shutter_time
        self._shutter = bool(open_)

    def set_channel(self, channel: int | str | None) -> None:
        """Select one filter-wheel channel, or None / "all" for all channels at once.

        The wheel has C filter slots and one open slot; each slot step takes
        ``SourceConfig.filter_step_time`` (the wheel turns the shorter way).
        """
        channel = None if channel == "all" else channel
        if channel is not None and (isinstance(channel, bool) or not isinstance(channel, (int, np.integer))
                                    or not 0 <= channel < self.channels):
            raise SettingError(f"channel must be None or an int in [0, {self.channels - 1}]; got {channel!r}")
        slots = self.channels + 1
        here = self.channels if self._channel is None else self._channel
        there = self.channels if channel is None else int(channel)
        steps = min((there - here) % slots, (here - there) % slots)
        self._now += steps * self.config.source.filter_step_time
        self._channel = None if channel is None else int(channel)

    def set_integration_time(self, seconds: float) -> None:
        """Set the detector integration time (s), within 1e-5 .. 100 s."""
        if isinstance(seconds, bool) or not (isinstance(seconds, Real) and math.isfinite(seconds) and 1e-5 <= seconds <= 100.0):
            raise TimeValueError("integration_time", seconds, "in [1e-05, 100]")
        self._integration = float(seconds)

    def set_gain_range(self, gain_range: int | str) -> None:
        """Fix the current range (0 = least sensitive) or pass "auto"."""
        n = self.config.detector.n_ranges
        if gain_range == "auto":
            self._fixed_range = -1
            return
        if isinstance(gain_range, bool) or not isinstance(gain_range, (int, np.integer)) or not 0 <= gain_range < n:
            raise SettingError(f"gain range must be 'auto' or an int in [0, {n - 1}]; got {gain_range!r}")
        steps = int(np.max(np.abs(self._ranges - gain_range)))
        self._now += steps * self.config.detector.range_change_time
        self._fixed_range = int(gain_range)
        self._ranges[:] = gain_range

    def monitor(self) -> np.ndarray:
        """Monitor photodiode current per selected channel (A), with shot noise."""
        src = self.config.source
        t = self._now + 0.5 * src.monitor_integration
        level = ro.source_factor(t, self._params())[0] if self._lamp else 0.0
        out = []
        for c in self._selected():
            mean = self._figures["monitor"][c] * level * src.monitor_integration / ro.ELEMENTARY_CHARGE
            noisy = poisson(mean, self.seed, STREAM_SETUP, 1_000_000 + self._monitor_serial * self.channels + c)
            out.append(noisy * ro.ELEMENTARY_CHARGE / src.monitor_integration if self.config.detector.shot_noise else
                       mean * ro.ELEMENTARY_CHARGE / src.monitor_integration)
        self._monitor_serial += 1
        self._now += src.monitor_integration
        return np.array(out)

    def _selected(self) -> tuple[int, ...]:
        return tuple(range(self.channels)) if self._channel is None else (self._channel,)

    # --- measurement ---------------------------------------------------------------------
    def measure(self, integrate: bool = True) -> Reading:
        """Take one reading at the current stage positions (see :class:`Reading`).

        ``integrate=False`` skips the cone cubature (centre point only; delta samples are
        always measured by their beam/aperture overlap).  A reading while an axis moves or
        settles, or while the lamp warms up, is flagged "unstable".
        """
        self._require_homed("measure")
        load = self._stages.load_at(self._now)[None, :]
        flags = np.array([ro.FLAG_UNSTABLE if self.is_busy() else 0], dtype=np.int64)
        batch = self._acquire(load, self._stages.encode(load), np.zeros(1), flags, integrate)
        return batch.reading(0, self._selected())

    def measure_batch(self, poses: ArrayLike, integrate: bool = True) -> Readings:
        """Move to each pose, wait, and measure all channels: ``(N, 4)`` poses -> N readings.

        Gives the same values, timestamps and final state as the loop
        ``move_to(pose); wait(); measure()`` with the same seed (channel selection aside:
        all channels are returned).  Every pose is validated before anything moves.
        """
        targets = np.ascontiguousarray(as_poses(poses).reshape(-1, 4))
        if targets.shape[0] == 0:
            raise ParameterError("measure_batch needs at least one pose; got an empty array")
        self._require_homed("measure")
        self._stages.check_targets(targets, np.ones(4, dtype=bool), self._now)
        require_reachable(targets, self.config)
        if self._stages.armed:
            return self._batch_by_steps(targets, integrate)
        load, delay = self._stages.run_batch(targets)
        flags = np.zeros(targets.shape[0], dtype=np.int64)
        batch = self._acquire(load, self._stages.encode(load), delay, flags, integrate)
        self._stages.rest_at(load[-1], self._now)
        return batch

    def _batch_by_steps(self, targets: np.ndarray, integrate: bool) -> Readings:
        """The batch as single commands (used when a fault is armed)."""
        parts = []
        for row in targets:
            self.move_to(dict(zip(AXES, row)))
            self.wait()
            self._require_homed("measure")
            load = self._stages.load_at(self._now)[None, :]
            parts.append(self._acquire(load, self._stages.encode(load), np.zeros(1), np.zeros(1, np.int64), integrate))
        fields = {f: np.concatenate([getattr(p, f) for p in parts]) for f in Readings.__dataclass_fields__
                  if f != "integration_time"}
        return Readings(integration_time=self._integration, **fields)

    def _require_homed(self, action: str) -> None:
        for a, h in zip(AXES, self._stages.homed):
            if not h:
                raise NotHomedError(a, action)

    def _params(self) -> np.ndarray:
        src, det = self.config.source, self.config.detector
        p = np.zeros(ro.N_PARAMS)
        p[ro.P_TIME], p[ro.P_T_ON] = self._now, self._t_on
        p[ro.P_LAMP], p[ro.P_SHUTTER] = float(self._lamp), float(self._shutter)
        p[ro.P_WARM_AMP], p[ro.P_WARM_TAU] = src.warmup_amplitude, src.warmup_time
        p[ro.P_DRIFT], p[ro.P_WANDER_AMP] = src.drift_per_hour, src.wander_amplitude
        p[ro.P_WANDER_PERIOD], p[ro.P_WANDER_PHASE] = src.wander_period, self._phase
        p[ro.P_OMEGA], p[ro.P_BEAM_R], p[ro.P_FOV_R] = det.solid_angle, src.beam_radius, det.fov_radius
        p[ro.P_DARK], p[ro.P_SHOT], p[ro.P_READ] = det.dark_current, float(det.shot_noise), det.read_noise
        p[ro.P_ADC_STEP] = 2.0 / 2.0 ** det.adc_bits if det.adc_bits else 0.0
        p[ro.P_FS_MAX], p[ro.P_N_RANGES] = det.full_scale_max, float(det.n_ranges)
        p[ro.P_INTEGRATION], p[ro.P_READOUT] = self._integration, det.readout_time
        p[ro.P_RANGE_TIME], p[ro.P_HEADROOM] = det.range_change_time, det.autorange_headroom
        p[ro.P_FIXED_RANGE], p[ro.P_CORRECT] = float(self._fixed_range), float(src.monitor_correction)
        return p

    def cone_average(self, wi, wo, integrate: bool = True):
        """Cone-averaged f_r ``(N, C)``, points ``(N,)`` and unresolved mask at sample-frame axes."""
        det, src = self.config.detector, self.config.source
        if self._sample.is_delta:
            n = wi.shape[0]
            fbar = delta_average(self._sample, wi, wo, src.divergence, det.aperture_half_angle)
            return fbar, np.zeros(n, dtype=np.int64), np.zeros(n, dtype=bool)
        beam, aperture = (src.divergence, det.aperture_half_angle) if integrate else (0.0, 0.0)
        return cone_average(self._sample, wi, wo, beam, aperture, self.config.cubature_rtol, self.config.cubature_atol)

    def _acquire(self, load, encoder, delay, flags, integrate) -> Readings:
        """Cubature, then the sequential read-out kernel; advances the clock."""
        n = load.shape[0]
        wi, wo, code = sample_directions(load, self._rotation, self.config)
        fbar, points, unresolved = self.cone_average(wi, wo, integrate)
        flags = flags | np.where(unresolved, ro.FLAG_UNRESOLVED, 0)
        blind = code != 0
        cos_nom = np.cos(encoder[:, 2])  # the software's idea of θo (homed: encoder = angle)
        p = self._params()
        out = {k: np.empty((n, self.channels)) for k in ("signal", "raw_value", "value", "uncertainty", "monitor")}
        ranges = np.empty((n, self.channels), dtype=np.int64)
        bits, stamp = np.empty(n, dtype=np.int64), np.empty(n)
        f = self._figures
        ro.readout_kernel(np.ascontiguousarray(fbar), wi, wo, cos_nom, blind, delay, flags, f["flux"],
                          f["responsivity"], f["responsivity_true"], f["monitor"], p, self._full_scales, self._ranges, self.seed,
                          self._serial, out["signal"], out["raw_value"], out["value"], out["uncertainty"],
                          out["monitor"], ranges, bits, stamp)
        self._serial += n
        self._now = float(p[ro.P_TIME])
        return Readings(pose=load, encoder_pose=encoder, gain_range=ranges, flag_bits=bits, timestamp=stamp,
                        points=points, integration_time=self._integration, **out)
