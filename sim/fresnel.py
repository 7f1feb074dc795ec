"""Fresnel reflectance: dielectric, conductor (complex index) and Schlick's approximation.

The scalar kernels (``*_scalar``) are numba functions inlined into the BRDF kernels; the
vectorized functions (:func:`dielectric`, :func:`conductor`, :func:`schlick`) and the
Fresnel objects wrap them for NumPy callers.  One implementation serves both.

References
----------
M. Born and E. Wolf, *Principles of Optics*, 7th ed., Sec. 1.5.2 (dielectric) and 14.2
(absorbing media).  The conductor form with the auxiliary quantities a, b (a² - b² =
n² - k² - sin²θ, ab = nk) follows A. Glassner, *Principles of Digital Image Synthesis*,
Vol. 2, Sec. 14.3, Eqs. (14.44)-(14.46).  C. Schlick, "An Inexpensive BRDF Model for
Physically-based Rendering", Computer Graphics Forum 13(3), 1994, Eq. (15).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.errors import ParameterError
from sim.numerics import JIT, njit

#: Wavelengths (nm) that the three RGB channels stand for: the CIE 1931 RGB primaries.
RGB_WAVELENGTHS_NM = (700.0, 546.1, 435.8)

# Kind codes understood by :func:`fresnel_scalar` (and so by every BRDF kernel).
NONE, SCHLICK, DIELECTRIC, CONDUCTOR = 0, 1, 2, 3


@njit(inline="always", **JIT)
def dielectric_scalar(cos_i: float, eta: float) -> tuple[float, float]:
    """(R_s, R_p) of a dielectric interface for incidence cosine ``cos_i`` in [0, 1].

    ``eta`` = n_t / n_i.  Total internal reflection (``eta < 1`` past the critical angle)
    gives (1, 1); ``eta == 1`` gives (0, 0) exactly.  Born & Wolf Eq. (1.5.21).
    """
    if eta == 1.0:  # index-matched: no interface (cos_t = c would be off by rounding)
        return 0.0, 0.0
    c = min(max(cos_i, 0.0), 1.0)
    sin2_t = (1.0 - c * c) / (eta * eta)
    if sin2_t >= 1.0:
        return 1.0, 1.0
    cos_t = math.sqrt(1.0 - sin2_t)
    rs = (c - eta * cos_t) / (c + eta * cos_t)
    rp = (eta * c - cos_t) / (eta * c + cos_t)
    return rs * rs, rp * rp


@njit(inline="always", **JIT)
def conductor_scalar(cos_i: float, n: float, k: float) -> tuple[float, float]:
    """(R_s, R_p) of a conductor with complex index n + ik, exact and cancellation-free.

    With t1 = n² - k² - sin²θ and s = sqrt(t1² + 4n²k²), a² = (s + t1)/2 and
    b² = (s - t1)/2.  The positive one of (s ± t1) is computed directly and the other
    from ab = nk, so large k (t1 << 0) loses nothing.  The numerators are written as
    sums of squares, (a - cosθ)² + b² and (a cosθ - sin²θ)² + b² cos²θ, so they are never
    negative; the result is clamped to [0, 1].  Glassner (14.44)-(14.46).
    """
    c = min(max(cos_i, 0.0), 1.0)
    s2 = 1.0 - c * c
    t1 = n * n - k * k - s2
    s = math.sqrt(t1 * t1 + 4.0 * n * n * k * k)
    if t1 >= 0.0:
        a = math.sqrt(0.5 * (s + t1))
        b = n * k / a if a > 0.0 else 0.0
    else:
        b = math.sqrt(0.5 * (s - t1))
        a = n * k / b if b > 0.0 else 0.0
    ab2 = a * a + b * b
    num_s = (a - c) * (a - c) + b * b
    den_s = (a + c) * (a + c) + b * b
    rs = num_s / den_s if den_s > 0.0 else 1.0
    num_p = (a * c - s2) * (a * c - s2) + b * b * c * c
    den_p = (a * c + s2) * (a * c + s2) + b * b * c * c
    ratio = num_p / den_p if den_p > 0.0 else 1.0
    if ab2 == 0.0:
        return 1.0, 1.0
    rp = rs * ratio
    return min(max(rs, 0.0), 1.0), min(max(rp, 0.0), 1.0)


@njit(inline="always", **JIT)
def schlick_scalar(cos_i: float, f0: float) -> float:
    """Schlick (1994) Eq. (15): F0 + (1 - F0)(1 - cosθ)^5."""
    m = 1.0 - min(max(cos_i, 0.0), 1.0)
    m2 = m * m
    return f0 + (1.0 - f0) * m2 * m2 * m


@njit(inline="always", **JIT)
def conductor_fast(cos_i: float, e1: float, e2: float, nk: float) -> float:
    """Unpolarized conductor reflectance from precomputed e1 = n²-k², e2 = 4n²k², nk.

    Same algebra as :func:`conductor_scalar`, written without branches and with one
    division for (R_s + R_p)/2 = R_s (1 + R_p/R_s)/2 so the kernels vectorize.
    """
    c = min(max(cos_i, 0.0), 1.0)
    s2 = 1.0 - c * c
    t1 = e1 - s2
    s = math.sqrt(t1 * t1 + e2)
    big = math.sqrt(0.5 * (s + abs(t1)))
    small = nk / max(big, 1e-300)
    a = big if t1 >= 0.0 else small
    b = small if t1 >= 0.0 else big
    bb = b * b
    num_s = (a - c) * (a - c) + bb
    den_s = (a + c) * (a + c) + bb
    q_minus = a * c - s2
    q_plus = a * c + s2
    bc = bb * c * c
    num_p = q_minus * q_minus + bc
    den_p = q_plus * q_plus + bc
    # den_s, den_p > 0 for n > 0; the floor only guards the degenerate n = k = 0.
    value = 0.5 * num_s * (den_p + num_p) / max(den_s * den_p, 1e-300)
    return min(max(value, 0.0), 1.0)


@njit(inline="always", **JIT)
def fresnel_scalar(kind: int, cos_i: float, q0: float, q1: float, q2: float) -> float:
    """Unpolarized reflectance for a Fresnel ``kind`` and its kernel constants.

    The constants are those of :meth:`Fresnel.kernel_constants`: ``NONE``: unused;
    ``SCHLICK``: q0 = F0; ``DIELECTRIC``: q0 = eta; ``CONDUCTOR``: q0 = n² - k²,
    q1 = 4 n² k², q2 = n k.
    """
    if kind == CONDUCTOR:
        return conductor_fast(cos_i, q0, q1, q2)
    if kind == DIELECTRIC:
        rs, rp = dielectric_scalar(cos_i, q0)
        return 0.5 * (rs + rp)
    if kind == SCHLICK:
        return schlick_scalar(cos_i, q0)
    return 1.0


@njit(**JIT)
def _fresnel_loop(kind, cos_i, p0, p1, out_s, out_p):
    for i in range(cos_i.shape[0]):
        if kind == CONDUCTOR:
            rs, rp = conductor_scalar(cos_i[i], p0[i], p1[i])
        elif kind == DIELECTRIC:
            rs, rp = dielectric_scalar(cos_i[i], p0[i])
        elif kind == SCHLICK:
            rs = schlick_scalar(cos_i[i], p0[i])
            rp = rs
        else:
            rs = 1.0
            rp = 1.0
        out_s[i] = rs
        out_p[i] = rp


def _evaluate(kind: int, cos_i: ArrayLike, p0: ArrayLike, p1: ArrayLike) -> tuple[NDArray, NDArray]:
    cos_i, p0, p1 = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (cos_i, p0, p1)))
    if not np.all(np.isfinite(cos_i)):
        raise ParameterError("cos_i must be finite")
    shape = cos_i.shape
    flat = [np.array(a).reshape(-1) for a in (cos_i, p0, p1)]  # copies: broadcast views are read-only
    rs, rp = np.empty(flat[0].shape), np.empty(flat[0].shape)
    _fresnel_loop(kind, flat[0], flat[1], flat[2], rs, rp)
    return rs.reshape(shape), rp.reshape(shape)


def _check_positive(name: str, value: ArrayLike, allow_zero: bool = False) -> NDArray:
    arr = np.asarray(value, dtype=np.float64)
    bad = ~np.isfinite(arr) | ((arr < 0) if allow_zero else (arr <= 0))
    if np.any(bad):
        bound = ">= 0" if allow_zero else "> 0"
        raise ParameterError(f"{name} must be finite and {bound}; got {arr[bad].ravel()[:3].tolist()}")
    return arr


def dielectric(cos_i: ArrayLike, eta: ArrayLike, polarized: bool = False):
    """Dielectric Fresnel reflectance, broadcast over ``cos_i`` and ``eta`` (shape ``(...)``).

    Parameters
    ----------
    cos_i : array_like
        Cosine of the incidence angle, clipped to [0, 1].
    eta : array_like
        Relative index n_t / n_i (> 0).  ``eta < 1`` gives total internal reflection past
        the critical angle arcsin(eta).
    polarized : bool
        If True return ``(R_s, R_p)``; otherwise their mean (unpolarized light).
    """
    rs, rp = _evaluate(DIELECTRIC, cos_i, _check_positive("eta", eta), 0.0)
    return (rs, rp) if polarized else 0.5 * (rs + rp)


def conductor(cos_i: ArrayLike, n: ArrayLike, k: ArrayLike, polarized: bool = False):
    """Conductor Fresnel reflectance for complex index ``n + i k`` (shapes broadcast).

    Exact (no Schlick), stable for k up to 1e4 and beyond, values in [0, 1].
    """
    rs, rp = _evaluate(CONDUCTOR, cos_i, _check_positive("n", n), _check_positive("k", k, allow_zero=True))
    return (rs, rp) if polarized else 0.5 * (rs + rp)


def schlick(cos_i: ArrayLike, f0: ArrayLike) -> NDArray:
    """Schlick's approximation F0 + (1 - F0)(1 - cosθ)^5 (shapes broadcast)."""
    f0 = np.asarray(f0, dtype=np.float64)
    if np.any(~np.isfinite(f0) | (f0 < 0) | (f0 > 1)):
        raise ParameterError(f"schlick f0 must lie in [0, 1]; got {f0.ravel()[:3].tolist()}")
    return _evaluate(SCHLICK, cos_i, f0, 0.0)[0]


