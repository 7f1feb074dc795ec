"""The virtual four-axis gonio-reflectometer.

Public contract (radians, SI units, instrument seconds; stable for the mock firmware)
===================================================================================

Construction
    ``VirtualInstrument(sample, config=None, seed=0)``.  ``sample`` is any object with
    ``eval(wi, wo) -> (..., C)`` (f_r in 1/sr), ``channels`` and ``is_delta`` (delta samples
    also ``reflectance(wi)`` and ``specular_direction(wi)``).  ``config`` is an
    :class:`InstrumentConfig` (frozen dataclasses :class:`StageConfig` per axis,
    :class:`SourceConfig`, :class:`DetectorConfig`, :class:`GeometryConfig`, sample tilt);
    ``InstrumentConfig.ideal()`` is the noise-free, drift-free machine.  At power-up the
    axes are *not homed*, the lamp is off and the shutter closed.

Axes
    ``AXES = ("light_theta", "light_phi", "detector_theta", "detector_phi")``; a pose is
    (θi, φi, θo, φo) in that order.

Clock
    ``.now`` (s); ``.advance(dt)`` (dt >= 0, else :class:`TimeValueError`).  Every command
    advances the clock by its modelled time except ``move_to``/``home``, which *start* a
    motion and return its duration: advance past it (or partway), or ``.wait()``.

Motion
    ``.home(axes=None) -> duration``; ``.move_to({axis: rad, ...}) -> duration`` (concurrent
    trapezoidal moves; raises :class:`NotHomedError`, :class:`LimitError` (soft limits),
    :class:`BusyError` (axis still moving/settling), :class:`DriverFaultError`,
    :class:`UnreachablePoseError` (end pose blind, with ``.reason``)); ``.is_busy()``
    (moving or settling at ``.now``); ``.wait() -> waited``; ``.stop()``;
    ``.positions() -> {axis: encoder rad}``; ``.homed -> {axis: bool}``;
    ``.warnings() -> set`` of "not_homed", "stalled", "limit", "driver_fault";
    ``.clear_warnings()``; ``.reset()`` (forgets homing, clears faults).  Fault hooks:
    ``.inject_stall(axis, fraction=0.5)`` and ``.inject_limit_hit(axis, fraction=0.5)`` act
    on the axis's next move (a stall also un-homes it); ``.inject_driver_fault(axis)``.

Source and detector
    ``.set_lamp(on)``, ``.set_shutter(open_)``, ``.set_channel(i, None or "all")`` (filter
    wheel; None/"all" = all channels at once), ``.channels`` (C), ``.channel_wavelengths``, ``.monitor() -> ndarray`` (A, per selected channel),
    ``.set_integration_time(s)``, ``.set_gain_range(r or "auto")`` (r = 0 least
    sensitive, full scale ``DetectorConfig.full_scale(r)``).

Readings
    ``.measure(integrate=True) -> Reading`` with ``value`` (f_r per selected channel,
    monitor-corrected), ``uncertainty``, ``raw_value``, ``signal`` (A), ``monitor`` (A),
    ``channels``, ``pose`` (actual), ``encoder_pose``, ``gain_range``, ``flags``
    (frozenset of "saturated", "blind", "unstable", "unresolved", "dark"), ``timestamp``
    (start of integration), ``integration_time``, ``points`` (BRDF evaluations of the
    adaptive cone cubature: 17 where the lobe is wide, thousands at a sharp specular peak,
    1 with ``integrate=False``, 0 for delta samples).
    ``.measure_batch(poses (N, 4), integrate=True) -> Readings`` (arrays; ``.reading(k)``)
    equals the loop ``move_to; wait; measure`` with the same seed, bit for bit.

Geometry
    ``reachable(pose, config=None)`` and ``blind_reason(pose, config=None)``, vectorized
    over ``(..., 4)``; reasons in :data:`BLIND_REASONS` ("out_of_range", "grazing_light",
    "grazing_detector", "arm_collision", "detector_shadows_beam", "source_blocks_view").

Randomness
    Counter-based (:mod:`sim.instrument.rng`): a reading's noise depends only on the seed
    and its serial number, so batch and single calls agree and runs reproduce bit for bit.

Calibration
    ``calibrate(instrument) -> Calibration`` measures the Spectralon reference
    (:func:`spectralon_reference`) and returns per-channel factors;
    ``Calibration.apply(values)`` gives absolute f_r.
"""

from sim.instrument.calibration import CALIBRATION_POSES, Calibration, calibrate, spectralon_reference
from sim.instrument.config import (
    AXES, DEG, DetectorConfig, GeometryConfig, InstrumentConfig, SourceConfig, StageConfig, phi_stage, theta_stage,
)
from sim.instrument.errors import (
    BusyError, DriverFaultError, InstrumentError, LimitError, NotHomedError, SettingError, TimeValueError,
    UnreachablePoseError,
)
from sim.instrument.geometry import BLIND_REASONS, blind_reason, reachable
from sim.instrument.instrument import VirtualInstrument
from sim.instrument.motion import trapezoid_time
from sim.instrument.reading import Reading, Readings
from sim.instrument.readout import FLAG_NAMES

__all__ = [
    "AXES", "DEG", "StageConfig", "SourceConfig", "DetectorConfig", "GeometryConfig", "InstrumentConfig",
    "theta_stage", "phi_stage", "VirtualInstrument", "Reading", "Readings", "reachable", "blind_reason",
    "BLIND_REASONS", "FLAG_NAMES", "trapezoid_time", "InstrumentError", "LimitError", "UnreachablePoseError",
    "NotHomedError", "BusyError", "DriverFaultError", "TimeValueError", "SettingError",
    "Calibration", "calibrate", "spectralon_reference", "CALIBRATION_POSES",
]
