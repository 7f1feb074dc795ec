"""``gonio study`` on Dask: a local cluster of 2 worker processes gives the serial points bit for
bit, streams each acquisition to the log, resumes an interrupted study, survives a killed
worker; an unreachable scheduler fails fast and writes nothing.

The cluster (one per module, started and torn down by a fixture) runs the tiny study of
``gonio_study_helpers`` swept over three plans and two integration times, each table as
measured and with the instrument's cones divided out: 6 acquisitions, 24 points, a few
tenths of a second each once a worker is warm.
"""

from __future__ import annotations

import os
import signal
import time

import pytest

from gonio import cluster
from gonio.cli import main
from gonio.cluster import ClusterError, dask_client
from gonio.study import run_study
from gonio.study.log import LOG_NAME
from gonio.study.spec import StudyError
from gonio_study_helpers import csv_without_timing, is_acquisition_line, tiny_spec

#: The sweep of these tests: 3 plans x 2 integration times, each table as measured and deconvolved.
SWEEP = {"plans": ["reduced", "full", "scene"], "integration_s": [0.01, 0.1], "deconvolve": [False, True]}
ACQUISITIONS = 6
POINTS = ACQUISITIONS * 2 * 2  # (none, lossless) x (as measured, deconvolved)


@pytest.fixture(scope="module")
def client():
    """A local cluster of 2 worker processes for the module."""
    start = time.perf_counter()
    with dask_client(workers=2) as dask:
        dask.wait_for_workers(2, timeout=60)
        assert time.perf_counter() - start < 60.0
        yield dask


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """The study's CSV (without its wall-clock columns) run serially in this process."""
    out = tmp_path_factory.mktemp("serial")
    run_study(tiny_spec(out, **SWEEP))
    return csv_without_timing(out / "study.csv")


def _stop_after_first(line: str) -> None:
    """A progress sink that interrupts the study once one acquisition is logged (a Ctrl-C)."""
    if is_acquisition_line(line):
        raise KeyboardInterrupt


def _spec_file(path, spec):
    """``spec`` (flat: strings, numbers, lists of them, lists of flat tables) as a TOML ``[study]``."""
    def toml(v):
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {toml(x)}" for k, x in v.items()) + " }"
        if isinstance(v, list):
            return "[" + ", ".join(toml(x) for x in v) + "]"
        return f'"{v}"' if isinstance(v, str) else repr(v).lower() if isinstance(v, bool) else repr(v)

    path.write_text("[study]\n" + "".join(f"{k} = {toml(v)}\n" for k, v in spec.items() if k != "out"))
    return str(path)


def test_a_study_on_two_workers_equals_the_serial_run(client, serial, tmp_path):
    out = tmp_path / "out"
    spec_file = _spec_file(tmp_path / "spec.toml", tiny_spec(out, **SWEEP))
    assert main(["study", spec_file, "--out", str(out), "--scheduler", client.scheduler.address, "--quiet"]) == 0
    assert csv_without_timing(out / "study.csv") == serial
    assert not (out / LOG_NAME).exists()  # the log goes once the artefacts are written
    lines: list[str] = []
    result = run_study(tiny_spec(tmp_path / "api", **SWEEP), progress=lines.append, client=client)
    assert csv_without_timing(tmp_path / "api" / "study.csv") == serial
    assert len(result.rows) == len(serial) == POINTS
    assert sum(map(is_acquisition_line, lines)) == ACQUISITIONS
    assert "with 2 worker(s)" in lines[0]


def test_an_interrupted_study_resumes_without_redoing_finished_acquisitions(client, serial, tmp_path):
    spec = tiny_spec(tmp_path, **SWEEP)
    with pytest.raises(KeyboardInterrupt):
        run_study(spec, progress=_stop_after_first, client=client)
    log = tmp_path / LOG_NAME
    assert len(log.read_bytes().splitlines()) == 2  # the header and the first acquisition to finish
    assert not (tmp_path / "study.csv").exists()
    with open(log, "ab") as fh:  # a kill in the middle of writing the next one
        fh.write(b'{"key":"0002:full:n=4:aperture=0.0:t=0.01","rows":[{"sample":"gold')
    lines: list[str] = []
    run_study(spec, progress=lines.append, client=client)
    assert sum(map(is_acquisition_line, lines)) == ACQUISITIONS - 1  # only the missing ones ran
    assert any(line.startswith("resuming") and f"1 of {ACQUISITIONS}" in line for line in lines)
    assert csv_without_timing(tmp_path / "study.csv") == serial
    assert not log.exists()


def test_a_folder_holding_another_study_is_refused(tmp_path, capsys):
    spec = tiny_spec(tmp_path, integration_s=[0.01, 0.1])
    with pytest.raises(KeyboardInterrupt):
        run_study(spec, progress=_stop_after_first)  # serial: the log is the same
    log = (tmp_path / LOG_NAME).read_bytes()
    with pytest.raises(StudyError, match=rf"{tmp_path}: holds an unfinished study of another spec "
                                         r"\(study.partial.jsonl differs in integration_s\)"):
        run_study({**spec, "integration_s": [0.01, 1.0]})
    assert (tmp_path / LOG_NAME).read_bytes() == log and not (tmp_path / "study.csv").exists()
    assert main(["study", "--sample", "lambertian", "--out", str(tmp_path), "--serial", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path}: holds an unfinished study" in err
    assert "differs in codecs, label, methods, plans, queries, resolutions, sample)" in err


def test_an_unreachable_scheduler_fails_fast_naming_it_and_writes_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT_S", 1.0)
    out = tmp_path / "out"
    start = time.perf_counter()
    with pytest.raises(ClusterError, match="tcp://127.0.0.1:1"):
        run_study(tiny_spec(out), client="tcp://127.0.0.1:1")
    assert time.perf_counter() - start < 5.0
    assert not out.exists()
    assert main(["study", "--sample", "gold-ggx", "--out", str(out), "--scheduler", "tcp://127.0.0.1:1"]) == 1
    assert "tcp://127.0.0.1:1" in capsys.readouterr().err and not out.exists()
    with pytest.raises(SystemExit) as exc:  # a bad --workers is bad usage
        main(["study", "--sample", "gold-ggx", "--workers", "0"])
    assert exc.value.code == 2 and "workers must be an integer in 1.." in capsys.readouterr().err


def test_a_worker_killed_mid_run_changes_nothing(client, serial, tmp_path):
    """Runs last: the nanny restarts the killed worker, and the fixture waits for it."""
    killed: dict[str, object] = {}

    def kill_a_busy_worker(line: str) -> None:
        if killed or not is_acquisition_line(line):
            return
        busy = [worker for worker, keys in client.processing().items() if keys]
        if busy:
            pid = client.run(os.getpid, workers=busy[:1])[busy[0]]
            assert pid != os.getpid()
            killed.update(pid=pid, tasks=client.processing()[busy[0]])
            os.kill(pid, signal.SIGKILL)

    run_study(tiny_spec(tmp_path, **SWEEP), progress=kill_a_busy_worker, client=client)
    assert killed, "no worker was busy after the first acquisition"
    story = [event for key in killed["tasks"] for event in client.story(key) if event[0] == "scheduler"]
    assert any(tuple(event[2:4]) == ("processing", "released") for event in story)  # lost with the worker, rerun
    assert csv_without_timing(tmp_path / "study.csv") == serial
    client.wait_for_workers(2, timeout=60)
    assert killed["pid"] not in client.run(os.getpid).values()
