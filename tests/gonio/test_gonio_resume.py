"""Crash safety: a campaign killed with SIGKILL (or paused with Ctrl-C) resumes without losing
or repeating a reading, and ends with the table an uninterrupted run gives, bit for bit.

The instrument is the default, noisy one.  Its noise, stage errors and drift are drawn from
counters and a clock that restart with each mock process; on resume the runner re-sends
the logged commands to the fresh mock (values discarded, nothing logged:
``Session.restore_simulator``), so the simulation continues exactly as if it had never
stopped.  Resuming itself - every planned reading logged exactly once, logged readings
never re-measured - is checked on the log.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from collections import Counter

import numpy as np
import pytest

import tables
from gonio.campaign import run_campaign
from gonio.campaign.file import load_campaign
from gonio.campaign.log import pose_key
from gonio.campaign.plan import build_plan
from gonio.messages import Measure
from gonio_campaign_helpers import GGX_GOLD, to_toml, watchdog  # noqa: F401
from tables.store import FLAG_CALIBRATION, CampaignReader

PLAN = {"kind": "half_diff", "n_theta_h": 6, "n_theta_d": 6, "n_phi_d": 6, "batch_size": 16}
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _write(tmp_path, name: str, flush_every: int = 1) -> str:
    # A generous reply timeout: under load a slow reply would make the driver re-trigger a
    # reading, which shifts the mock's noise stream and so the table the test compares.
    doc = {"name": name, "seed": 5, "sample": GGX_GOLD, "plan": PLAN, "detector": {"integration_time_s": 0.05},
           "instrument": {"timeout_s": 10.0}, "output": {"file": f"{name}.h5", "flush_every": flush_every}}
    path = tmp_path / f"{name}.toml"
    path.write_text(to_toml(doc))
    return str(path)


def _start(toml: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "gonio.cli", "run", toml, "--resume", "--no-progress"]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _rows_now(path: str) -> int:
    """Rows in the log now, read without taking HDF5's file lock (so the writer never waits)."""
    import h5py

    try:
        with h5py.File(path, "r", libver="latest", swmr=True, locking=False) as f:
            return int(f["/log/readings"].shape[0])
    except Exception:  # noqa: BLE001 - not created yet, or mid-recovery
        return 0


