"""``gonio tabulate``: a table of any sample, any size, evaluated chunk by chunk as Dask tasks.

A sample (analytic, measured, or a Monte Carlo ground truth such as ``microsurface``) is
evaluated at the nodes of a grid layout, one storage chunk per task
(:func:`tables.h5build.grid_chunks`: one axis-0 slab, split along axis 1 at 4 MiB), on a
Dask cluster (:func:`gonio.cluster.dask_client`: embedded local cluster by default, a
scheduler address for a real one).  Only this process writes: finished chunks stream into
:class:`tables.h5build.GridBuild`, at most ``window`` chunks in flight, so the writer's
memory stays a few chunks whatever the table's size.  A killed run resumes from the chunks
it wrote; a worker that dies mid-task has its task rerun by Dask.

A Monte Carlo sample answered from a beam grid (``incidence_nodes``: one beam per θi,
:class:`sim.brdf.beam_grid.BeamGrid`) is traced one task per beam; the grid is then filled
in this process and the chunks are looked up here, so a MERL-layout table costs its
beams, spread over the cluster, and not one beam per node.

Every chunk is a pure function of the sample spec and its slices, so the table is the same,
bit for bit, as :meth:`tables.Table.from_brdf` and as any other run, whatever the number of
workers and the order in which they finish.  Layouts and the node counts a resolution
gives (θ axes over [0°, 90°], φ axes over their period, cells of ``resolution`` degrees;
θh on MERL's square-root warp):

==============  ======================================  ==============================
layout          axes                                    nodes at 1°
==============  ======================================  ==============================
``spherical4``  θi, φi, θo, φo                          90 × 360 × 90 × 360
``halfdiff4``   θh, φh, θd, φd                          90 × 360 × 90 × 360
``halfdiff3u``  θh, θd, φd over [0, 2π) (isotropic)     90 × 90 × 360
``halfdiff3``   θh, θd, φd over [0, π) (MERL; reciprocal)  90 × 90 × 180
``warped``      θi (, φi) × unit square (RGL, VNDF-warped)  91 (× 360) × square²
==============  ======================================  ==============================

Layouts that fold a symmetry take only a sample that declares it (measured data never
declare reciprocity), as :meth:`tables.Table.from_brdf`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import time
import uuid
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Mapping

import numpy as np
from numpy.typing import NDArray

from gonio.errors import UsageError
from tables.param import Parameterization, halfdiff3, halfdiff3u, halfdiff4, spherical4

LAYOUTS: dict[str, Callable[[int], Parameterization]] = {
    "spherical4": lambda n: spherical4(n, 4 * n, n, 4 * n),
    "halfdiff4": lambda n: halfdiff4(n, 4 * n, n, 4 * n),
    "halfdiff3u": lambda n: halfdiff3u(n, n, 4 * n),
    "halfdiff3": lambda n: halfdiff3(n, n, 2 * n),
}
#: Finest and coarsest cell sizes (degrees) ``gonio tabulate`` takes.
RESOLUTION_RANGE = (0.25, 30.0)


class TabulateError(UsageError, ValueError):
    """A tabulation request is malformed (layout, resolution, sample); the message names the key."""


def layout_param(layout: str, resolution_deg: float) -> Parameterization:
    """The grid of ``layout`` with cells of ``resolution_deg`` degrees (θ: 90°/resolution cells).

    Raises
    ------
    TabulateError
        Unknown layout, or a resolution outside :data:`RESOLUTION_RANGE` or not dividing 90°.
    """
    if layout not in LAYOUTS:
        raise TabulateError(f"layout: must be one of {', '.join(LAYOUTS)}; got {layout!r}")
    return LAYOUTS[layout](round(90.0 / _checked_resolution(resolution_deg)))


def _checked_resolution(resolution_deg: Any) -> float:
    """A cell size (deg) in :data:`RESOLUTION_RANGE` that divides 90° into whole cells."""
    lo, hi = RESOLUTION_RANGE
    r = float(resolution_deg) if isinstance(resolution_deg, (int, float)) and not isinstance(resolution_deg, bool) else math.nan
    if not lo <= r <= hi:
        raise TabulateError(f"resolution: must be a cell size in [{lo:g}, {hi:g}] degrees; got {resolution_deg!r}")
    n = round(90.0 / r)
    if abs(n * r - 90.0) > 1e-9 * 90.0:
        raise TabulateError(f"resolution: {r:g}° must divide 90° into whole cells (e.g. 0.5, 1, 2, 3, 5)")
    return r


def chunk_directions(param: Parameterization, s0: slice, s1: slice) -> tuple[NDArray, NDArray]:
    """Directions (wi, wo), shape (chunk grid + (3,)), of the nodes in axis slices ``s0``, ``s1``."""
    nodes = [a.nodes for a in param.axes]
    mesh = np.meshgrid(nodes[0][s0], nodes[1][s1], *nodes[2:], indexing="ij")
    return param.directions(np.stack(mesh, axis=-1))


def _sample(spec_json: str) -> Any:
    """The sample of a spec, built once per process (a worker keeps it between tasks)."""
    from gonio.cluster import process_cached
    from gonio.samples import sample_from_spec

    return process_cached(json.loads(spec_json), lambda spec: sample_from_spec(spec, where="sample"))


def evaluate_chunk(spec_json: str, param: Parameterization, k: int, s0: slice, s1: slice,
                   dtype: str) -> tuple[int, NDArray, NDArray]:
    """One task: chunk ``k`` of the table, ``(k, values (chunk + (C,)) as dtype, mask)``."""
    from tables.table import node_values

    values, mask = node_values(_sample(spec_json), *chunk_directions(param, s0, s1))
    return k, values.astype(dtype), mask


def evaluate_directions(spec_json: str, k: int, wi: NDArray, wo: NDArray) -> tuple[int, NDArray]:
    """One task of a warped tabulation: ``(k, f_r)`` at directions ``wi``, ``wo`` (..., 3) (float64)."""
    return k, _sample(spec_json).eval(wi, wo)


def warped_grid(brdf: Any, resolution_deg: float, square: int) -> Any:
    """The warped (RGL) grid of ``brdf``: θi every ``resolution_deg`` over [0°, 90°], one φi
    for an isotropic sample (else every ``resolution_deg`` over [-180°, 180°)), a
    ``square`` × ``square`` unit square, the NDF the model's own or recovered by retro-reflection."""
    from tables.warped import WarpGrid, _ndf_for

    r = _checked_resolution(resolution_deg)
    if isinstance(square, bool) or not isinstance(square, int) or not 4 <= square <= 256:
        raise TabulateError(f"square: the unit square's nodes per side must be an integer in [4, 256]; got {square!r}")
    theta = np.radians(np.linspace(0.0, 90.0, round(90.0 / r) + 1))
    phi = (0.0,) if getattr(brdf, "is_isotropic", False) else np.radians(np.arange(-180.0, 180.0, r))
    return WarpGrid.from_ndf(_ndf_for(brdf, None, (2, 128) if len(phi) == 1 else (128, 128)), theta, phi, square)


