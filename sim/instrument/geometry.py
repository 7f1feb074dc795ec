"""Geometry of the gonio-reflectometer: poses, blind zones, sample tilt, spot overfill.

A pose is (θi, φi, θo, φo) in radians in the instrument frame (z up, the nominal sample
normal); arrays of poses have shape (..., 4).  The light and detector arms carry their heads
at radii R_s and R_d.  A pose is refused (:func:`blind_reason`), in this order, when

1. ``out_of_range``: an angle is not finite, a θ is outside [0, π/2] or a φ outside [0, 2π];
2. ``grazing_light`` / ``grazing_detector``: θi or θo beyond the grazing limit;
3. ``arm_collision``: the angle γ between wi and wo is below the minimum separation: the
   heads would have to stand in the same place (the retro-reflection blind zone);
4. ``detector_shadows_beam`` (detector on the shorter arm) / ``source_blocks_view`` (source
   on the shorter arm): the front head's edge comes within the beam (or the detector's
   field of view), i.e. R_front sin γ < a_front + r with γ < 90° (a is the head radius, r the
   beam or field-of-view radius).

Only end poses are checked, not the paths between them.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.instrument.config import InstrumentConfig
from sim.instrument.errors import UnreachablePoseError, angle_text
from sim.numerics import JIT, njit, prange, threads_for

#: Reason names by code (code 0 = reachable).
BLIND_REASONS = (
    "", "out_of_range", "grazing_light", "grazing_detector", "arm_collision",
    "detector_shadows_beam", "source_blocks_view",
)


def as_poses(pose: ArrayLike) -> NDArray[np.float64]:
    """Return poses as float64 ``(..., 4)`` or raise :class:`~sim.errors.ParameterError`."""
    arr = np.asarray(pose, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != 4:
        from sim.errors import ParameterError

        raise ParameterError(f"pose must have shape (..., 4) = (θi, φi, θo, φo); got shape {arr.shape}")
    return arr


def separation(wi: NDArray, wo: NDArray) -> NDArray[np.float64]:
    """Angle between unit vectors ``(..., 3)`` (rad), as atan2(|a × b|, a·b) (exact near 0)."""
    cross = np.linalg.norm(np.cross(wi, wo), axis=-1)
    return np.arctan2(cross, np.einsum("...i,...i->...", wi, wo))


def pose_directions(pose: NDArray) -> tuple[NDArray, NDArray]:
    """Instrument-frame unit vectors (wi, wo), each ``(..., 3)``, of poses ``(..., 4)``."""
    t_i, p_i, t_o, p_o = np.moveaxis(pose, -1, 0)
    wi = np.stack([np.sin(t_i) * np.cos(p_i), np.sin(t_i) * np.sin(p_i), np.cos(t_i)], axis=-1)
    wo = np.stack([np.sin(t_o) * np.cos(p_o), np.sin(t_o) * np.sin(p_o), np.cos(t_o)], axis=-1)
    return wi, wo


@njit(inline="always", **JIT)
def _unit(theta, phi):
    st = math.sin(theta)
    return st * math.cos(phi), st * math.sin(phi), math.cos(theta)


@njit(inline="always", **JIT)
def _decide(ti, pi, to, po, gamma, limits, strict):
    """Reason code from the stage angles and the separation γ (see the module docstring)."""
    half_pi, two_pi = 0.5 * math.pi, 2.0 * math.pi
    ok = (0.0 <= ti <= half_pi) and (0.0 <= to <= half_pi) and (0.0 <= pi <= two_pi) and (0.0 <= po <= two_pi)
    if strict and not ok:
        return 1
    if abs(ti) > limits[0]:
        return 2
    if abs(to) > limits[0]:
        return 3
    if gamma < limits[1]:
        return 4
    if gamma < half_pi and limits[2] * math.sin(gamma) < limits[3]:
        return int(limits[4])
    return 0


@njit(inline="always", **JIT)
def _separation(ix, iy, iz, ox, oy, oz):
    cx, cy, cz = iy * oz - iz * oy, iz * ox - ix * oz, ix * oy - iy * ox
    return math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), ix * ox + iy * oy + iz * oz)


@njit(parallel=True, **JIT)
def _blind_rows(poses, limits, strict, out):
    """Reason codes of poses (M, 4); ``limits`` = (grazing, min separation, front arm radius,
    reach, shadow code)."""
    for m in prange(poses.shape[0]):
        ix, iy, iz = _unit(poses[m, 0], poses[m, 1])
        ox, oy, oz = _unit(poses[m, 2], poses[m, 3])
        gamma = _separation(ix, iy, iz, ox, oy, oz)
        out[m] = _decide(poses[m, 0], poses[m, 1], poses[m, 2], poses[m, 3], gamma, limits, strict)


@njit(parallel=True, **JIT)
def _sample_rows(poses, rotation, limits, wi, wo, code):
    """Sample-frame unit vectors (rows of Rᵀ w) of poses (M, 4) and their (non-strict)
    reason codes."""
    for m in prange(poses.shape[0]):
        ix, iy, iz = _unit(poses[m, 0], poses[m, 1])
        ox, oy, oz = _unit(poses[m, 2], poses[m, 3])
        code[m] = _decide(poses[m, 0], poses[m, 1], poses[m, 2], poses[m, 3],
                          _separation(ix, iy, iz, ox, oy, oz), limits, False)
        for j in range(3):
            wi[m, j] = ix * rotation[0, j] + iy * rotation[1, j] + iz * rotation[2, j]
            wo[m, j] = ox * rotation[0, j] + oy * rotation[1, j] + oz * rotation[2, j]


def _limits(cfg: InstrumentConfig) -> NDArray[np.float64]:
    g = cfg.geometry
    if g.detector_radius <= g.source_radius:
        front, reach, shadow = g.detector_radius, g.detector_head_radius + cfg.source.beam_radius, 5
    else:
        front, reach, shadow = g.source_radius, g.source_head_radius + cfg.detector.fov_radius, 6
    return np.array([g.grazing_limit, g.min_separation, front, reach, shadow], dtype=np.float64)


def blind_code(pose: ArrayLike, config: InstrumentConfig | None = None, strict: bool = True) -> NDArray[np.int8]:
    """Reason code per pose, ``(..., 4) -> (...)``; 0 where the pose is reachable.

    ``strict=False`` skips the range test (for actual stage positions, which may stray a
    repeatability error past θ = 0 or φ = 0).  Non-finite angles are out of range.
    """
    cfg = config if config is not None else InstrumentConfig()
    p = as_poses(pose)
    limits = _limits(cfg)
    flat = np.ascontiguousarray(p.reshape(-1, 4))
    out = np.empty(flat.shape[0], dtype=np.int8)
    with threads_for(flat.shape[0]):
        _blind_rows(flat, limits, bool(strict), out)
    return out.reshape(p.shape[:-1])


def blind_reason(pose: ArrayLike, config: InstrumentConfig | None = None) -> NDArray[np.str_]:
    """Why each pose cannot be measured, ``(..., 4) -> (...)`` strings ("" = reachable).

    See the module docstring for the reasons and their order.
    """
    return np.asarray(BLIND_REASONS, dtype=np.str_)[blind_code(pose, config)]


def reachable(pose: ArrayLike, config: InstrumentConfig | None = None) -> NDArray[np.bool_]:
    """True where the machine can take the pose, ``(..., 4) -> (...)``."""
    return blind_code(pose, config) == 0


def require_reachable(poses: NDArray, config: InstrumentConfig) -> None:
    """Raise :class:`UnreachablePoseError` for the first unreachable pose of ``(N, 4)``."""
    code = blind_code(poses, config)
    bad = np.flatnonzero(code.reshape(-1))
    if bad.size:
        k = int(bad[0])
        pose = tuple(float(x) for x in poses.reshape(-1, 4)[k])
        reason = BLIND_REASONS[int(code.reshape(-1)[k])]
        raise UnreachablePoseError(pose, reason, _detail(pose, reason, config), k if poses.ndim > 1 else None)


def _detail(pose: tuple[float, ...], reason: str, cfg: InstrumentConfig) -> str:
    g = cfg.geometry
    wi, wo = pose_directions(np.array(pose))
    gamma = float(separation(wi, wo)) if all(map(math.isfinite, pose)) else math.nan
    if reason == "out_of_range":
        return "θ must lie in [0°, 90°] and φ in [0°, 360°], all finite"
    if reason in ("grazing_light", "grazing_detector"):
        theta = pose[0] if reason == "grazing_light" else pose[2]
        return f"θ = {angle_text(theta)} exceeds the grazing limit {angle_text(g.grazing_limit)}"
    if reason == "arm_collision":
        return f"arm separation {angle_text(gamma)} is below the minimum {angle_text(g.min_separation)}"
    return f"arm separation {angle_text(gamma)} puts the front head in the optical path"


def tilt_matrix(tilt: float, azimuth: float) -> NDArray[np.float64]:
    """Rotation R taking the instrument z axis to the tilted sample normal (3, 3).

    Rodrigues' formula about the axis (-sin φτ, cos φτ, 0) by the tilt angle τ.  A direction
    w in the instrument frame has sample-frame coordinates Rᵀ w (``w @ R`` for row vectors).
    """
    k = np.array([-math.sin(azimuth), math.cos(azimuth), 0.0])
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(tilt) * kx + (1.0 - math.cos(tilt)) * (kx @ kx)


def sample_directions(pose: NDArray, rotation: NDArray, config: InstrumentConfig) -> tuple[NDArray, NDArray, NDArray]:
    """Sample-frame (wi, wo) ``(N, 3)`` of actual poses ``(N, 4)`` and their blind codes ``(N,)``
    (without the range test: see :func:`blind_code` with ``strict=False``)."""
    n = pose.shape[0]
    wi, wo, code = np.empty((n, 3)), np.empty((n, 3)), np.empty(n, dtype=np.int8)
    with threads_for(wi.shape[0]):
        _sample_rows(np.ascontiguousarray(pose), np.ascontiguousarray(rotation), _limits(config), wi, wo, code)
    return wi, wo, code


@njit(inline="always", **JIT)
def overfill_fraction(ix, iy, iz, ox, oy, oz, beam_radius, fov_radius):
    """Fraction of the illuminated spot inside the detector's field of view.

    The beam of radius r_b lights an ellipse with semi-axes r_b / cosθi (along the light
    azimuth) and r_b; the detector sees the points of the sample plane within r_fov of its
    axis, an ellipse with semi-axes r_fov / cosθo and r_fov.  Mapping the field of view to
    the unit disk maps the spot to an ellipse whose quadratic form G = Lᵀ L has eigenvalues
    λ1 >= λ2; with a uniform spot the fraction inside is (1/2π) ∫ min(1, 1/(λ1 cos²s +
    λ2 sin²s)) ds, which is 1 if λ1 <= 1, 1/√(λ1 λ2) if λ2 >= 1, and otherwise
    (2/π) [π/2 - s0 + atan(√(λ2/λ1) tan s0) / √(λ1 λ2)] with tan² s0 = (λ1 - 1)/(1 - λ2)
    (elementary integral of 1/(λ1 cos² + λ2 sin²), Gradshteyn & Ryzhik 2.562.1).

    With the default 2 mm beam and 10 mm field of view the spot overfills when
    cosθi / cosθo < 0.2 in the plane of incidence: beyond θi ≈ 78.5° with the detector at
    the normal and beyond θi ≈ 82° with the detector at 45°; the signal then falls as the
    fraction.  Arguments are sample-frame direction components (both above the horizon).
    """
    if beam_radius <= fov_radius * iz:  # the spot's longest axis fits: λ1 <= (r_b / (r_fov cosθi))²
        return 1.0
    si = math.hypot(ix, iy)
    so = math.hypot(ox, oy)
    ci, sn_i = (ix / si, iy / si) if si > 0.0 else (1.0, 0.0)
    co, sn_o = (ox / so, oy / so) if so > 0.0 else (1.0, 0.0)
    cos_d = ci * co + sn_i * sn_o
    sin_d = sn_i * co - ci * sn_o
    k = beam_radius / fov_radius
    # L = M S with rows (cosθo u_o, v_o)/r_fov and columns (u_i r_b / cosθi, v_i r_b).
    l00 = oz * cos_d * k / iz
    l01 = -oz * sin_d * k
    l10 = sin_d * k / iz
    l11 = cos_d * k
    g00 = l00 * l00 + l10 * l10
    g11 = l01 * l01 + l11 * l11
    g01 = l00 * l01 + l10 * l11
    mean = 0.5 * (g00 + g11)
    root = math.sqrt(max(0.25 * (g00 - g11) ** 2 + g01 * g01, 0.0))
    lam1 = mean + root
    lam2 = max(mean - root, 0.0)
    if lam1 <= 1.0:
        return 1.0
    if lam2 >= 1.0:
        return 1.0 / math.sqrt(lam1 * lam2)
    s0 = math.atan(math.sqrt((lam1 - 1.0) / (1.0 - lam2)))
    g = math.sqrt(lam1 * lam2)
    inner = math.atan(math.sqrt(lam2 / lam1) * math.tan(s0)) / g if g > 0.0 else math.tan(s0) / lam1
    return (2.0 / math.pi) * (0.5 * math.pi - s0 + inner)
