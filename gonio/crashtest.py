"""The ``kill -9`` harness: kill ``gonio run`` at seeded moments, resume, compare with a clean run.

For one campaign file, :func:`kill_and_resume` runs the campaign uninterrupted (the
reference; ``parallel`` copies at once, which must agree bit for bit, timed under the
same load as the killed runs), then for each of ``moments`` seeded instants, one drawn
uniformly in each of ``moments`` equal slices of the reference's wall time (start-up, acquisition, gridding, the error against truth, the EXR
preview, the final compaction) it

1. starts ``gonio run`` in a forked child (a fresh process state, the imports shared),
2. sends it ``SIGKILL`` at that instant,
3. checks that whatever file the kill left opens (:class:`tables.store.CampaignReader`
   and :func:`tables.open`), and which phase the kill hit (:func:`phase_of`),
4. runs ``gonio run --resume`` to the end in another child, and
5. compares the log (every field but ``t_wall``, which is wall-clock time, and the batch
   numbering, which depends on where the run was cut) and the table (values, mask,
   uncertainty) with the reference's, bit for bit.

Children are forked rather than spawned so that each moment costs a campaign, not an
interpreter start and the numba cache loads; they run at most ``parallel`` at a time.  The
forking process is itself a fresh interpreter (``python -m gonio.crashtest``): numba's
OpenMP layer kills a forked child with SIGTERM ("fork() called from a process already
using GNU OpenMP") once the parent has run a parallel kernel, as a test process has.
Used by ``tests/gonio/test_gonio_crash.py`` and ``bench/bench_reliability.py``.
"""

from __future__ import annotations

import json
import os
import pathlib
import random
import re
import shutil
import signal
import subprocess
import sys
import time
import traceback
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np

#: A bound per driver call far above any stall of a loaded machine: a timeout would retry a
#: reading (new noise draws), which is recovery working, not a difference from the reference.
SLOW_MACHINE = "\n[instrument]\ntimeout_s = 10.0\n"
#: The example campaigns the harness kills, with the grid sizes that keep one run short.
EXAMPLES = (("half_diff.toml", "half_diff.h5", {"n_theta_h": 4, "n_theta_d": 4, "n_phi_d": 4}),
            ("grid_reduced.toml", "grid_reduced.h5", {}),
            ("warped.toml", "warped.h5", {"n_theta_h": 16, "n_theta_i": 3, "resolution": 6}),
            ("refine.toml", "refine.h5", {"max_level": 3}))

#: Log fields compared bit for bit (``t_wall`` is wall time; ``batch``, ``batch_rows`` depend on the cut).
LOG_FIELDS = ("seq", "commanded", "actual", "value", "uncertainty", "range", "flags", "t_instrument")


@dataclass
class Outcome:
    """What one kill left and what its resume gave."""

    moment_s: float
    phase: str
    opened: bool
    resumed: bool
    identical: bool
    problem: str = ""