def _wait_rows(proc: subprocess.Popen, path: str, target: int, timeout: float = 60.0) -> bool:
    """Wait until the log has ``target`` rows (True) or the process ended (False)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            return False
        if _rows_now(path) >= target:
            return True
        time.sleep(0.01)
    proc.kill()
    proc.wait(10)
    raise AssertionError(f"log never reached {target} rows")


def _planned_poses(campaign) -> Counter:
    return Counter(pose_key(m.pose) for m in build_plan(campaign.spec["plan"]) if isinstance(m, Measure))


@pytest.mark.parametrize("flush_every", [1, 5])
def test_sigkill_at_random_points_then_resume_gives_the_uninterrupted_table(tmp_path, flush_every):
    """SIGKILL the campaign subprocess at random log sizes (>= 3 times), resume, compare.

    With ``flush_every = 5`` a kill also loses readings that were taken but not yet logged;
    the resume measures them again and still gets the uninterrupted run's values.
    """
    toml = _write(tmp_path, "killed", flush_every)
    campaign = load_campaign(toml)
    out = str(campaign.output)
    planned = _planned_poses(campaign)
    rng = random.Random(2026)
    kills, last = 0, 0
    while kills < 3:
        proc = _start(toml)
        target = last + rng.randint(2, 15)
        if _wait_rows(proc, out, target):
            time.sleep(rng.uniform(0.0, 0.05))  # land anywhere in a reading, even mid-append
            proc.send_signal(signal.SIGKILL)
            proc.wait(10)
            proc.stdout.close(), proc.stderr.close()
            kills += 1
            last = _rows_now(out)
        else:
            _, err = proc.communicate(timeout=10)
            assert proc.returncode == 0, f"resumed run failed after {kills} kill(s): {err}"
            break
    assert kills >= 3, f"the campaign finished before it was killed 3 times ({kills})"
    final = _start(toml)
    stdout, stderr = final.communicate(timeout=90)
    assert final.returncode == 0, stderr
    assert "replayed from the log" in stdout

    with CampaignReader(out) as r:
        rows = r.readings()
    meas = rows[(rows["flags"] & FLAG_CALIBRATION) == 0]
    logged = Counter(pose_key(p) for p in meas["commanded"])
    assert logged == planned, "every planned reading must be logged exactly once"
    assert np.array_equal(rows["seq"], np.arange(len(rows)))

    clean_toml = _write(tmp_path, "clean", flush_every)
    run_campaign(load_campaign(clean_toml), progress=False)
    a = tables.open(str(load_campaign(clean_toml).output))["measured"]
    b = tables.open(out)["measured"]
    assert np.array_equal(np.asarray(a.mask), np.asarray(b.mask))
    assert np.array_equal(np.asarray(a.values), np.asarray(b.values))
    assert np.array_equal(np.asarray(a.uncertainty), np.asarray(b.uncertainty))
    with CampaignReader(str(load_campaign(clean_toml).output)) as r:
        clean_rows = r.readings()
    for name in ("commanded", "actual", "value", "uncertainty", "range", "flags", "t_instrument"):
        assert np.array_equal(clean_rows[name], rows[name]), name


def test_ctrl_c_pauses_cleanly_and_resume_finishes(tmp_path):
    """SIGINT: the current reading is flushed, the exit status is 130, --resume completes."""
    toml = _write(tmp_path, "paused")
    out = str(load_campaign(toml).output)
    proc = _start(toml)
    assert _wait_rows(proc, out, 12)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130, stderr
    assert "PAUSED" in stdout
    paused_rows = _rows_now(out)
    assert paused_rows >= 12
    with CampaignReader(out) as r:  # the pause closed the file cleanly: a plain reader opens it
        assert len(r.readings()) == paused_rows
    final = _start(toml)
    stdout, stderr = final.communicate(timeout=90)
    assert final.returncode == 0, stderr
    assert f"({paused_rows - 6} replayed from the log)" in stdout  # 6 calibration rows


def test_pause_from_the_api_and_resume_with_a_scheduled_order(tmp_path):
    """Replay is by pose: a resumed batch the scheduler orders differently still gets every
    logged reading back once, and only the missing ones are measured."""
    import threading

    from gonio_campaign_helpers import StopAfter, make_campaign

    plan = {**PLAN, "order": "scheduled", "batch_size": 40}
    campaign = make_campaign(tmp_path, "sched", plan=plan)
    stop = threading.Event()

    first = run_campaign(campaign, stop=stop, progress=StopAfter(stop, 20))  # a pause after 20 readings
    assert first.paused and first.readings == 20
    second = run_campaign(campaign, resume=True, progress=False)
    assert not second.paused and second.replayed == 20
    with CampaignReader(str(campaign.output)) as r:
        rows = r.readings()
    meas = rows[(rows["flags"] & FLAG_CALIBRATION) == 0]
    assert Counter(pose_key(p) for p in meas["commanded"]) == _planned_poses(campaign)


def test_resume_refuses_a_changed_campaign(tmp_path, capsys):
    from gonio.cli import main

    toml = _write(tmp_path, "changed")
    campaign = load_campaign(toml)
    run_campaign(campaign, progress=False)
    before = campaign.output.read_bytes()
    text = open(toml).read().replace("n_theta_h = 6", "n_theta_h = 4")
    open(toml, "w").write(text)
    assert main(["run", toml, "--resume", "--no-progress"]) == 1
    assert "different campaign spec" in capsys.readouterr().err
    assert campaign.output.read_bytes() == before  # the refused resume left the file untouched
