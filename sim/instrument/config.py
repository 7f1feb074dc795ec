"""Configuration of the virtual gonio-reflectometer: frozen dataclasses, SI units, radians.

Every figure of the instrument is a field here; the defaults describe a plausible laboratory
machine and say which real hardware they are modelled on.  Values are validated when the
dataclass is built (:class:`sim.errors.ParameterError` naming the field, value and range);
nothing is clamped.  :meth:`InstrumentConfig.ideal` gives a noise-free, drift-free,
backlash-free instrument for convergence studies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from sim.errors import ParameterError

DEG = math.pi / 180.0

#: The four motion axes, in pose order (θi, φi, θo, φo).
AXES = ("light_theta", "light_phi", "detector_theta", "detector_phi")


def _check(owner: str, name: str, value: float, lo: float, hi: float = math.inf, lo_open: bool = False) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value > lo if lo_open else value >= lo) and value <= hi
    if not ok:
        bracket = "(" if lo_open else "["
        raise ParameterError(f"{owner}.{name} must lie in {bracket}{lo:g}, {hi:g}]; got {value!r}")


def _check_channels(owner: str, name: str, values: tuple[float, ...], lo: float, lo_open: bool) -> None:
    if not isinstance(values, tuple) or len(values) == 0:
        raise ParameterError(f"{owner}.{name} must be a non-empty tuple of numbers; got {values!r}")
    for v in values:
        _check(owner, name, v, lo, math.inf, lo_open)


@dataclass(frozen=True)
class StageConfig:
    """One rotation stage (radians, seconds).

    Defaults are of the order quoted for motorized worm-gear rotation stages such as the
    Newport URS/RV series or the Thorlabs HDR50: 25 °/s top speed, 60 °/s² acceleration,
    0.01 ° (1 σ) repeatability, 0.005 ° backlash, 0.0002 ° encoder resolution, 0.1 s settling.

    Parameters
    ----------
    travel_min, travel_max : float
        Positions of the hardware limit switches (rad).
    soft_min, soft_max : float
        Software limits (rad), inside the travel; commands outside raise
        :class:`~sim.instrument.errors.LimitError`.
    max_speed : float
        Cruise speed of the trapezoidal profile (rad/s).
    acceleration : float
        Acceleration and deceleration (rad/s²).
    settle_time : float
        Time after the end of a move before the stage is in position (s).
    backlash : float
        Lost motion on a change of direction (rad).  The load lags the motor by this much
        after a move in the negative direction, relative to a positive approach.
    encoder_resolution : float
        Size of one encoder count (rad); 0 reports the exact position.
    repeatability : float
        Standard deviation of the positioning error of each move (rad).
    home_position : float
        Position of the home switch (rad), where homing leaves the axis.
    home_speed : float
        Speed of the homing run (rad/s).
    home_overhead : float
        Back-off and slow re-approach of the home switch after reaching it (s).
    """

    travel_min: float = -3.0 * DEG
    travel_max: float = 93.0 * DEG
    soft_min: float = 0.0
    soft_max: float = 90.0 * DEG
    max_speed: float = 25.0 * DEG
    acceleration: float = 60.0 * DEG
    settle_time: float = 0.1
    backlash: float = 0.005 * DEG
    encoder_resolution: float = 0.0002 * DEG
    repeatability: float = 0.01 * DEG
    home_position: float = 0.0
    home_speed: float = 10.0 * DEG
    home_overhead: float = 1.5

    def __post_init__(self) -> None:
        owner = "StageConfig"
        for name in ("travel_min", "travel_max", "soft_min", "soft_max", "home_position"):
            _check(owner, name, getattr(self, name), -4.0 * math.pi, 4.0 * math.pi)
        if not self.travel_min <= self.soft_min < self.soft_max <= self.travel_max:
            raise ParameterError(
                f"{owner}: need travel_min <= soft_min < soft_max <= travel_max; got "
                f"{self.travel_min!r}, {self.soft_min!r}, {self.soft_max!r}, {self.travel_max!r}"
            )
        if not self.soft_min <= self.home_position <= self.soft_max:
            raise ParameterError(
                f"{owner}.home_position must lie in [soft_min, soft_max] = "
                f"[{self.soft_min:g}, {self.soft_max:g}]; got {self.home_position!r}"
            )
        _check(owner, "max_speed", self.max_speed, 0.0, 100.0, lo_open=True)
        _check(owner, "acceleration", self.acceleration, 0.0, 1e4, lo_open=True)
        _check(owner, "home_speed", self.home_speed, 0.0, 100.0, lo_open=True)
        for name in ("settle_time", "home_overhead"):
            _check(owner, name, getattr(self, name), 0.0, 3600.0)
        for name in ("backlash", "encoder_resolution", "repeatability"):
            _check(owner, name, getattr(self, name), 0.0, 1.0 * DEG)


def theta_stage(**overrides: float) -> StageConfig:
    """A polar-angle stage: soft limits 0-90°, limit switches at -3° and 93°."""
    return StageConfig(**overrides)


def phi_stage(**overrides: float) -> StageConfig:
    """An azimuth stage: soft limits 0-360° (cable wrap), limit switches at -5° and 365°."""
    base = dict(travel_min=-5.0 * DEG, travel_max=365.0 * DEG, soft_min=0.0, soft_max=360.0 * DEG)
    base.update(overrides)
    return StageConfig(**base)


@dataclass(frozen=True)
class SourceConfig:
    """The collimated light source with its filter wheel, shutter and monitor photodiode.

    Modelled on a stabilized 100 W quartz-tungsten-halogen lamp behind a collimator and a
    filter wheel: a few mW per band in a 4 mm beam, about 3 % warm-up over 5 minutes and
    a few tenths of a percent of slow drift per hour.

    Parameters
    ----------
    irradiance : tuple of float
        Irradiance normal to the beam per channel (W/m²); one value is used for all channels.
    beam_radius : float
        Radius of the (top-hat) beam (m).
    divergence : float
        Half-angle of the beam's (uniform) angular spread (rad); 0 = perfectly collimated.
    wavelengths_nm : tuple of float or None
        Centre wavelength of each channel; None takes the sample's ``wavelengths_nm`` or the
        RGB primaries (700, 546.1, 435.8 nm) for three channels, 550 nm for one.
    warmup_amplitude, warmup_time : float
        The output rises as ``1 - a exp(-t_on / τ)`` after the lamp is switched on.
    drift_per_hour : float
        Linear ageing of the output, fraction per hour of lamp time.
    wander_amplitude, wander_period : float
        Slow sinusoidal wander (fraction, s) with a seeded phase.
    monitor_gain : float
        Monitor photodiode current per unit irradiance (A m²/W).
    monitor_integration : float
        Integration time of a stand-alone :meth:`~VirtualInstrument.monitor` reading (s).
    monitor_correction : bool
        Divide readings by the monitor ratio (``Reading.value``); the raw value is kept too.
    lamp_time, shutter_time, filter_step_time : float
        Time of a lamp command, a shutter actuation and one filter-wheel position step (s).
    """

    irradiance: tuple[float, ...] = (80.0,)
    beam_radius: float = 2.0e-3
    divergence: float = 0.1 * DEG
    wavelengths_nm: tuple[float, ...] | None = None
    warmup_amplitude: float = 0.03
    warmup_time: float = 300.0
    drift_per_hour: float = 0.002
    wander_amplitude: float = 0.002
    wander_period: float = 5400.0
    monitor_gain: float = 1.0e-6
    monitor_integration: float = 0.01
    monitor_correction: bool = True
    lamp_time: float = 0.05
    shutter_time: float = 0.05
    filter_step_time: float = 0.4

    def __post_init__(self) -> None:
        owner = "SourceConfig"
        _check_channels(owner, "irradiance", self.irradiance, 0.0, lo_open=True)
        if self.wavelengths_nm is not None:
            _check_channels(owner, "wavelengths_nm", self.wavelengths_nm, 0.0, lo_open=True)
        _check(owner, "beam_radius", self.beam_radius, 0.0, 0.1, lo_open=True)
        _check(owner, "divergence", self.divergence, 0.0, 5.0 * DEG)
        _check(owner, "warmup_amplitude", self.warmup_amplitude, 0.0, 0.5)
        _check(owner, "warmup_time", self.warmup_time, 0.0, 1e5, lo_open=True)
        _check(owner, "drift_per_hour", self.drift_per_hour, -0.1, 0.1)
        _check(owner, "wander_amplitude", self.wander_amplitude, 0.0, 0.1)
        _check(owner, "wander_period", self.wander_period, 0.0, 1e7, lo_open=True)
        _check(owner, "monitor_gain", self.monitor_gain, 0.0, 1.0, lo_open=True)
        _check(owner, "monitor_integration", self.monitor_integration, 0.0, 100.0, lo_open=True)
        for name in ("lamp_time", "shutter_time", "filter_step_time"):
            _check(owner, name, getattr(self, name), 0.0, 60.0)


@dataclass(frozen=True)
class DetectorConfig:
    """Silicon photodiode behind an aperture, read by an auto-ranging picoammeter.

    The current ranges are modelled on a Keithley 6485/6487-class picoammeter: full scales
    2 mA down to 2 pA in decades (10 ranges, 9 decades), noise about 1e-5 of full scale, a
    20-bit converter, 20 ms per range change.  The responsivity (0.45 A/W) is that of a
    visible-band silicon photodiode.

    Parameters
    ----------
    aperture_half_angle : float
        Half-angle of the detector's acceptance cone seen from the sample (rad); its solid
        angle is Ω = 2π (1 - cos δ).
    fov_radius : float
        Radius of the field of view on the sample, normal to the detector axis (m).
    responsivity : tuple of float
        Datasheet responsivity per channel (A/W), used to convert currents to f_r.
    responsivity_error : float
        Fractional deviation of this unit's true responsivity from the datasheet (unknown to
        the software; the reference calibration finds it).
    dark_current : float
        Dark current (A); subtracted from every reading, its shot noise remains.
    shot_noise : bool
        Poisson noise on the photo-electrons (signal and dark).
    read_noise : float
        Amplifier noise, 1 σ, as a fraction of the range's full scale.
    adc_bits : int or None
        Converter resolution over ±full scale; None = no quantization.
    full_scale_max : float
        Full scale of the least sensitive range (A).
    n_ranges : int
        Number of decade ranges below and including ``full_scale_max`` (>= 9 for 8 decades).
    integration_time : float
        Default integration time (s).
    readout_time, range_change_time : float
        Conversion overhead of each reading and time of one range step (s).
    autorange_headroom : float
        Auto-range picks the most sensitive range whose full scale exceeds the expected
        current divided by this fraction.
    """

    aperture_half_angle: float = 0.5 * DEG
    fov_radius: float = 10.0e-3
    responsivity: tuple[float, ...] = (0.45,)
    responsivity_error: float = 0.02
    dark_current: float = 5.0e-15
    shot_noise: bool = True
    read_noise: float = 1.0e-5
    adc_bits: int | None = 20
    full_scale_max: float = 2.0e-3
    n_ranges: int = 10
    integration_time: float = 0.1
    readout_time: float = 0.002
    range_change_time: float = 0.02
    autorange_headroom: float = 0.9

    def __post_init__(self) -> None:
        owner = "DetectorConfig"
        _check(owner, "aperture_half_angle", self.aperture_half_angle, 0.0, 10.0 * DEG, lo_open=True)
        _check(owner, "fov_radius", self.fov_radius, 0.0, 10.0, lo_open=True)
        _check_channels(owner, "responsivity", self.responsivity, 0.0, lo_open=True)
        _check(owner, "responsivity_error", self.responsivity_error, -0.5, 0.5)
        _check(owner, "dark_current", self.dark_current, 0.0, 1e-6)
        _check(owner, "read_noise", self.read_noise, 0.0, 0.1)
        if self.adc_bits is not None and (not isinstance(self.adc_bits, int) or not 8 <= self.adc_bits <= 32):
            raise ParameterError(f"{owner}.adc_bits must be None or an int in [8, 32]; got {self.adc_bits!r}")
        _check(owner, "full_scale_max", self.full_scale_max, 0.0, 1.0, lo_open=True)
        if not isinstance(self.n_ranges, int) or not 1 <= self.n_ranges <= 16:
            raise ParameterError(f"{owner}.n_ranges must be an int in [1, 16]; got {self.n_ranges!r}")
        _check(owner, "integration_time", self.integration_time, 1e-5, 100.0)
        _check(owner, "readout_time", self.readout_time, 0.0, 10.0)
        _check(owner, "range_change_time", self.range_change_time, 0.0, 10.0)
        _check(owner, "autorange_headroom", self.autorange_headroom, 0.0, 1.0, lo_open=True)

    @property
    def solid_angle(self) -> float:
        """Ω = 2π (1 - cos δ) = 4π sin²(δ/2) (sr), written without cancellation."""
        return 4.0 * math.pi * math.sin(0.5 * self.aperture_half_angle) ** 2

    def full_scale(self, gain_range: int) -> float:
        """Full scale (A) of range ``gain_range`` (0 = least sensitive)."""
        return self.full_scale_max * 10.0 ** (-gain_range)


@dataclass(frozen=True)
class GeometryConfig:
    """Arms of the gonio-reflectometer and the poses they cannot take.

    Parameters
    ----------
    source_radius, detector_radius : float
        Distance of the source exit aperture and of the detector aperture from the sample
        centre (m).
    source_head_radius, detector_head_radius : float
        Radius of each head seen along its arm (m).  The head on the shorter arm shadows the
        other's line of sight when it comes within this distance (plus the beam radius or
        the field-of-view radius) of it.
    min_separation : float
        Smallest angle between the light and detector directions the arms allow (rad): the
        retro-reflection blind zone.
    grazing_limit : float
        Largest θ of either arm (rad).
    """

    source_radius: float = 0.5
    detector_radius: float = 0.3
    source_head_radius: float = 0.03
    detector_head_radius: float = 0.025
    min_separation: float = 4.0 * DEG
    grazing_limit: float = 85.0 * DEG

    def __post_init__(self) -> None:
        owner = "GeometryConfig"
        for name in ("source_radius", "detector_radius"):
            _check(owner, name, getattr(self, name), 0.0, 10.0, lo_open=True)
        for name in ("source_head_radius", "detector_head_radius"):
            _check(owner, name, getattr(self, name), 0.0, 1.0)
        _check(owner, "min_separation", self.min_separation, 0.0, 90.0 * DEG)
        _check(owner, "grazing_limit", self.grazing_limit, 0.0, 90.0 * DEG, lo_open=True)


@dataclass(frozen=True)
class InstrumentConfig:
    """The whole instrument.

    Parameters
    ----------
    light_theta, light_phi, detector_theta, detector_phi : StageConfig
        The four stages.  The detector θ stage homes to 30° and the detector φ stage to
        180° so that the home pose is reachable.
    source, detector, geometry : SourceConfig, DetectorConfig, GeometryConfig
    sample_tilt, sample_tilt_azimuth : float
        Tilt of the mounted sample's normal away from the instrument's z axis and its
        azimuth (rad): a mounting error to be found by calibration.
    cubature_rtol, cubature_atol : float
        Target accuracy of the cone average (relative, and absolute in 1/sr).
    """

    light_theta: StageConfig = field(default_factory=theta_stage)
    light_phi: StageConfig = field(default_factory=phi_stage)
    detector_theta: StageConfig = field(default_factory=lambda: theta_stage(home_position=30.0 * DEG))
    detector_phi: StageConfig = field(default_factory=lambda: phi_stage(home_position=180.0 * DEG))
    source: SourceConfig = field(default_factory=SourceConfig)
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    sample_tilt: float = 0.02 * DEG
    sample_tilt_azimuth: float = 30.0 * DEG
    cubature_rtol: float = 1e-4
    cubature_atol: float = 1e-12

    def __post_init__(self) -> None:
        owner = "InstrumentConfig"
        for name in AXES:
            if not isinstance(getattr(self, name), StageConfig):
                raise ParameterError(f"{owner}.{name} must be a StageConfig; got {getattr(self, name)!r}")
        _check(owner, "sample_tilt", self.sample_tilt, 0.0, 10.0 * DEG)
        _check(owner, "sample_tilt_azimuth", self.sample_tilt_azimuth, -4.0 * math.pi, 4.0 * math.pi)
        _check(owner, "cubature_rtol", self.cubature_rtol, 1e-13, 0.1)
        _check(owner, "cubature_atol", self.cubature_atol, 0.0, 1.0)

    def stage(self, axis: str) -> StageConfig:
        """The :class:`StageConfig` of ``axis`` (one of :data:`AXES`)."""
        if axis not in AXES:
            raise ParameterError(f"unknown axis {axis!r}; the axes are {AXES}")
        return getattr(self, axis)

    @classmethod
    def ideal(cls, **overrides: object) -> "InstrumentConfig":
        """A perfect instrument: no noise, drift, warm-up, backlash, tilt or quantization.

        The stages keep their speeds (so timing is realistic) and the cones keep their
        sizes; the field of view is 1 m so that the spot never overfills it.
        """
        stages = {a: replace(getattr(cls(), a), backlash=0.0, repeatability=0.0, encoder_resolution=0.0) for a in AXES}
        source = SourceConfig(warmup_amplitude=0.0, drift_per_hour=0.0, wander_amplitude=0.0)
        detector = DetectorConfig(
            responsivity_error=0.0, dark_current=0.0, shot_noise=False, read_noise=0.0, adc_bits=None, fov_radius=1.0
        )
        base = dict(stages, source=source, detector=detector, sample_tilt=0.0)
        base.update(overrides)
        return cls(**base)

    def with_cones(self, divergence: float, aperture_half_angle: float) -> "InstrumentConfig":
        """A copy with the beam divergence and detector aperture half-angle replaced (rad)."""
        return replace(
            self,
            source=replace(self.source, divergence=divergence),
            detector=replace(self.detector, aperture_half_angle=aperture_half_angle),
        )


__all__ = [
    "AXES", "DEG", "StageConfig", "SourceConfig", "DetectorConfig", "GeometryConfig", "InstrumentConfig",
    "theta_stage", "phi_stage",
]