@dataclass
class Report:
    """All outcomes of one campaign, with the reference run's wall time."""

    campaign: str
    reference_s: float
    outcomes: list[Outcome] = field(default_factory=list)

    def count(self, predicate: Callable[[Outcome], bool]) -> int:
        return sum(1 for o in self.outcomes if predicate(o))

    def phases(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for o in self.outcomes:
            out[o.phase] = out.get(o.phase, 0) + 1
        return out


def shrunk_example(example: str, sizes: dict[str, int], folder: pathlib.Path) -> pathlib.Path:
    """Copy ``examples/<example>`` into ``folder`` with its grid ``sizes`` set and
    :data:`SLOW_MACHINE` appended; returns the copy's path."""
    text = (pathlib.Path(__file__).resolve().parents[1] / "examples" / example).read_text()
    for key, n in sizes.items():
        text, count = re.subn(rf"^{key} = \d+", f"{key} = {n}", text, flags=re.M)
        if count != 1:
            raise ValueError(f"{example}: no single '{key} = N' line to set")
    if "[instrument]" in text:
        raise ValueError(f"{example} has its own [instrument] table")
    folder.mkdir(parents=True, exist_ok=True)
    (folder / example).write_text(text + SLOW_MACHINE)
    return folder / example


def _child(argv: list[str], workdir: pathlib.Path, log: str | None = None) -> int:
    """Fork a child that runs ``gonio`` with ``argv`` in ``workdir``; returns its pid.

    Its output goes to ``workdir / log`` when given (read back when it fails), else nowhere;
    an exception that ``gonio``'s own handler does not turn into an exit status has its
    traceback printed there (the child's ``os._exit`` would otherwise swallow it) and exits 1.
    """
    pid = os.fork()
    if pid:
        return pid
    code = 1
    try:
        os.chdir(workdir)
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        sink = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644) if log else os.open(os.devnull, os.O_WRONLY)
        os.dup2(sink, 1)
        os.dup2(sink, 2)
        from gonio.cli import main

        code = main(argv)
    except SystemExit as exc:  # argparse's and gonio's own exits keep their status
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:  # noqa: BLE001 - os._exit below would swallow the traceback: print it
        traceback.print_exc()
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def _wait(pid: int, timeout_s: float) -> int | None:
    """Exit status of ``pid`` within ``timeout_s`` (killed and None past it)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status)
        time.sleep(0.01)
    os.kill(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
    return None


#: Groups of a campaign file that hold results (grid tables, warped tables, NDFs, refined trees).
RESULT_ROOTS = ("tables", "warped", "ndf", "refined")


def _results(path: pathlib.Path) -> dict[str, np.ndarray]:
    """Every dataset under :data:`RESULT_ROOTS` of a file (closed, or as a kill left it), by its path."""
    import h5py

    from tables.h5safe import open_read

    arrays: dict[str, np.ndarray] = {}
    with open_read(path) as f:
        for root in RESULT_ROOTS:
            if root in f:
                f[root].visititems(lambda name, obj, root=root: arrays.__setitem__(f"{root}/{name}", obj[()])
                                   if isinstance(obj, h5py.Dataset) else None)
    return arrays


def _has_result(arrays: dict[str, np.ndarray], table: str) -> bool:
    return any(key.split("/")[1] == table for key in arrays)


def _snapshot(path: pathlib.Path, table: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The log rows and every result array of a finished campaign file (grid, warped, NDF or refined)."""
    from tables.store import CampaignReader

    with CampaignReader(path) as reader:
        rows = reader.readings()
    arrays = _results(path)
    if not _has_result(arrays, table):
        raise RuntimeError(f"{path}: no result named {table!r} under /{', /'.join(RESULT_ROOTS)}")
    return rows, arrays


def same(a: tuple[np.ndarray, dict], b: tuple[np.ndarray, dict]) -> str:
    """'' when two snapshots are bit-identical, else what differs."""
    (rows_a, tab_a), (rows_b, tab_b) = a, b
    if rows_a.shape != rows_b.shape:
        return f"log has {rows_b.shape[0]} rows, reference {rows_a.shape[0]}"
    for name in LOG_FIELDS:
        if rows_a[name].tobytes() != rows_b[name].tobytes():
            return f"log field {name} differs"
    if tab_a.keys() != tab_b.keys():
        return f"table arrays {sorted(tab_b)} vs {sorted(tab_a)}"
    for name in tab_a:
        if tab_a[name].tobytes() != tab_b[name].tobytes():
            return f"table {name} differs"
    return ""


