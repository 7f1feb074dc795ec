"""The campaign runner: execute a plan on the instrument, log every reading, resume after a crash.

:func:`run_campaign` drives the plan generator (:mod:`gonio.messages`): ``Move`` and
``Measure`` go to a :class:`~gonio.instrument.Gonioreflectometer` (the embedded mock of
:mod:`gonio.mockrig` unless ``[instrument] ports`` are given), each reading is logged and
flushed as it arrives (every ``[output] flush_every`` readings and at each ``Checkpoint``;
:mod:`gonio.campaign.log`), ``Calibrate`` measures the reference,
``Blind`` poses are counted by reason and skipped.  With ``resume=True`` the logged
readings are sent back to the plan for the ``Measure`` of their pose, without
moving or measuring, until the log is exhausted; then the campaign continues live, so no
reading is taken twice and none is lost (the embedded mock is first brought back to its
pre-crash state, :meth:`Session.restore_simulator`).  Ctrl-C (or ``stop.set()``) pauses after the
current reading is flushed.  At the end the readings are gridded into a table written to the
same file, and a :class:`Summary` is returned.

Instrument time is read off the instrument: a reading's ``t_instrument`` is the time since
the campaign's first reading started (on a real instrument resumed after a crash: since
the session's first reading, plus the time of earlier sessions), and the campaign's
instrument time runs to the end of the last reading's integration.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from contextlib import contextmanager
from typing import Any, Iterator, NamedTuple, TextIO

import numpy as np

from gonio import messages as msgs
from gonio.campaign.file import Campaign
from gonio.campaign.log import CampaignLog
from gonio.campaign.plan import build_plan, dry_run
from gonio.campaign.summary import Summary, fill_counts, finish
from gonio.errors import CampaignError, NothingMeasuredError, UnreachablePoseError
from gonio.instrument import Gonioreflectometer, Measurement
from sim.instrument import CALIBRATION_POSES
from tables.store import FLAG_BLIND, FLAG_CALIBRATION
from tables.store import compact as compact_file

#: ``range`` of a log row for a pose the instrument refused (no reading was taken).
REFUSED_RANGE = -1


class Paused(Exception):
    """The campaign was paused (Ctrl-C); the log is flushed and resumable."""


@contextmanager
def sigint_pauses(stop: threading.Event) -> Iterator[None]:
    """While active, SIGINT sets ``stop`` instead of raising (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _order(campaign: Campaign) -> Any:
    if campaign.spec["plan"]["order"] != "scheduled":
        return None
    from gonio.schedule.motion import MotionModel
    from gonio.schedule import Scheduler

    config = None
    if campaign.uses_mock:
        from gonio.mockrig import mock_config

        config = mock_config(campaign.spec["instrument"].get("mock", {}))
    return Scheduler(MotionModel.from_config(config), budget_s=1.0)


def sequential_channels(campaign: Campaign) -> int | None:
    """Channels to read one filter-wheel position at a time, or None (all at once)."""
    det = campaign.spec.get("detector", {})
    if det.get("read", "all") != "sequential":
        return None
    return det.get("channels") or int(campaign.sample.channels)


def count_measures(campaign: Campaign) -> int | None:
    """Measurements of a dry run of the plan (None for plans whose poses depend on readings)."""
    run = dry_run(campaign.spec["plan"])
    return None if run is None else run[0]


class Session:
    """One run of the plan against the instrument and the log (see the module docstring)."""

    def __init__(self, gonio: Gonioreflectometer, log: CampaignLog, campaign: Campaign, reference: Any,
                 exchange: Any, stop: threading.Event, progress: Any) -> None:
        self.gonio, self.log, self.campaign = gonio, log, campaign
        self.reference, self.exchange, self.stop, self.progress = reference, exchange, stop, progress
        self.blind: dict[str, int] = {}
        self.n_cal = 0
        self.factor: Any = 1.0
        self.t0: float | None = None  #: instrument clock at the session's first reading
        self.t_base = log.t_base  #: instrument time of earlier sessions
        self.t_last = log.t_base
        self.live = 0
        self.flush_every = campaign.spec["output"].get("flush_every", 1)
        self.pending: tuple[list[Measurement], list[float]] = ([], [])
        self.result: Any = None  #: the plan's return value, once it has run to the end
        cal = campaign.spec.get("calibration", {})
        self.cal_repeats = cal.get("repeats", 2)
        self.cal_reference = cal.get("reference", "spectralon")

    def t_instrument(self, m: Measurement) -> float:
        if self.t0 is None:
            self.t0 = m.time
        return self.t_base + (m.time - self.t0)

    def restore_simulator(self, stream: TextIO) -> None:
        """Bring a fresh embedded mock to the state it had when the log ended.

        A simulated instrument's noise, stage errors, drift and clock depend on every command
        since power-up, so the logged commands are sent again (moves, calibrations, readings)
        and their values thrown away: nothing is logged or sent to the plan.  The clock then
        continues as in an uninterrupted run, and so do the readings, bit for bit.  A real
        instrument has no such state; this is done for the embedded mock only.
        """
        rows = self.log.replayed
        if not len(rows):
            return
        print(f"restoring the simulated instrument's state: {len(rows)} logged readings", file=stream, flush=True)
        first: list[float] = []
        k = 0
        while k < len(rows):
            if rows["flags"][k] & FLAG_CALIBRATION:
                batch = rows["batch"][k]
                while k < len(rows) and rows["batch"][k] == batch:
                    k += 1
                if self.cal_reference != "none":
                    result = self.gonio.calibrate(self.reference, CALIBRATION_POSES, self.cal_repeats, self.exchange)
                    first.append(result.readings[0].time)
                continue
            try:
                first.append(self.gonio.measure_at(rows["commanded"][k]).time)
            except UnreachablePoseError:
                pass
            k += 1
        if first:
            self.t0, self.t_base = first[0], 0.0

    def run(self) -> None:
        plan = build_plan(self.campaign.spec["plan"], _order(self.campaign))
        reply: Any = None
        while True:
            try:
                msg = plan.send(reply)
            except StopIteration as stop:
                self.result = stop.value
                return
            reply = self.handle(msg)

    def handle(self, msg: msgs.Message) -> Any:
        if isinstance(msg, msgs.Measure):
            return self.measure(msg)
        if isinstance(msg, msgs.Calibrate):
            self.calibrate()
        elif isinstance(msg, msgs.Blind):
            self.blind[msg.reason] = self.blind.get(msg.reason, 0) + 1
        elif isinstance(msg, msgs.Checkpoint):
            self.flush()
        return None  # Move is done with its Measure (skipped when replayed)

    def _channels(self) -> int:
        """Channels of a log row: the log's own, else the sample's, else the reference's."""
        if self.log.store is not None:
            return int(self.log.store.channels)
        if self.campaign.sample is not None:
            return int(self.campaign.sample.channels)
        return int(np.size(self.reference))

    def flush(self) -> None:
        """Append the readings not yet logged (one log batch) and flush them to disk."""
        ms, ts = self.pending
        if ms:
            self.log.append(ms, ts)
            self.pending = ([], [])

    def measure(self, msg: msgs.Measure) -> Any:
        row = self.log.logged_measure(msg.pose)
        if row is not None:
            self.progress.update(1)
            if row["flags"] & FLAG_BLIND and row["range"] < 0:  # refused by the instrument when logged
                self.blind["refused"] = self.blind.get("refused", 0) + 1
            return None if row["flags"] & FLAG_BLIND else row["value"] * self.factor
        if self.stop.is_set():
            raise Paused()
        try:
            m = self.gonio.measure_at(msg.pose)
        except UnreachablePoseError:
            self.blind["refused"] = self.blind.get("refused", 0) + 1
            nan = np.full(self._channels(), np.nan)
            m = Measurement(msg.pose, (np.nan,) * 4, nan, nan, REFUSED_RANGE, ("BLIND",), self.t_last, False)
        t = self.t_instrument(m) if np.isfinite(m.value).all() else self.t_last
        self.pending[0].append(m)
        self.pending[1].append(t)
        if len(self.pending[0]) >= self.flush_every:
            self.flush()
        self.t_last, self.live = t, self.live + 1
        self._tick()
        return None if "BLIND" in m.flags else m.value * self.factor

    def calibrate(self) -> None:
        from gonio.instrument import calibration_factor

        k, self.n_cal = self.n_cal, self.n_cal + 1
        if self.cal_reference == "none":
            return
        rows = self.log.logged_calibration(k)
        if rows is not None:
            self.factor = calibration_factor(self.reference, rows["value"], rows["uncertainty"])[0]
            return
        self.flush()  # the log keeps the order in which the instrument was commanded
        result = self.gonio.calibrate(self.reference, CALIBRATION_POSES, self.cal_repeats, self.exchange)
        times = [self.t_instrument(m) for m in result.readings]
        self.log.append(result.readings, times, calibration=True)
        self.t_last = times[-1]
        self.factor = result.factor

    def _tick(self) -> None:
        self.progress.update(1)
        total = getattr(self.progress, "total", None)
        if total and self.live:
            per = (self.t_last - self.t_base) / max(self.live, 1)
            left = per * (total - self.progress.n)
            self.progress.set_postfix_str(f"inst {self.t_last:.0f} s, ETA inst {left:.0f} s", refresh=False)


class _NoProgress:
    n = 0
    total = None

    def update(self, k: int) -> None:
        self.n += k

    def set_postfix_str(self, *a: Any, **k: Any) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(enabled: bool, total: int | None, stream: TextIO) -> Any:
    if not enabled:
        return _NoProgress()
    from tqdm import tqdm

    return tqdm(total=total, unit="reading", file=stream, dynamic_ncols=True, mininterval=0.5)


def operator_exchange(reference: bool) -> None:
    """The sample changer of a real instrument: the operator, asked on the terminal."""
    what = "the reference standard" if reference else "the sample"
    if not sys.stdin or not sys.stdin.isatty():
        raise CampaignError(f"calibration needs {what} mounted by an operator (no terminal); "
                            "set [calibration] reference = \"none\" to skip it")
    input(f"Mount {what} and press Enter to continue... ")


class Connection(NamedTuple):
    """What :func:`connected` yields."""

    gonio: Gonioreflectometer
    reference: Any  #: the reference standard's f_r per channel (1/sr)
    exchange: Any  #: the sample changer (``exchange(True)`` mounts the reference)
    wavelengths_nm: Any  #: channel wavelengths, or None


@contextmanager
def connected(campaign: Campaign) -> Iterator[Connection]:
    """The instrument (embedded mock or real ports), the reference's f_r and the sample changer."""
    inst = campaign.spec["instrument"]
    options = dict(timeout=inst["timeout_s"], retries=inst["retries"], max_attempts=inst["max_attempts"])
    ref = campaign.spec.get("calibration", {}).get("reference_fr") or None
    if not campaign.uses_mock:
        with Gonioreflectometer.connect(inst["ports"], **options) as gonio:
            yield Connection(gonio, np.asarray(ref) if ref else np.ones(1), operator_exchange,
                             getattr(campaign.sample, "wavelengths_nm", None))
        return
    from gonio.mockrig import mock_config, start_mock

    mock = inst.get("mock", {})
    with start_mock(campaign.sample, seed=campaign.spec["seed"], time_scale=mock.get("time_scale", 0.0),
                    config=mock_config(mock), faults=mock.get("faults"),
                    baudrate=mock.get("baud") or None) as rig:
        with Gonioreflectometer.connect(rig.urls, **options) as gonio:
            yield Connection(gonio, np.asarray(ref) if ref else rig.reference_fr(), rig.exchange,
                             tuple(float(w) for w in rig.instrument.channel_wavelengths))


def run_campaign(campaign: Campaign, *, resume: bool = False, progress: Any = True, stream: TextIO | None = None,
                 stop: threading.Event | None = None) -> Summary:
    """Run (or resume) a checked campaign; returns its :class:`Summary` (``paused`` if stopped).

    Parameters
    ----------
    campaign : Campaign
        From :func:`gonio.campaign.file.load_campaign` or ``check_campaign``.
    resume : bool
        Continue the output file's log (replaying it into the plan); a missing file starts fresh.
    progress : bool or progress bar
        Show a tqdm bar on ``stream`` (ETA in instrument time), or pass any object with
        tqdm's ``update``/``set_postfix_str``/``close``/``n``/``total``.
    stream : text file
        Where the bar goes (default stderr).
    stop : threading.Event, optional
        Set it to pause after the current reading (SIGINT does it from the main thread).
    """
    stream = stream if stream is not None else sys.stderr
    stop = stop or threading.Event()
    wall0 = time.monotonic()
    spec = campaign.spec
    summary = Summary(spec["name"], str(campaign.output), campaign_file=str(campaign.path or ""))
    if resume and not campaign.output.exists():
        print(f"{campaign.output} does not exist: nothing to resume, starting afresh", file=stream, flush=True)
    try:
        _run(campaign, summary, resume, progress, stream, stop)
    except NothingMeasuredError as exc:
        # the file holds calibrations and refusals only: remove it so that a rerun starts afresh
        campaign.output.unlink(missing_ok=True)
        raise NothingMeasuredError(f"{exc}; removed {campaign.output}, which held no usable reading, "
                                   "so a rerun starts afresh") from None
    if not summary.paused and campaign.output.exists():
        compact_file(campaign.output)
    summary.wall_time_s = time.monotonic() - wall0
    summary.bytes = os.path.getsize(campaign.output) if campaign.output.exists() else 0
    return summary


def _run(campaign: Campaign, summary: Summary, resume: bool, progress: Any, stream: TextIO,
         stop: threading.Event) -> None:
    """The body of :func:`run_campaign`: connect, run the plan, fill ``summary``, finish."""
    spec = campaign.spec
    with CampaignLog(campaign.output, spec, spec["seed"], resume) as log, connected(campaign) as link:
        gonio, ref = link.gonio, link.reference
        log.wavelengths_nm = link.wavelengths_nm
        det = spec.get("detector", {})
        gonio.prepare(det.get("integration_time_s", 0.05), det.get("gain_range", "auto"), sequential_channels(campaign))
        bar = progress if hasattr(progress, "update") else _progress(bool(progress), count_measures(campaign), stream)
        session = Session(gonio, log, campaign, ref, link.exchange, stop, bar)
        try:
            with sigint_pauses(stop):
                if campaign.uses_mock and spec["instrument"].get("mock", {}).get("restore_state", True):
                    session.restore_simulator(stream)
                session.run()
        except Paused:
            summary.paused = True
        finally:
            session.flush()
            bar.close()
        rows = log.readings()
        summary.blind, summary.recoveries = session.blind, dict(gonio.recoveries)
        fill_counts(summary, rows, log, det.get("integration_time_s", 0.05))
        if not summary.paused:
            finish(summary, campaign, log, rows, ref, link.wavelengths_nm, session.result)


__all__ = ["Summary", "Paused", "Connection", "run_campaign", "count_measures", "connected", "sigint_pauses", "Session",
           "operator_exchange"]
