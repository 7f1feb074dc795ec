"""The NDF from near-retro-reflection, and warped (RGL-style) acquisition (Dupuy & Jakob 2018).

:func:`retro_ndf_plan` measures, for every distinct node direction w of an NDF grid
(``n_phi_h`` rows of φh; 1 = isotropic, one row), the light and the detector placed
symmetrically about w at a separation ``offset`` (:func:`tables.retro.split_directions`), so
the half vector is w itself, and recovers D(θh[, φh]) and σ(w) by the power iteration
(:func:`tables.retro.ndf_from_retro`).  The offset must clear the instrument's blind cone
(:func:`blind_cone`: 5.3° for the default instrument, whose detector head shadows the beam
below that; the default offset is 6°).  Nodes the instrument cannot take (beyond its
grazing limit) are filled along their θ row and marked.

:func:`warped_plan` is the RGL acquisition: that retro pass first, then per incident
direction (θi on a grid, φi = 0: isotropic) the ``resolution`` x ``resolution`` nodes of the
unit square that the visible-NDF warp of the recovered NDF maps to detector directions
(:class:`tables.warped.WarpGrid`), so the readings crowd into the lobe.  Nodes below the
horizon are not measured (they store 0); blind ones are skipped (``Blind``) and filled
later in the warped domain (:func:`tables.warped_fill.from_partial_readings`).  Both plans
are adaptive in the bluesky sense: the second pass depends on what the first one read, and
a resumed campaign replays the same readings into the same plan, so it plans the same poses.

Both take the :func:`~gonio.plans.core.measure_poses` options (``blind_reason``, ``order``,
``start``, ``batch_size``, ``calibrate``) and share one measuring context, so ``Measure``
indices and ``Checkpoint`` batches run on across the two passes.  A dry run (``list(plan)``,
no readings) yields the retro pass and returns without an NDF.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Generator

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gonio.errors import NDFRecoveryError, NoLobeError, PlanError
from gonio.messages import Calibrate, Message
from gonio.plans.core import BlindReason, Measured, Order, make_context, measure_batch, split_batches
from gonio.poses import Pose, from_directions, unique_poses
from sim.instrument.config import InstrumentConfig
from tables import _warped_kernels as wk
from tables.retro import NDFError, RetroNDF, lobe_peak, ndf_from_retro, retro_g, split_directions, unique_nodes
from tables.warped import WarpGrid

#: Default light-detector separation of the retro pass (deg): just outside the default
#: instrument's 5.3° blind cone (the detector head's shadow on the beam).
DEFAULT_OFFSET_DEG = 6.0
#: π max D below which a sample has no usable lobe (GGX α ≈ 0.58; a Lambertian sample gives 1.9).
DEFAULT_MIN_LOBE_PEAK = 3.0


def blind_cone(config: InstrumentConfig | None = None) -> float:
    """The instrument's blind cone: the smallest light-detector separation it allows (rad).

    The larger of the arms' minimum separation and the angle below which the head on the
    shorter arm enters the beam (or the detector's view): asin((a + r) / R)
    (:mod:`sim.instrument.geometry`, reasons 3 and 4).
    """
    cfg = config if config is not None else InstrumentConfig()
    g = cfg.geometry
    if g.detector_radius <= g.source_radius:
        front, reach = g.detector_radius, g.detector_head_radius + cfg.source.beam_radius
    else:
        front, reach = g.source_radius, g.source_head_radius + cfg.detector.fov_radius
    return max(g.min_separation, math.asin(min(reach / front, 1.0)))


def ndf_shape(n_theta_h: int, n_phi_h: int = 1) -> tuple[int, int]:
    """The NDF grid (rows φh, columns θh): (2, n) isotropic, else (n_phi_h + 1, n) (φh = ±π shared)."""
    for name, v, lo in (("n_theta_h", n_theta_h, 3), ("n_phi_h", n_phi_h, 1)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < lo:
            raise PlanError(f"{name} must be an integer >= {lo}; got {v!r}")
    return (2 if n_phi_h == 1 else int(n_phi_h) + 1, int(n_theta_h))


def retro_poses(shape: tuple[int, int], offset: float) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray]:
    """Poses of the retro pass: one per distinct NDF node direction.

    Returns
    -------
    poses : ndarray, shape (K, 4), rad
    source : ndarray of int, shape (H·W,)
        Row of ``poses`` that measures each node.
    w, wi, wo : ndarray, shape (K, 3)
        Node direction (the half vector), light and detector directions.
    """
    if not 0.0 <= offset < 0.5 * math.pi:
        raise PlanError(f"offset must lie in [0, 90) deg; got {math.degrees(offset):g}")
    keep, source = unique_nodes(shape)
    w = wk.retro_nodes(shape)[keep]
    wi, wo = split_directions(w, offset)
    return from_directions(wi, wo), source, w, wi, wo


@dataclass(frozen=True)
class RetroMeasured:
    """What the retro pass measured and recovered.

    Attributes
    ----------
    ndf : RetroNDF or None
        The recovered NDF (None in a dry run).
    measured : Measured
        The readings (``source`` rows of the retro poses).
    shape : (int, int)
        The NDF grid.
    """

    ndf: RetroNDF | None
    measured: Measured
    shape: tuple[int, int]


@dataclass(frozen=True)
class WarpedMeasured:
    """What the warped plan measured: the retro pass, the warp, and the node readings.

    Attributes
    ----------
    retro : RetroMeasured
    grid : WarpGrid or None
        None in a dry run.
    f_r : ndarray, shape (P, T, n, n, C)
        Calibrated readings (1/sr) at the nodes, NaN where not measured.
    measured : ndarray of bool, shape (P, T, n, n)
    up : ndarray of bool, shape (P, T, n, n)
        Nodes whose detector direction is above the horizon (planned).
    """

    retro: RetroMeasured
    grid: WarpGrid | None
    f_r: NDArray[np.float64]
    measured: NDArray[np.bool_]
    up: NDArray[np.bool_]


def _measure(poses: NDArray, ctx: Any, batch_size: int | None) -> Generator[Message, Any, Measured]:
    parts, offsets = [], []
    for offset, chunk in split_batches(poses, batch_size):
        parts.append((yield from measure_batch(chunk, ctx)))
        offsets.append(offset)
    return Measured.concat(parts, offsets)


def _retro_pass(shape: tuple[int, int], offset: float, tolerance: float, iterations: int, ctx: Any,
                batch_size: int | None) -> Generator[Message, Any, RetroMeasured]:
    poses, source, w, wi, wo = retro_poses(shape, offset)
    got = yield from _measure(poses, ctx, batch_size)
    if not len(got.poses):
        raise NDFRecoveryError(f"retro pass: none of the {len(poses)} retro poses is reachable at an offset of "
                               f"{math.degrees(offset):.2f}° (the instrument's blind cone)")
    if not np.any(np.isfinite(got.values)):
        return RetroMeasured(None, got, shape)  # a dry run: no readings
    return RetroMeasured(recover(got, poses, source, w, wi, wo, shape, offset, tolerance, iterations), got, shape)


def recover(got: Measured, poses: NDArray, source: NDArray, w: NDArray, wi: NDArray, wo: NDArray,
            shape: tuple[int, int], offset: float, tolerance: float, iterations: int) -> RetroNDF:
    """The NDF from the retro pass's readings (see :func:`tables.retro.ndf_from_retro`).

    Raises
    ------
    NDFRecoveryError
        Too few usable readings, or no convergence within ``iterations``.
    """
    g = np.full(len(poses), np.nan)
    if len(got.poses):
        vals = np.where(np.isfinite(got.values), got.values, np.nan)
        g[got.source] = retro_g(vals, wi[got.source], wo[got.source], w[got.source])
    node_g = g[source].reshape(shape)
    try:
        result = ndf_from_retro(np.nan_to_num(node_g, nan=0.0), np.isfinite(node_g), shape, offset,
                                tolerance, iterations)
    except NDFError as exc:
        raise NDFRecoveryError(f"retro pass: {exc}") from None
    if not result.converged:
        raise NDFRecoveryError(f"retro pass: the NDF's power iteration did not converge in {result.iterations} "
                               f"iterations (last relative change {result.residual:.3g} > tolerance {tolerance:g}); "
                               "raise plan.ndf_iterations or plan.ndf_tolerance")
    return result


def retro_ndf_plan(n_theta_h: int = 32, n_phi_h: int = 1, *, offset: float = math.radians(DEFAULT_OFFSET_DEG),
                   tolerance: float = 1e-7, iterations: int = 200, blind_reason: BlindReason | None = None,
                   order: Order | None = None, start: Pose | None = None, batch_size: int | None = None,
                   calibrate: bool = True) -> Generator[Message, Any, RetroMeasured]:
    """Measure near-retro-reflection at the NDF nodes and recover D and σ (module docstring).

    Parameters
    ----------
    n_theta_h : int
        θh nodes of the NDF (u = sqrt(θh/(π/2)) uniform; the database: 128).
    n_phi_h : int
        φh rows; 1 = isotropic.
    offset : float
        Light-detector separation (rad), outside the blind cone.
    tolerance, iterations
        Of the power iteration; not converging raises :class:`NDFRecoveryError`.

    Returns
    -------
    RetroMeasured
    """
    ctx = make_context(blind_reason, order, start)
    if calibrate:
        yield Calibrate()
    return (yield from _retro_pass(ndf_shape(n_theta_h, n_phi_h), offset, tolerance, iterations, ctx, batch_size))


def check_lobe(ndf: NDArray, min_peak: float) -> None:
    """Raise :class:`NoLobeError` when π max D < ``min_peak`` (:func:`tables.retro.lobe_peak`)."""
    peak = lobe_peak(ndf)
    if peak < min_peak:
        alpha = 1.0 / math.sqrt(max(peak, 1e-300))
        raise NoLobeError(f"no usable lobe: the recovered NDF has π max D = {peak:.3g} (a GGX of α ≈ {alpha:.2f}) "
                          f"< min_lobe_peak {min_peak:g}; the sample is diffuse (its NDF is flat), so warping "
                          "gains nothing: use a grid or half_diff plan")


def warped_poses(grid: WarpGrid) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """The distinct poses of the grid's nodes above the horizon, measured once each.

    Nodes on the square's edges share directions (u_x = 0 is h = n for every u_y, and
    u_y = 0 and 1 are one azimuth), so the nodes map onto fewer poses.

    Returns
    -------
    poses : ndarray, shape (M, 4)
        Distinct poses (rad), in node order of first occurrence.
    flat : ndarray of int, shape (K,)
        Flat indices of the nodes above the horizon.
    pose_of : ndarray of int, shape (K,)
        Row of ``poses`` each of those nodes is measured at.
    up : ndarray of bool, shape (P, T, n, n)
    """
    wi, wo, _ = grid.nodes()
    up = wo[..., 2] > 0.0
    flat = np.flatnonzero(up.reshape(-1))
    poses, pose_of = unique_poses(from_directions(wi.reshape(-1, 3)[flat], wo.reshape(-1, 3)[flat]))
    return poses, flat, pose_of, up


def warped_plan(theta_i: ArrayLike, resolution: int = 16, *, vndf_resolution: int = 64, n_theta_h: int = 32,
                n_phi_h: int = 1, offset: float = math.radians(DEFAULT_OFFSET_DEG), tolerance: float = 1e-7,
                iterations: int = 200, min_lobe_peak: float = DEFAULT_MIN_LOBE_PEAK,
                blind_reason: BlindReason | None = None, order: Order | None = None, start: Pose | None = None,
                batch_size: int | None = None, calibrate: bool = True) -> Generator[Message, Any, WarpedMeasured]:
    """The retro pass, then the warped nodes of each incidence (module docstring).

    Parameters
    ----------
    theta_i : array_like, shape (T,)
        Incident polar angles (rad), increasing in [0, π/2]; φi = 0 (isotropic tables).
    resolution : int
        n of the n x n unit square per incidence (the database: 32).
    vndf_resolution : int
        Nodes per axis of the tabulated visible NDF.
    n_theta_h, n_phi_h, offset, tolerance, iterations
        Of the retro pass (:func:`retro_ndf_plan`).
    min_lobe_peak : float
        Refuse (:class:`NoLobeError`, before the warped pass) an NDF with π max D below it.

    Returns
    -------
    WarpedMeasured
    """
    if not isinstance(resolution, (int, np.integer)) or isinstance(resolution, bool) or resolution < 2:
        raise PlanError(f"resolution must be an integer >= 2; got {resolution!r}")
    ctx = make_context(blind_reason, order, start)
    if calibrate:
        yield Calibrate()
    retro = yield from _retro_pass(ndf_shape(n_theta_h, n_phi_h), offset, tolerance, iterations, ctx, batch_size)
    empty = np.zeros((0,) * 4, bool)
    if retro.ndf is None:
        return WarpedMeasured(retro, None, np.zeros((0,) * 5), empty, empty)
    check_lobe(retro.ndf.ndf, min_lobe_peak)
    grid = WarpGrid.from_ndf(retro.ndf.ndf, np.asarray(theta_i, dtype=np.float64), (0.0,), int(resolution),
                             int(vndf_resolution))
    poses, flat, pose_of, up = warped_poses(grid)
    got = yield from _measure(poses, ctx, batch_size)
    channels = got.values.shape[1] if got.values.ndim == 2 and got.values.shape[1] else 1
    per_pose = np.full((len(poses), channels), np.nan)
    if len(got.poses):
        per_pose[got.source] = got.values
    f = np.full((up.size, channels), np.nan)
    f[flat] = per_pose[pose_of]
    ok = np.all(np.isfinite(f), axis=1).reshape(up.shape)
    return WarpedMeasured(retro, grid, f.reshape(up.shape + (channels,)), ok, up)


__all__ = ["retro_ndf_plan", "warped_plan", "retro_poses", "warped_poses", "blind_cone", "ndf_shape", "check_lobe",
           "recover", "RetroMeasured", "WarpedMeasured", "DEFAULT_OFFSET_DEG", "DEFAULT_MIN_LOBE_PEAK"]