@dataclass
class TabulateResult:
    """What :func:`tabulate` did: ``path``, table ``name``, ``shape`` (grid + (C,)), ``chunks``
    in all and ``computed`` this run, ``file_bytes`` on disk, ``wall_s``, and ``cluster``."""

    path: str
    name: str
    shape: tuple[int, ...]
    chunks: int
    computed: int
    file_bytes: int
    wall_s: float
    cluster: str


#: Sample-spec keys that name a measured file.
FILE_KEYS = ("table", "merl", "rgl", "astm")


def _file_stamps(spec: Any) -> list[Any]:
    """(path, size, mtime) of every measured file the spec names, nested specs included."""
    out: list[Any] = []
    if isinstance(spec, Mapping):
        for key, value in sorted(spec.items()):
            if key in FILE_KEYS and isinstance(value, str):
                st = os.stat(value) if os.path.exists(value) else None
                out.append([value, st.st_size if st else None, st.st_mtime_ns if st else None])
            else:
                out += _file_stamps(value)
    elif isinstance(spec, (list, tuple)):
        for value in spec:
            out += _file_stamps(value)
    return out


def build_key(spec: Mapping[str, Any], layout: str, resolution_deg: float, dtype: str, name: str) -> str:
    """Identity of a tabulation, stored in its ``.partial`` so a resume never mixes two: the
    spec, layout, resolution, precision and name, the source tree that evaluates it
    (:func:`sim.numerics.source_hash`) and the size and time stamp of any measured file."""
    from sim.numerics import source_hash

    text = json.dumps({"sample": spec, "layout": layout, "resolution_deg": float(resolution_deg),
                       "dtype": dtype, "name": name, "sources": source_hash(), "files": _file_stamps(spec)},
                      sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def tabulate(spec: Mapping[str, Any], layout: str, resolution_deg: float, out: str | os.PathLike, *,
             name: str = "tabulated", dtype: str = "float32", filter: str = "gzip4", scheduler: Any = None,
             workers: int | None = None, serial: bool = False, window: int | None = None,
             progress: bool = True, assume: tuple[str, ...] = (), square: int = 32) -> TabulateResult:
    """Tabulate the sample ``spec`` on ``layout`` at ``resolution_deg`` into ``out`` (HDF5).

    Parameters
    ----------
    spec : mapping
        A sample spec (DESIGN.md; paths absolute, as every worker resolves them).
    layout, resolution_deg
        See :func:`layout_param`; or ``"warped"``: the RGL adaptive parameterization
        (:func:`warped_grid`), one task per incident direction, gathered in memory (its
        tables are small) and written to ``/warped/<name>`` when whole.
    square : int
        Unit-square nodes per side of the ``warped`` layout.
    out : path
        The table file; written only when the table is whole (``out.partial`` meanwhile).
    name : str
        Table name in the file (``/tables/<name>``).
    dtype : {"float32", "float64"}
        Storage precision (the model is evaluated in float64 and rounded once).
    filter : str
        Compression (:data:`tables.h5tables.FILTERS`).
    scheduler, workers
        As :func:`gonio.cluster.dask_client`.
    serial : bool
        Evaluate in this process, without Dask (the reference the cluster run must equal).
    window : int, optional
        Chunks in flight at once (default 2 per worker): bounds the writer's memory.
    progress : bool
        A tqdm bar with ETA on stderr.
    assume : tuple of str
        Symmetries to fold although the sample does not declare them.

    Raises
    ------
    TabulateError
        Bad layout, resolution, dtype or sample; a layout that folds an undeclared symmetry.
    gonio.cluster.ClusterError
        The scheduler cannot be reached (nothing is written).
    tables.errors.StoreError
        Not enough disk, a ``.partial`` of another tabulation, a live writer.
    """
    from tables.errors import GridError
    from tables.h5build import GridBuild
    from tables.table import check_folds

    start = time.perf_counter()
    if layout == "warped":
        return _tabulate_warped(spec, resolution_deg, square, os.fspath(out), name, (serial, scheduler, workers, window),
                                progress, start)
    param = layout_param(layout, resolution_deg)
    if dtype not in ("float32", "float64"):
        raise TabulateError(f"dtype: must be float32 or float64; got {dtype!r}")
    spec_json = json.dumps(dict(spec), sort_keys=True)
    brdf = _checked_sample(spec_json)
    try:
        check_folds(brdf, param, tuple(assume))
    except GridError as exc:
        raise TabulateError(f"layout: {exc}") from None
    attrs = {"wavelengths_nm": np.asarray(getattr(brdf, "wavelengths_nm", None) or [], float),
             "provenance_json": json.dumps({"source": repr(brdf), "sample": dict(spec), "layout": layout,
                                            "resolution_deg": float(resolution_deg)}, default=str)}
    key = build_key(spec, layout, resolution_deg, dtype, name)
    with _runner(serial, scheduler, workers, window) as (cluster, run):  # reach the cluster before writing
        build = GridBuild.open(out, name, param, brdf.channels, dtype=dtype, filter=filter, attrs=attrs, key=key)
        try:
            todo = build.pending()
            run_id = uuid.uuid4().hex[:8]  # a rerun on the same cluster never meets a cancelled task
            if todo and not serial and _beam_grid(brdf) is not None:
                _trace_beams(run, spec_json, brdf, f"tabulate-{key[:12]}-{run_id}", progress)
                run = _run_here  # the grid is here now: its lookups cost less than shipping it
            tasks = [(f"tabulate-{key[:12]}-{run_id}-{k}", (spec_json, param, k, *build.chunks[k], dtype))
                     for k in todo]
            with _bar(len(build.chunks), int(build.done.sum()), progress) as bar:
                run(tasks, lambda k, v, m: (build.write(k, v, m), bar.update()))
            path = build.finish()
        finally:
            build.close()
    return TabulateResult(os.fspath(path), name, tuple(param.shape) + (brdf.channels,), len(build.chunks),
                          len(todo), os.path.getsize(path), time.perf_counter() - start, cluster)


def _tabulate_warped(spec: Mapping[str, Any], resolution_deg: float, square: int, out: str, name: str,
                     where: tuple, progress: bool, start: float) -> TabulateResult:
    """The ``warped`` layout: one task per incident direction, the table written when whole."""
    import tables
    from tables.warped import WarpedTable

    spec_json = json.dumps(dict(spec), sort_keys=True)
    brdf = _checked_sample(spec_json)
    grid = warped_grid(brdf, resolution_deg, square)
    wi, wo, _ = grid.nodes()
    slices = [(p, t) for p in range(wi.shape[0]) for t in range(wi.shape[1])]
    f = np.empty(wi.shape[:-1] + (brdf.channels,))
    key = build_key(spec, f"warped-{square}", resolution_deg, "float64", name)
    run_id = uuid.uuid4().hex[:8]
    tasks = [(f"tabulate-{key[:12]}-{run_id}-{k}", (spec_json, k, wi[p, t], wo[p, t]))
             for k, (p, t) in enumerate(slices)]

    def keep(k: int, values: NDArray) -> None:
        f[slices[k]] = values
        bar.update()

    with _runner(*where) as (cluster, run), _bar(len(tasks), 0, progress) as bar:
        run(tasks, keep, evaluate_directions)
    table = WarpedTable.from_readings(grid, f, provenance={"source": repr(brdf), "sample": dict(spec),
                                                          "layout": "warped", "resolution_deg": float(resolution_deg)},
                                      wavelengths_nm=getattr(brdf, "wavelengths_nm", None))
    tables.save(out, {name: table})
    return TabulateResult(out, name, tuple(f.shape), len(tasks), len(tasks), os.path.getsize(out),
                          time.perf_counter() - start, cluster)


def _checked_sample(spec_json: str) -> Any:
    from sim.errors import SpecError

    try:
        return _sample(spec_json)
    except SpecError as exc:
        raise TabulateError(str(exc)) from None


def _bar(total: int, initial: int, enabled: bool, unit: str = "chunk") -> Any:
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit=unit, desc="tabulate", disable=not enabled,
                dynamic_ncols=True, smoothing=0.1)