@lru_cache(maxsize=1)
def _metal_table() -> dict[str, tuple[NDArray, NDArray, NDArray]]:
    text = resources.files("sim").joinpath("data/metals.csv").read_text()
    rows: dict[str, list[tuple[float, float, float]]] = {}
    for line in text.splitlines()[1:]:
        if line.strip():
            name, wl, n, k = line.split(",")
            rows.setdefault(name, []).append((float(wl), float(n), float(k)))
    table = {}
    for name, vals in rows.items():
        arr = np.array(sorted(vals))
        table[name] = (arr[:, 0], arr[:, 1], arr[:, 2])
    return table


def metal_names() -> tuple[str, ...]:
    """Names of the metals with tabulated optical constants (``sim/data/metals.csv``)."""
    return tuple(sorted(_metal_table()))


def metal_index(name: str, wavelengths_nm: ArrayLike = RGB_WAVELENGTHS_NM) -> tuple[NDArray, NDArray]:
    """Complex index (n, k) of a named metal, linearly interpolated at ``wavelengths_nm``.

    Raises
    ------
    ParameterError
        Unknown metal, or a wavelength outside the tabulated range of that metal.
    """
    table = _metal_table()
    if not isinstance(name, str) or name not in table:
        raise ParameterError(f"unknown metal {name!r}; known: {', '.join(metal_names())}")
    wl, n, k = table[name]
    try:
        lam = np.atleast_1d(np.asarray(wavelengths_nm, dtype=np.float64))
    except (TypeError, ValueError):
        raise ParameterError(f"wavelengths_nm must be a number or a list of numbers (nm); got {wavelengths_nm!r}") from None
    if np.any(~np.isfinite(lam)) or lam.min() < wl[0] or lam.max() > wl[-1]:
        raise ParameterError(
            f"wavelengths for metal {name!r} must lie in [{wl[0]:.1f}, {wl[-1]:.1f}] nm; got {lam.tolist()}"
        )
    return np.interp(lam, wl, n), np.interp(lam, wl, k)


