"""Dask clusters for the work that outgrows one process: studies and ground-truth tables.

:func:`dask_client` is the one way in.  With no scheduler it starts an embedded local
cluster of worker *processes* (one thread each, so numba kernels and the mock instrument's
ptys do not fight over the GIL, and one numba/BLAS thread: :data:`WORKER_ENV`), sized to the machine or to ``workers``; with an address
(``tcp://host:8786``) it connects to a real cluster started with ``dask scheduler`` and
``dask worker ADDRESS``; with a :class:`distributed.Client` it uses that client as given.
Nothing here schedules, pools or talks on a wire itself: Dask does (docs/scale.md).

:func:`task_seed` derives every task's random seed from the run's seed and the task's own
key (never from a shared stream), so results are identical whatever the number of workers
and the order in which tasks finish.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
from typing import Any, Callable, Iterable, Iterator, Mapping

from gonio.errors import GonioError

#: Most local worker processes :func:`dask_client` starts.
MAX_LOCAL_WORKERS = 256
#: Environment of local worker processes: one thread each for numba and BLAS, so that N
#: workers use N cores rather than N times all of them.
WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
#: Variables distributed's nanny puts in its workers' environment by default that local
#: workers go without.  ``MALLOC_TRIM_THRESHOLD_`` (64 KiB) turns off glibc's adaptive mmap
#: threshold, so every large numpy temporary is mmapped, faulted in and unmapped again:
#: measured, a study's acquisitions took 40 % more CPU on a worker than in one process
#: (9.4 s against 6.7 s, 14x the mmap calls) and the same CPU without it.
NANNY_ENV_UNSET = ("MALLOC_TRIM_THRESHOLD_",)
#: Seconds to wait for a scheduler at an address before giving up.
CONNECT_TIMEOUT_S = 5.0


class ClusterError(GonioError):
    """A Dask cluster could not be reached, started or used; the message names it."""


def local_workers(workers: int | None = None) -> int:
    """Worker processes for an embedded cluster: ``workers``, else the usable cores.

    Raises
    ------
    ClusterError
        ``workers`` is not an integer in 1..:data:`MAX_LOCAL_WORKERS`.
    """
    if workers is None:
        try:
            return max(1, len(os.sched_getaffinity(0)))
        except (AttributeError, OSError):  # pragma: no cover - not Linux
            return max(1, os.cpu_count() or 1)
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= MAX_LOCAL_WORKERS:
        raise ClusterError(f"workers must be an integer in 1..{MAX_LOCAL_WORKERS}; got {workers!r}")
    return workers


def _connect(address: str, timeout_s: float) -> Any:
    from distributed import Client

    if not isinstance(address, str) or not address.strip():
        raise ClusterError(f"scheduler address must be a non-empty string such as tcp://host:8786; got {address!r}")
    try:
        return Client(address, timeout=timeout_s, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ClusterError(f"cannot reach the Dask scheduler at {address!r} within {timeout_s:g} s: "
                           f"{type(exc).__name__}: {exc}") from None


@contextlib.contextmanager
def dask_client(scheduler: Any = None, workers: int | None = None, *,
                timeout_s: float = CONNECT_TIMEOUT_S) -> Iterator[Any]:
    """A :class:`distributed.Client` for the duration of a ``with`` block.

    Parameters
    ----------
    scheduler : None, str or distributed.Client
        None: an embedded local cluster of worker processes (closed on exit); an address
        string: that cluster (the client is closed on exit, the cluster is not); a Client:
        used as is and left open.
    workers : int, optional
        Worker processes of the local cluster (default: the usable cores).  Refused with
        an address or a client, whose cluster has its own workers.
    timeout_s : float
        Seconds to wait for a scheduler at an address.

    Raises
    ------
    ClusterError
        The address cannot be reached in time, ``workers`` is out of range or given
        with a remote cluster.
    """
    if scheduler is not None and workers is not None:
        raise ClusterError("workers sizes the local cluster only; a scheduler address or client has its own workers")
    if scheduler is not None and not isinstance(scheduler, str):
        yield scheduler
        return
    if isinstance(scheduler, str):
        client = _connect(scheduler, timeout_s)
        try:
            yield client
        finally:
            client.close()
        return
    n = local_workers(workers)
    import dask
    from distributed import Client, LocalCluster

    with dask.config.set({f"distributed.nanny.pre-spawn-environ.{k}": None for k in NANNY_ENV_UNSET}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                               silence_logs=logging.ERROR, env=dict(WORKER_ENV))
    try:
        client = Client(cluster, set_as_default=False)
    except BaseException:
        cluster.close()
        raise
    try:
        yield client
    finally:
        client.close()
        cluster.close()


_PROCESS_CACHE: dict[str, Any] = {}


def _plain(value: Any) -> Any:
    """JSON for what a spec may hold besides plain values: arrays in full (``str`` would elide them)."""
    tolist = getattr(value, "tolist", None)
    return tolist() if callable(tolist) else repr(value)
#: Objects a process keeps for its tasks (a worker serving many runs forgets the older ones).
MAX_CACHED = 4


def process_cached(spec: Mapping[str, Any], build: Callable[[Mapping[str, Any]], Any]) -> Any:
    """``build(spec)``, built once per process and kept for later tasks (keyed by the JSON of
    ``spec``): a worker builds a sample from its spec instead of receiving it pickled."""
    key = f"{getattr(build, '__qualname__', build)!s}:{json.dumps(spec, sort_keys=True, default=_plain)}"
    if key not in _PROCESS_CACHE:
        if len(_PROCESS_CACHE) >= MAX_CACHED:
            _PROCESS_CACHE.clear()
        _PROCESS_CACHE[key] = build(spec)
    return _PROCESS_CACHE[key]


def stream(client: Any, tasks: Iterable[tuple[str, Callable, tuple]], window: int | None = None,
           retries: int = 0) -> Iterator[tuple[str, Any]]:
    """Run ``tasks`` ((key, function, args) each) on ``client``; yield ``(key, result)`` as
    each finishes, in whatever order.

    Parameters
    ----------
    window : int, optional
        Tasks in flight at once (None: all submitted at once).  Bounds what results can
        pile up on the client: a writer keeps memory to ``window`` results.
    retries : int
        Dask reruns of a task that raised (a task whose worker died is always rerun, up to
        distributed's ``scheduler.allowed-failures``).

    Raises
    ------
    ClusterError
        A task was on too many workers that died (``KilledWorker``), naming its key.

    Notes
    -----
    Tasks still pending when the generator is closed (the caller was interrupted) are cancelled.
    """
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    queue = iter(tasks)
    limit = None if window is None else max(1, int(window))
    pending: dict[Any, str] = {}

    def submit(task: tuple[str, Callable, tuple]) -> Any:
        key, fn, args = task
        future = client.submit(fn, *args, key=key, retries=retries)
        pending[future] = key
        return future

    from distributed.client import FutureCancelledError

    try:
        first = [submit(t) for t in (queue if limit is None else (t for _, t in zip(range(limit), queue)))]
        flying = as_completed(first, loop=client.loop)
        for future in flying:
            key = pending.pop(future)
            try:
                result = future.result()
            except KilledWorker as exc:
                raise ClusterError(f"task {key}: every worker that ran it died ({exc})") from None
            except FutureCancelledError as exc:
                raise ClusterError(f"task {key} was cancelled on the cluster ({exc})") from None
            future.release()
            if limit is not None:
                nxt = next(queue, None)
                if nxt is not None:
                    flying.add(submit(nxt))
            yield key, result
    finally:
        if pending:
            client.cancel(list(pending))


def task_seed(seed: int, key: str) -> int:
    """A 63-bit seed for the task ``key`` of a run seeded with ``seed``.

    SHA-256 of the two (not Python's ``hash``, which is salted per process), so the same
    key gets the same seed in every process, on every machine, in every order.
    """
    digest = hashlib.sha256(f"{int(seed)}\x00{key}".encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


def describe(client: Any) -> str:
    """One line naming the cluster a client talks to and its worker count."""
    try:
        n = len(client.scheduler_info(n_workers=-1).get("workers", {}))
    except TypeError:  # older distributed: no n_workers keyword
        n = len(client.scheduler_info().get("workers", {}))
    return f"Dask scheduler {client.scheduler.address} with {n} worker(s)"


__all__ = ["ClusterError", "dask_client", "stream", "process_cached", "local_workers", "task_seed", "describe", "MAX_LOCAL_WORKERS",
           "NANNY_ENV_UNSET", "CONNECT_TIMEOUT_S"]