def _beam_grid(brdf: Any) -> Any:
    """The :class:`sim.brdf.beam_grid.BeamGrid` a Monte Carlo sample answers from, if unbuilt."""
    grid = getattr(brdf, "grid", None)
    return grid if grid is not None and hasattr(grid, "incidence") and not grid.built else None


def trace_incidence(spec_json: str, k: int) -> tuple[int, NDArray, NDArray]:
    """One task: the beam grid's slab of incidence node ``k`` (values and standard errors)."""
    return (k, *_sample(spec_json).grid.incidence(k))


def _trace_beams(run: Callable, spec_json: str, brdf: Any, prefix: str, progress: bool) -> None:
    """Trace a gridded Monte Carlo sample's beams one task each, and fill its grid here."""
    grid = brdf.grid
    slabs: list[Any] = [None] * grid.beams

    def keep(k: int, values: NDArray, noise: NDArray) -> None:
        slabs[k] = (values, noise)
        bar.update()

    with _bar(grid.beams, 0, progress, "beams") as bar:
        run([(f"{prefix}-beam-{k}", (spec_json, k)) for k in range(grid.beams)], keep, trace_incidence)
    grid.fill(slabs)


def _run_here(tasks: list[tuple[str, tuple]], write: Callable, fn: Callable = evaluate_chunk) -> None:
    """Evaluate ``tasks`` in this process, in order."""
    for _, args in tasks:
        write(*fn(*args))