def phase_of(path: pathlib.Path, table: str, reference_rows: int) -> str:
    """Which part of a run a kill hit, read from the file it left.

    ``start-up`` (no file yet), ``acquisition`` (log shorter than the reference's),
    ``gridding`` (whole log, no table yet), ``finishing`` (table written: error, preview,
    compaction), ``after close`` (the run had ended).
    """
    import tables
    from tables.store import CampaignReader

    if not path.exists():
        return "start-up"
    with CampaignReader(path) as reader:
        n = len(reader.readings())
    if n < reference_rows:
        return "acquisition"
    with tables.open(path) as tf:
        gridded = table in tf
    return "finishing" if gridded or _has_result(_results(path), table) else "gridding"


def _opens(path: pathlib.Path) -> str:
    """'' when the file a kill left (if any) opens for reading, else the error."""
    if not path.exists():
        return ""
    import tables
    from tables.store import CampaignReader

    try:
        with CampaignReader(path) as reader:
            reader.readings()
        with tables.open(path) as tf:
            for name in tf:
                tf[name]
        _results(path)  # every grid, warped, NDF and refined dataset reads
    except Exception as exc:  # noqa: BLE001 - any failure to open is the finding
        return f"{type(exc).__name__}: {exc}"
    return ""


@dataclass
class _Slot:
    workdir: pathlib.Path
    moment: float
    pid: int
    started: float
    ended_by_itself: bool = False


def kill_and_resume(campaign: pathlib.Path, output: str, table: str, moments: int, seed: int,
                    scratch: pathlib.Path, parallel: int = 2, timeout_s: float = 300.0) -> Report:
    """Kill ``gonio run campaign`` at ``moments`` seeded instants and check every resume.

    Runs :func:`harness` in a fresh interpreter (see the module docstring) and returns its
    report; the parameters are :func:`harness`'s.
    """
    args = {"campaign": str(pathlib.Path(campaign).resolve()), "output": output, "table": table, "moments": moments,
            "seed": seed, "scratch": str(pathlib.Path(scratch).resolve()), "parallel": parallel, "timeout_s": timeout_s}
    root = pathlib.Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run([sys.executable, "-m", "gonio.crashtest"], input=json.dumps(args), capture_output=True,
                          text=True, env=env, cwd=root, timeout=timeout_s * (2 * moments + 4))
    if proc.returncode != 0:
        raise RuntimeError(f"the kill harness failed (exit {proc.returncode}): {proc.stderr[-2000:]}")
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    return Report(data["campaign"], data["reference_s"], [Outcome(**o) for o in data["outcomes"]])


def harness(campaign: pathlib.Path, output: str, table: str, moments: int, seed: int,
            scratch: pathlib.Path, parallel: int = 2, timeout_s: float = 300.0) -> Report:
    """Kill ``gonio run campaign`` at ``moments`` seeded instants and check every resume
    (in this process, which must not have run a numba parallel kernel).

    Parameters
    ----------
    campaign : the campaign TOML (its folder is copied per run, so ``output`` is relative)
    output, table : the output file name and the table name the campaign writes
    moments : how many kills
    seed : seeds the instants
    scratch : a folder for the runs (one subfolder per moment, removed when it passed)
    parallel : runs at a time
    timeout_s : bound on every child
    """
    campaign, scratch = pathlib.Path(campaign), pathlib.Path(scratch)
    ref_dirs = [scratch / f"reference{k}" for k in range(parallel)]
    for ref_dir in ref_dirs + [scratch / "warm-up"]:
        shutil.copytree(campaign.parent, ref_dir, dirs_exist_ok=True)
    # an untimed run first: in a fresh clone it compiles the numba kernels (a minute), which
    # would stretch the reference's time and put every kill after the run's end
    _wait(_child(["run", campaign.name], scratch / "warm-up"), timeout_s)
    t0 = time.monotonic()  # timed ``parallel`` at once, as the killed runs go, so the moments span them
    pids = [_child(["run", campaign.name], ref_dir) for ref_dir in ref_dirs]
    codes = [_wait(pid, timeout_s) for pid in pids]
    report = Report(campaign.name, time.monotonic() - t0)
    if any(code != 0 for code in codes):
        raise RuntimeError(f"a reference run of {campaign} failed with exit status {codes}")
    reference = _snapshot(ref_dirs[0] / output, table)
    for other in ref_dirs[1:]:
        if same(reference, _snapshot(other / output, table)):
            raise RuntimeError(f"two uninterrupted runs of {campaign} differ: the campaign is not reproducible")
    # stratified: one seeded instant in each of ``moments`` equal slices of the run, so every
    # phase longer than a slice gets a kill (uniform draws left acquisition without one at
    # 25 moments on a loaded machine)
    rng = random.Random(seed)
    span = 1.05 * report.reference_s / moments
    killed = _kill_all([(k + rng.random()) * span for k in range(moments)],
                       campaign, output, scratch, parallel)
    outcomes = [_inspect(slot, output, table, reference) for slot in killed]
    _resume_all([(s, o) for s, o in zip(killed, outcomes) if o.opened], campaign.name, output, table,
                reference, parallel, timeout_s)
    report.outcomes = outcomes
    return report


