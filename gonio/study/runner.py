"""Run a study: its acquisitions in this process or on Dask, logged as they finish, then its artefacts.

:func:`run_study` is the one way in.  Each acquisition (an
:class:`~gonio.study.sweep.AcquisitionKey`) runs either in this process, one after another
(no ``client`` and no ``workers``: the serial study), or as one Dask task on a cluster
(:mod:`gonio.study.distributed`).  Either way every finished acquisition is appended to the
output folder's log (:mod:`gonio.study.log`) by this process, so a study that is interrupted
(Ctrl-C, a kill) resumes where it stopped when it is run again with the same spec; at the
end the points are put back in sweep order and ``study.csv``, ``study.md`` and the plots
are written (:func:`gonio.study.plots.write_artefacts`) and the log removed.
"""

from __future__ import annotations

import contextlib
import pathlib
import sys
import time
from typing import Any, Callable, Iterator, Mapping, Sequence

from gonio.study.log import StudyLog
from gonio.study.spec import check_study, sample_label, sample_spec
from gonio.study.sweep import AcquisitionKey, StudyResult, acquisition_points, build_truth, sweep_keys

#: A progress argument: None (silent), True (a tqdm bar on stderr) or a callable taking one line.
Progress = Callable[[str], Any] | bool | None


class _Sink:
    """Where progress goes: a callable's lines, or a tqdm bar over acquisitions (ETA) with lines above it."""

    def __init__(self, progress: Progress, total: int, done: int) -> None:
        self.call = progress if callable(progress) else None
        self.bar = None
        if progress is True:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=done, unit="acq", desc="study", file=sys.stderr,
                            dynamic_ncols=True, mininterval=0.5)

    def line(self, text: str, finished: bool = True) -> None:
        """Say ``text``; ``finished``: it ends an acquisition (the bar moves on)."""
        if self.bar is not None:
            self.bar.write(text, file=sys.stderr)
            if finished:
                self.bar.update(1)
        elif self.call is not None:
            self.call(text)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _points(truth: Any, sample: Mapping[str, Any], spec: Mapping[str, Any], keys: Sequence[AcquisitionKey],
            client: Any, workers: int | None,
            sink: _Sink) -> Iterator[tuple[AcquisitionKey, list[dict[str, Any]], str]]:
    """``(key, rows, line)`` of each of ``keys`` as it finishes: in this process, or on Dask."""
    if not keys:
        return
    if client is None and workers is None:
        for key in keys:
            yield (key, *acquisition_points(truth, spec, key))
        return
    from gonio import cluster
    from gonio.study.distributed import dask_points

    with cluster.dask_client(client, workers, timeout_s=cluster.CONNECT_TIMEOUT_S) as dask:
        sink.line(f"{len(keys)} acquisitions as tasks on {cluster.describe(dask)}", finished=False)
        yield from dask_points(dask, sample, spec, keys)


def run_study(spec: Mapping[str, Any], progress: Progress = None, client: Any = None,
              workers: int | None = None) -> StudyResult:
    """Run the study ``spec`` (see :mod:`gonio.study.spec`) and write its artefacts.

    Parameters
    ----------
    spec : dict
        The study spec (validated by :func:`gonio.study.spec.check_study`).
    progress : callable, True or None
        A callable gets one line of text per acquisition (and a line when the study resumes
        or goes to a cluster); True shows a tqdm bar over acquisitions with its ETA on stderr.
    client : distributed.Client or str, optional
        Run each acquisition as a Dask task on this client's cluster, or on the cluster of
        the scheduler at this address (``tcp://host:8786``).
    workers : int, optional
        Run on an embedded local cluster of this many worker processes (started as new
        interpreters: a calling script needs the ``if __name__ == "__main__":`` guard, as for
        any multiprocessing).  With neither ``client`` nor ``workers`` the study runs in this
        process, one acquisition after another.

    Returns
    -------
    StudyResult
        The points in sweep order (the same, bit for bit, however they ran, but for
        :data:`gonio.study.plots.TIMING_COLUMNS`) and the artefacts' paths.

    Raises
    ------
    StudyError
        A bad spec (the message names the key), or an output folder holding an unfinished
        study of another spec (nothing is run).
    ClusterError
        The cluster cannot be reached (within :data:`gonio.cluster.CONNECT_TIMEOUT_S`;
        nothing is written), started, or keeps losing a task's workers.

    Notes
    -----
    Every finished acquisition is in ``out/study.partial.jsonl`` before the next progress
    line: run the same spec again after an interruption and only the missing acquisitions
    run.  The log is removed once the artefacts are written.
    """
    from gonio.study.plots import write_artefacts

    start = time.perf_counter()
    full = check_study(spec)
    full["label"] = sample_label(full["sample"])
    sample = sample_spec(full["sample"])
    truth = build_truth(sample)  # a bad sample fails here, before any cluster or file
    keys = sweep_keys(full)
    out = pathlib.Path(full["out"])
    log = StudyLog(out, {**full, "sample": sample}, [k.name for k in keys])
    todo = [k for k in keys if k.name not in log.finished]
    sink = _Sink(progress, len(keys), len(keys) - len(todo))
    if len(todo) < len(keys):
        sink.line(f"resuming the study in {out}: {len(keys) - len(todo)} of {len(keys)} acquisitions are in "
                  f"{log.path.name}", finished=False)
    try:
        with log, contextlib.closing(_points(truth, sample, full, todo, client, workers, sink)) as points:
            for key, rows, line in points:
                log.append(key.name, rows)
                sink.line(line)
    finally:
        sink.close()
    result = StudyResult(full, [row for key in keys for row in log.finished[key.name]])
    result.wall_s = time.perf_counter() - start
    result.files = write_artefacts(result.rows, out, full, result.wall_s)
    log.remove()
    return result


__all__ = ["run_study", "Progress"]
