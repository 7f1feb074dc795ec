"""Studies on a Dask cluster: one task per acquisition, its points sent back to the client.

:func:`dask_points` submits one task (:func:`acquisition_task`) per
:class:`~gonio.study.sweep.AcquisitionKey` to a :class:`distributed.Client`
(:func:`gonio.cluster.dask_client` gives one: an embedded local cluster, or a real one by
address) and yields each acquisition's points as its task finishes, in whatever order they
finish; the caller logs them (:mod:`gonio.study.log`) and puts them back in sweep order.
Nothing here pools, schedules or talks on a wire: Dask does.

* **No sample on the wire.**  A task gets the resolved sample *table* (a small dict) and
  the validated spec, never the client's ground-truth object: each worker process builds
  the sample itself, once, and keeps it for the next tasks of the same sample
  (:func:`worker_truth`).  A measured sample names its file by absolute path, so the file
  must be at that path on every worker.
* **Same numbers anywhere.**  A task depends on its arguments only
  (:func:`gonio.study.sweep.acquisition_points`: the instrument's noise and the metrics are
  seeded with the spec's ``seed``, as in a serial study, and numba and OpenBLAS run on one
  thread), so its points are the serial ones bit for bit, whatever the number of workers
  and the order they finish in; only :data:`gonio.study.plots.TIMING_COLUMNS` differ.
* **A dying worker loses nothing.**  The scheduler gives the tasks of a worker that dies to
  another (up to distributed's ``scheduler.allowed-failures``, then :class:`ClusterError`
  naming the acquisition); results reach the log through the client only.
"""

from __future__ import annotations

import uuid
from typing import Any, Iterator, Mapping, Sequence

from gonio.cluster import process_cached, stream
from gonio.study.sweep import AcquisitionKey, acquisition_points, build_truth

def worker_truth(sample: Mapping[str, Any]) -> Any:
    """The ground truth of the sample table ``sample``, built once per process and kept
    (:func:`gonio.cluster.process_cached`)."""
    return process_cached(sample, build_truth)


def acquisition_task(sample: Mapping[str, Any], spec: Mapping[str, Any],
                     key: AcquisitionKey) -> tuple[list[dict[str, Any]], str]:
    """One acquisition's points and progress line, on a worker (see the module docstring).

    Parameters
    ----------
    sample : dict
        The resolved sample table (:func:`gonio.study.spec.sample_spec`).
    spec : dict
        The validated spec, with ``label``.
    key : AcquisitionKey
        Which acquisition.
    """
    return acquisition_points(worker_truth(sample), spec, key)


def dask_points(client: Any, sample: Mapping[str, Any], spec: Mapping[str, Any],
                keys: Sequence[AcquisitionKey]) -> Iterator[tuple[AcquisitionKey, list[dict[str, Any]], str]]:
    """Run the acquisitions ``keys`` as Dask tasks; yield ``(key, rows, line)`` as each finishes.

    Parameters
    ----------
    client : distributed.Client
        The cluster to run on.
    sample, spec
        As for :func:`acquisition_task`.
    keys : sequence of AcquisitionKey
        The acquisitions to run (one task each).

    Raises
    ------
    ClusterError
        An acquisition's task was on too many workers that died (``KilledWorker``).
    Exception
        Whatever an acquisition raised, as a serial study would raise it.

    Notes
    -----
    Tasks still pending when the generator is closed (the caller was interrupted) are cancelled.
    """
    run = uuid.uuid4().hex[:12]  # this run's task names; a rerun never meets a cancelled task
    by_name = {f"gonio-study-{run}-{key.name}": key for key in keys}
    tasks = [(name, acquisition_task, (sample, spec, key)) for name, key in by_name.items()]
    for name, (rows, line) in stream(client, tasks):
        yield by_name[name], rows, line


__all__ = ["dask_points", "acquisition_task", "worker_truth"]