def _kill_all(instants: list[float], campaign: pathlib.Path, output: str, scratch: pathlib.Path,
              parallel: int) -> list[_Slot]:
    """Start a run per instant (``parallel`` at a time) and SIGKILL each at its instant."""
    pending, running, done = list(enumerate(instants)), [], []
    while pending or running:
        while pending and len(running) < parallel:
            k, moment = pending.pop(0)
            work = scratch / f"kill{k:03d}"
            shutil.copytree(campaign.parent, work, dirs_exist_ok=True)
            (work / output).unlink(missing_ok=True)
            running.append(_Slot(work, moment, _child(["run", campaign.name], work), time.monotonic()))
        running.sort(key=lambda s: s.started + s.moment)
        slot = running.pop(0)
        time.sleep(max(0.0, slot.started + slot.moment - time.monotonic()))
        finished, _ = os.waitpid(slot.pid, os.WNOHANG)
        slot.ended_by_itself = bool(finished)
        if not finished:
            os.kill(slot.pid, signal.SIGKILL)
            os.waitpid(slot.pid, 0)
        done.append(slot)
    return done


def _inspect(slot: _Slot, output: str, table: str, reference) -> Outcome:
    """Whether the file a kill left opens, and which phase the kill hit."""
    path = slot.workdir / output
    problem = _opens(path)
    if problem:
        phase = "unreadable"
    elif slot.ended_by_itself:
        phase = "after close"
    else:
        phase = phase_of(path, table, reference[0].shape[0])
    return Outcome(slot.moment, phase, not problem, False, False, problem)


def _resume_all(jobs: list, name: str, output: str, table: str, reference, parallel: int,
                timeout_s: float) -> None:
    """``gonio run --resume`` every killed run (``parallel`` at a time) and compare it."""
    while jobs:
        batch, jobs = jobs[:parallel], jobs[parallel:]
        pids = [(_child(["run", name, "--resume"], slot.workdir, "resume.log"), slot, outcome)
                for slot, outcome in batch]
        for pid, slot, outcome in pids:
            code = _wait(pid, timeout_s)
            outcome.resumed = code == 0
            if not outcome.resumed:
                said = (slot.workdir / "resume.log").read_text(errors="replace")[-1500:]
                outcome.problem = f"--resume exited {code}: {said}"
                continue
            outcome.problem = same(reference, _snapshot(slot.workdir / output, table))
            outcome.identical = not outcome.problem
            if outcome.identical:
                shutil.rmtree(slot.workdir, ignore_errors=True)


if __name__ == "__main__":  # the fresh interpreter of kill_and_resume: arguments on stdin, report on stdout
    _report = harness(**json.loads(sys.stdin.read()))
    print(json.dumps({"campaign": _report.campaign, "reference_s": _report.reference_s,
                      "outcomes": [asdict(o) for o in _report.outcomes]}))
