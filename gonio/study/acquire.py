"""One simulated acquisition of a study: a plan run on the virtual instrument, gridded to a table.

:func:`acquire` drives a :mod:`gonio.plans` generator, built by
:func:`gonio.campaign.plan.build_plan` from the same ``[plan]`` dict a campaign file holds,
against a :class:`sim.instrument.VirtualInstrument` with the embedded mock's configuration
(:func:`gonio.mockrig.instrument_config`).  Measuring order is the runner's
:class:`gonio.schedule.Scheduler` (deterministic: no time budget), and the instrument's
clock gives the instrument time: motion + settling of the scheduled tour, integration and
readout of every reading, and the Spectralon calibration the plan asks for first
(:func:`sim.instrument.calibrate`, the runner's two repeats per pose), from the homed
instrument (the first move included, homing and lamp warm-up not) to the end of the last
integration, as the runner ends it.  Readings are calibrated and
gridded by :func:`gonio.campaign.plan.grid_readings`, as at the end of a campaign (a
``refine`` plan builds its tree itself, and a ``warped`` plan's readings make a WarpedTable).

Plans whose poses do not depend on the readings are measured in one
:meth:`~sim.instrument.VirtualInstrument.measure_batch` call (bit-identical to measuring
them one by one); adaptive plans get each reading as they ask for it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray

from gonio import messages as msgs
from gonio.campaign.plan import ADAPTIVE_KINDS, build_plan, grid_readings
from gonio.mockrig import instrument_config
from gonio.schedule.motion import MotionModel
from gonio.schedule import Scheduler
from sim.instrument import InstrumentConfig, VirtualInstrument, calibrate
from sim.instrument.readout import FLAG_DARK as SIM_DARK
from sim.instrument.readout import FLAG_SATURATED as SIM_SATURATED
from tables.store import FLAG_DARK, FLAG_SATURATED, new_batch

#: Repeats per calibration pose (the campaign default, ``[calibration] repeats``).
CALIBRATION_REPEATS = 2


@dataclass
class Acquisition:
    """What one simulated acquisition measured and what it cost.

    Attributes
    ----------
    table : Table, RefinedTable or WarpedTable
        The gridded, calibrated table (``output`` param of the plan); a ``refine`` plan's
        own :class:`~tables.refined.RefinedTable`; a ``warped`` plan's
        :class:`~tables.warped.WarpedTable`.
    readings : int
        Measurement readings (calibration readings not counted).
    instrument_s : float
        Simulated instrument seconds: calibration + tour + integration/readout.
    motion_s : float
        Motion time of the measured tour alone (:meth:`gonio.schedule.motion.MotionModel.path_time`).
    wall_s : float
        Wall seconds of planning, scheduling, simulated measuring and gridding.
    """

    table: Any
    readings: int
    instrument_s: float
    motion_s: float
    wall_s: float


def ready_instrument(sample: Any, integration_s: float, seed: int,
                     config: InstrumentConfig | None = None) -> VirtualInstrument:
    """A homed instrument (the campaigns' mock, or ``config``) with lamp on, shutter open and
    the given integration time."""
    inst = VirtualInstrument(sample, config=config or instrument_config(False), seed=seed)
    inst.home()
    inst.wait()
    inst.set_lamp(True)
    inst.set_shutter(True)
    inst.set_integration_time(integration_s)
    return inst


def _store_flags(bits: NDArray[np.int64]) -> NDArray[np.uint32]:
    """Log flags (:mod:`tables.store`) of the instrument's flag bits (saturated, dark)."""
    out = np.zeros(bits.shape, dtype=np.uint32)
    out[(bits & SIM_SATURATED) != 0] |= FLAG_SATURATED
    out[(bits & SIM_DARK) != 0] |= FLAG_DARK
    return out


class _Driver:
    """Answers a plan's messages from the instrument and keeps every reading."""

    def __init__(self, inst: VirtualInstrument) -> None:
        self.inst = inst
        self.factor: Any = 1.0
        self.poses: list[NDArray[np.float64]] = []
        self.batches: list[Any] = []

    def calibrate(self) -> None:
        """Measure the Spectralon reference; later readings are scaled by its factor."""
        self.factor = calibrate(self.inst, repeats=CALIBRATION_REPEATS).factor

    def measure(self, poses: NDArray[np.float64]) -> NDArray[np.float64]:
        """Measure ``poses`` (N, 4) in one batch; returns calibrated values (N, C)."""
        batch = self.inst.measure_batch(poses)
        self.poses.append(np.asarray(poses, dtype=np.float64))
        self.batches.append(batch)
        return batch.value * self.factor

    def rows(self) -> NDArray:
        """The readings as campaign-log rows (commanded poses, calibrated values and sigmas)."""
        b = self.batches
        value = np.concatenate([x.value for x in b]) * self.factor
        rows = new_batch(len(value), value.shape[1], commanded=np.concatenate(self.poses),
                         actual=np.concatenate([x.pose for x in b]), value=value,
                         uncertainty=np.concatenate([x.uncertainty for x in b]) * self.factor,
                         flags=_store_flags(np.concatenate([x.flag_bits for x in b])),
                         t_instrument=np.concatenate([x.timestamp for x in b]))
        rows["seq"] = np.arange(len(rows))
        return rows


def _drive(plan: Any, driver: _Driver, adaptive: bool) -> Any:
    """Run ``plan``: each reading answered at once (adaptive) or all poses in one batch;
    returns the plan's return value."""
    pending: list[tuple[float, ...]] = []
    reply: Any = None
    try:
        while True:
            msg = plan.send(reply)
            reply = None
            if isinstance(msg, msgs.Calibrate):
                driver.calibrate()
            elif isinstance(msg, msgs.Measure) and adaptive:
                reply = driver.measure(np.asarray(msg.pose, dtype=np.float64)[None])[0]
            elif isinstance(msg, msgs.Measure):
                pending.append(tuple(msg.pose))
    except StopIteration as stop:
        result = stop.value
    if pending:
        driver.measure(np.asarray(pending, dtype=np.float64))
    return result


def acquire(sample: Any, plan: Mapping[str, Any], output: Mapping[str, Any], integration_s: float,
            seed: int = 0, config: InstrumentConfig | None = None) -> Acquisition:
    """Measure ``sample`` with the campaign ``plan`` at ``integration_s`` and grid it (``output``).

    Parameters
    ----------
    sample : BRDF
        The ground truth mounted on the instrument.
    plan, output : dict
        Checked ``[plan]`` and ``[output]`` tables of a campaign file (defaults filled in).
    integration_s : float
        Detector integration time per reading (s): sets the noise.
    seed : int
        Instrument noise seed.
    config : InstrumentConfig, optional
        The instrument (default: the campaigns' mock, :func:`gonio.mockrig.instrument_config`);
        for instance ``InstrumentConfig.ideal()`` or narrower cones
        (:meth:`~sim.instrument.InstrumentConfig.with_cones`).
    """
    wall0 = time.perf_counter()
    inst = ready_instrument(sample, integration_s, seed, config)
    model = MotionModel.from_config(inst.config)
    t0 = inst.now
    driver = _Driver(inst)
    result = _drive(build_plan(plan, Scheduler(model, budget_s=None)), driver, plan["kind"] in ADAPTIVE_KINDS)
    rows = driver.rows()
    instrument_s = float(rows["t_instrument"][-1]) + integration_s - t0
    motion_s = model.path_time(rows["commanded"])
    return Acquisition(_table(plan, result, rows, output), len(rows), instrument_s, motion_s,
                       time.perf_counter() - wall0)


def _table(plan: Mapping[str, Any], result: Any, rows: NDArray, output: Mapping[str, Any]) -> Any:
    """The acquisition's table: a refine plan's tree, a warped plan's WarpedTable (blind
    nodes filled, as a campaign fills them), else the gridded readings."""
    if plan["kind"] == "refine":
        return result.table
    if plan["kind"] == "warped":
        from gonio.campaign.warped_finish import warped_table

        return warped_table(result)
    return grid_readings(rows, plan, output)


def deconvolved_acquisition(acq: Acquisition, plan: Mapping[str, Any], output: Mapping[str, Any],
                            config: InstrumentConfig) -> tuple[Acquisition | None, float]:
    """``acq`` with the cones of ``config`` divided out of its table
    (:func:`tables.deconvolve.deconvolve_table`), and the wall seconds that took; None
    (and 0) for a plan whose table is not made of its readings at its nodes
    (:func:`gonio.campaign.deconvolve.deconvolve_problem`)."""
    from dataclasses import replace

    from gonio.campaign.deconvolve import cones, deconvolve_problem
    from tables.deconvolve import deconvolve_table

    if deconvolve_problem({"plan": plan, "output": {**output, "deconvolve": True}}, "output"):
        return None, 0.0
    table, report = deconvolve_table(acq.table, *cones(config))
    return replace(acq, table=table), report.wall_s


__all__ = ["Acquisition", "acquire", "ready_instrument", "deconvolved_acquisition", "CALIBRATION_REPEATS"]