@dataclass(frozen=True, eq=False)
class Fresnel:
    """A Fresnel term with per-channel parameters, usable inside BRDF kernels.

    Build one with :meth:`none`, :meth:`schlick_f0`, :meth:`dielectric_eta`,
    :meth:`conductor_nk` or :meth:`metal`.  ``p0`` and ``p1`` have shape ``(C,)`` or ``(1,)``.
    """

    kind: int
    p0: NDArray = field(repr=False)
    p1: NDArray = field(repr=False)
    label: str = ""

    @classmethod
    def none(cls) -> "Fresnel":
        """F = 1 everywhere."""
        return cls(NONE, np.ones(1), np.zeros(1), "none")

    @classmethod
    def schlick_f0(cls, f0: ArrayLike) -> "Fresnel":
        """Schlick's approximation with normal-incidence reflectance ``f0`` in [0, 1]."""
        f0 = np.atleast_1d(np.asarray(f0, dtype=np.float64))
        schlick(1.0, f0)  # validates
        return cls(SCHLICK, f0, np.zeros_like(f0), "schlick")

    @classmethod
    def dielectric_eta(cls, eta: ArrayLike) -> "Fresnel":
        """Exact dielectric Fresnel, ``eta`` = n_t / n_i > 0 (per channel or scalar)."""
        eta = np.atleast_1d(_check_positive("eta", eta))
        return cls(DIELECTRIC, eta, np.zeros_like(eta), "dielectric")

    @classmethod
    def conductor_nk(cls, n: ArrayLike, k: ArrayLike) -> "Fresnel":
        """Exact conductor Fresnel with complex index n + ik (per channel or scalar)."""
        n, k = np.broadcast_arrays(np.atleast_1d(_check_positive("n", n)), np.atleast_1d(_check_positive("k", k, True)))
        return cls(CONDUCTOR, n.copy(), k.copy(), "conductor")

    @classmethod
    def metal(cls, name: str, wavelengths_nm: ArrayLike = RGB_WAVELENGTHS_NM) -> "Fresnel":
        """Conductor Fresnel of a named metal at the given wavelengths (default: RGB)."""
        n, k = metal_index(name, wavelengths_nm)
        return cls(CONDUCTOR, n, k, f"conductor:{name}")

    @property
    def channels(self) -> int:
        """Number of channels the parameters carry (1 means: same for every channel)."""
        return int(self.p0.shape[0])

    def kernel_constants(self, channels: int) -> NDArray:
        """Per-channel constants (3, channels) for :func:`fresnel_scalar`."""
        p0 = np.broadcast_to(self.p0, (channels,))
        p1 = np.broadcast_to(self.p1, (channels,))
        if self.kind == CONDUCTOR:
            rows = (p0 * p0 - p1 * p1, 4.0 * p0 * p0 * p1 * p1, p0 * p1)
        else:
            rows = (p0, p1, np.zeros(channels))
        return np.ascontiguousarray(np.stack(rows), dtype=np.float64)

    def evaluate(self, cos_i: ArrayLike) -> NDArray:
        """Unpolarized reflectance, shape ``cos_i.shape + (channels,)``."""
        cos_i = np.asarray(cos_i, dtype=np.float64)[..., None]
        rs, rp = _evaluate(self.kind, cos_i, self.p0, self.p1)
        return 0.5 * (rs + rp)