@contextlib.contextmanager
def _runner(serial: bool, scheduler: Any, workers: int | None, window: int | None) -> Iterator[tuple[str, Callable]]:
    """(label, run) where ``run(tasks, write, fn=evaluate_chunk)`` evaluates ``tasks``
    ((key, args) of ``fn``) and calls ``write(*result)`` as each result lands."""
    if serial:
        yield "serial (this process)", _run_here
        return
    from gonio.cluster import dask_client, describe

    with dask_client(scheduler, workers) as client:
        yield describe(client), lambda tasks, write, fn=evaluate_chunk: _stream(client, tasks, write, window, fn)


def _stream(client: Any, tasks: list[tuple[str, tuple]], write: Callable, window: int | None,
            fn: Callable = evaluate_chunk) -> None:
    """Submit ``tasks`` with at most ``window`` in flight (default 2 per worker), writing
    each result as it lands (:func:`gonio.cluster.stream`).  A task's key names its
    tabulation, run and chunk; Dask reruns a task whose worker died."""
    from gonio.cluster import stream

    n_workers = max(1, len(client.nthreads()))
    limit = int(window) if window else 2 * n_workers
    for _, result in stream(client, ((key, fn, args) for key, args in tasks), window=limit, retries=2):
        write(*result)


__all__ = ["tabulate", "layout_param", "warped_grid", "chunk_directions", "evaluate_chunk", "evaluate_directions",
           "build_key", "TabulateError",
           "TabulateResult", "LAYOUTS", "RESOLUTION_RANGE"]
