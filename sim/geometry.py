"""Direction geometry in the local shading frame.

Conventions (``shared/DESIGN.md``): z is the macroscopic surface normal, x the tangent
(anisotropy axis), y = z × x.  Directions are unit vectors pointing *away* from the surface;
θ is measured from +z, φ from +x toward +y.  Every function is vectorized over leading axes:
direction arrays have shape ``(..., 3)`` and angle arrays shape ``(...)``; leading axes
broadcast against each other.

Angles are computed with ``atan2`` of a sine-like and a cosine-like quantity, never with
``arccos``, so they keep full relative precision at θ = 0 and θ = π/2.  The half/difference
kernel uses :func:`sim.atan.atan2_poly` (vectorizable, within 2 ulp of libm's ``atan2``).

References
----------
S. Rusinkiewicz, "A New Change of Variables for Efficient BRDF Representation",
Eurographics Workshop on Rendering, 1998 (half/difference angles, Sec. 3).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.atan import atan2_poly
from sim.errors import DirectionError
from sim.numerics import JIT, njit, prange, threads_for

Array = NDArray[np.float64]

NORMAL = np.array([0.0, 0.0, 1.0])
TWO_PI = 2.0 * math.pi


def _vec(w: ArrayLike, name: str) -> Array:
    """Return ``w`` as a float array of shape ``(..., 3)`` or raise :class:`DirectionError`."""
    arr = np.asarray(w, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise DirectionError(f"{name} must have shape (..., 3); got shape {arr.shape}")
    return arr


def dot(a: ArrayLike, b: ArrayLike) -> Array:
    """Dot product over the last axis: ``(..., 3), (..., 3) -> (...)``."""
    a, b = _vec(a, "a"), _vec(b, "b")
    return np.einsum("...i,...i->...", a, b)


def normalize(v: ArrayLike) -> Array:
    """Scale vectors ``(..., 3)`` to unit length.

    Raises
    ------
    DirectionError
        If any vector has zero or non-finite length.
    """
    v = _vec(v, "v")
    norm = np.sqrt(np.einsum("...i,...i->...", v, v))
    if not np.all(np.isfinite(norm)) or np.any(norm == 0.0):
        raise DirectionError("cannot normalize a zero-length or non-finite vector")
    return v / norm[..., None]


def spherical_to_cartesian(theta: ArrayLike, phi: ArrayLike) -> Array:
    """Unit direction from polar angle θ and azimuth φ (radians): ``(...), (...) -> (..., 3)``."""
    theta = np.asarray(theta, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    sin_t = np.sin(theta)
    return np.stack(np.broadcast_arrays(sin_t * np.cos(phi), sin_t * np.sin(phi), np.cos(theta)), axis=-1)


def cartesian_to_spherical(w: ArrayLike) -> tuple[Array, Array]:
    """Polar angle θ in [0, π] and azimuth φ in [0, 2π) of directions ``(..., 3)``.

    φ is 0 where it is undefined (on the z axis).
    """
    w = _vec(w, "w")
    rho = np.hypot(w[..., 0], w[..., 1])
    theta = np.arctan2(rho, w[..., 2])
    # "+ 0.0" turns -0.0 into +0.0, so atan2 gives 0 (not π) on the z axis.
    phi = np.mod(np.arctan2(w[..., 1] + 0.0, w[..., 0] + 0.0), 2.0 * np.pi)
    # mod can return exactly 2π for tiny negative inputs; fold it back to 0.
    phi = np.where(phi >= 2.0 * np.pi, 0.0, phi)
    return theta, phi


def reflect(w: ArrayLike, n: ArrayLike = NORMAL) -> Array:
    """Mirror ``w`` about the unit normal ``n``: ``2 (w·n) n - w``, shapes ``(..., 3)``."""
    w, n = _vec(w, "w"), _vec(n, "n")
    return 2.0 * np.einsum("...i,...i->...", w, n)[..., None] * n - w


def refract(w: ArrayLike, eta: ArrayLike, n: ArrayLike = NORMAL) -> tuple[Array, NDArray[np.bool_]]:
    """Refract ``w`` (pointing away from the surface, on the side ``n`` points to) by Snell's law.

    Parameters
    ----------
    w : array_like, shape (..., 3)
        Unit incident direction, pointing away from the surface.
    eta : array_like, shape (...)
        Relative index n_transmitted / n_incident.  ``eta < 1`` can give total internal
        reflection.
    n : array_like, shape (..., 3)
        Unit normal on the incident side.

    Returns
    -------
    wt : ndarray, shape (..., 3)
        Transmitted unit direction (pointing away from the surface on the far side); the
        mirror direction where total internal reflection occurs.
    tir : ndarray of bool, shape (...)
        True where total internal reflection occurs.
    """
    w, n = _vec(w, "w"), _vec(n, "n")
    eta = np.asarray(eta, dtype=np.float64)
    cos_i = np.einsum("...i,...i->...", w, n)
    sin2_i = np.maximum(0.0, 1.0 - cos_i * cos_i)
    sin2_t = sin2_i / (eta * eta)
    tir = sin2_t >= 1.0
    cos_t = np.sqrt(np.maximum(0.0, 1.0 - sin2_t))
    wt = -w / eta[..., None] + (cos_i / eta - cos_t)[..., None] * n
    wt = np.where(tir[..., None], reflect(w, n), wt)
    return wt, tir


def half_vector(wi: ArrayLike, wo: ArrayLike) -> Array:
    """Normalized half vector of ``wi`` and ``wo``, shapes broadcast ``(..., 3)``.

    Where ``wi = -wo`` the half vector is undefined; the normal (0, 0, 1) is returned there.
    """
    s = _vec(wi, "wi") + _vec(wo, "wo")
    norm = np.sqrt(np.einsum("...i,...i->...", s, s))
    safe = norm > 0.0
    h = s / np.where(safe, norm, 1.0)[..., None]
    return np.where(safe[..., None], h, NORMAL)


def rotate_about_normal(w: ArrayLike, angle: ArrayLike) -> Array:
    """Rotate directions ``(..., 3)`` by ``angle`` (radians, ``(...)``) about +z (counter-clockwise)."""
    w = _vec(w, "w")
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    return np.stack(np.broadcast_arrays(c * x - s * y, s * x + c * y, z), axis=-1)


def _rotate_about_y(w: Array, angle: Array) -> Array:
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    return np.stack(np.broadcast_arrays(c * x + s * z, y, -s * x + c * z), axis=-1)


@njit(inline="always", **JIT)
def _azimuth(x: float, y: float) -> float:
    """φ of (x, y) in [0, 2π), 0 where undefined (signed zeros folded)."""
    phi = atan2_poly(y, x)  # in (-π, π], -0.0 as +0.0; not % 2π, which calls fmod (same result)
    phi = phi + TWO_PI if phi < 0.0 else phi
    return 0.0 if phi >= TWO_PI else phi


@njit(inline="always", **JIT)
def half_diff_angles(ix: float, iy: float, iz: float, ox: float, oy: float, oz: float,
                     azimuth_h: bool) -> tuple[float, float, float, float]:
    """(θh, φh, θd, φd) of one pair (see :func:`to_half_diff`); φh is 0 unless ``azimuth_h``.

    Branch-free (selects only) and libm-free (:func:`sim.atan.atan2_poly`), so that a loop
    calling it vectorizes.
    """
    hx, hy, hz = ix + ox, iy + oy, iz + oz
    norm = math.sqrt(hx * hx + hy * hy + hz * hz)
    inv = 1.0 / norm if norm > 0.0 else 0.0
    hx, hy = hx * inv, hy * inv
    hz = hz * inv if norm > 0.0 else 1.0  # wi = -wo: h is taken as the normal
    rho = math.sqrt(hx * hx + hy * hy)  # = sin θh; cos θh = hz (h is a unit vector)
    inv_rho = 1.0 / rho if rho > 0.0 else 0.0
    c = hx * inv_rho if rho > 0.0 else 1.0  # cos φh
    s = hy * inv_rho  # sin φh
    x1, y1 = c * ix + s * iy, -s * ix + c * iy  # R_z(-φh) wi
    dx, dz = hz * x1 - rho * iz, rho * x1 + hz * iz  # R_y(-θh)
    phi_h = _azimuth(hx, hy) if azimuth_h else 0.0
    return atan2_poly(rho, hz), phi_h, atan2_poly(math.sqrt(dx * dx + y1 * y1), dz), _azimuth(dx, y1)


@njit(parallel=True, **JIT)
def _half_diff_rows(wi, wo, azimuth_h, out):
    for r in prange(wi.shape[0]):
        th, ph, td, pd = half_diff_angles(wi[r, 0], wi[r, 1], wi[r, 2], wo[r, 0], wo[r, 1], wo[r, 2], azimuth_h)
        out[r, 0], out[r, 1], out[r, 2], out[r, 3] = th, ph, td, pd


def to_half_diff(wi: ArrayLike, wo: ArrayLike, azimuth_h: bool = True) -> tuple[Array, Array, Array, Array]:
    """Rusinkiewicz (1998) half/difference angles of direction pairs.

    Parameters
    ----------
    wi, wo : array_like, shape (..., 3)
        Unit directions toward the light and the detector; leading axes broadcast.
    azimuth_h : bool
        False skips φh (returned as zeros; one ``atan2`` less a pair), for isotropic
        parameterizations that drop it.

    Returns
    -------
    theta_h, phi_h, theta_d, phi_d : ndarray, shape (...)
        θh ∈ [0, π/2] for directions above the surface, φh ∈ [0, 2π), θd ∈ [0, π/2],
        φd ∈ [0, 2π).  Where an azimuth is undefined (θh = 0 or θd = 0) it is set to 0, and
        :func:`from_half_diff` maps the result back to the same pair.

    Notes
    -----
    The difference vector is ``d = R_y(-θh) R_z(-φh) wi`` (Rusinkiewicz 1998, Sec. 3).  One
    numba kernel computes all four angles per pair (no temporaries); for wi = -wo the half
    vector is taken as the normal.
    """
    wi, wo = np.broadcast_arrays(_vec(wi, "wi"), _vec(wo, "wo"))
    lead = wi.shape[:-1]
    rows_i = np.ascontiguousarray(wi).reshape(-1, 3)
    rows_o = np.ascontiguousarray(wo).reshape(-1, 3)
    out = np.empty((rows_i.shape[0], 4))
    with threads_for(out.shape[0]):
        _half_diff_rows(rows_i, rows_o, bool(azimuth_h), out)
    return tuple(out[:, k].reshape(lead) for k in range(4))


def from_half_diff(
    theta_h: ArrayLike, phi_h: ArrayLike, theta_d: ArrayLike, phi_d: ArrayLike
) -> tuple[Array, Array]:
    """Inverse of :func:`to_half_diff`: directions ``(wi, wo)``, each ``(..., 3)``."""
    theta_h = np.asarray(theta_h, dtype=np.float64)
    phi_h = np.asarray(phi_h, dtype=np.float64)
    d = spherical_to_cartesian(theta_d, phi_d)
    wi = rotate_about_normal(_rotate_about_y(d, theta_h), phi_h)
    h = spherical_to_cartesian(theta_h, phi_h)
    wo = reflect(wi, h)
    return wi, wo
