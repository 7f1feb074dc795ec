"""Microfacet BRDFs: a distribution object composed with a free Fresnel term.

f_r(wi, wo) = D(h) G(wi, wo) F(wi·h) / (4 cosθi cosθo)   (Cook & Torrance 1982 Eq. 2 with
the 1/4 of Walter et al. 2007 Eq. 20), h = (wi + wo)/|wi + wo|.

:class:`Distribution` holds the normal distribution (GGX, Beckmann or Blinn, isotropic or
anisotropic) and its masking mode; :class:`Microfacet` composes it with a
:class:`sim.fresnel.Fresnel`.  Cook-Torrance is ``Microfacet`` with the Blinn distribution
and V-groove masking (:func:`cook_torrance`).

The whole evaluation is one numba kernel per call (threads over rows with ``prange``), so
an RGB GGX conductor evaluates directly into the output array.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.brdf import ggx_conductor
from sim.brdf.base import BRDF, as_directions, broadcast_channels, scalar_param
from sim.brdf.distributions import (
    BLINN, DISTRIBUTION_CODES, GGX, MASK_CORRELATED, MASK_SEPARABLE, MASK_VGROOVE, MASKING_CODES,
    distribution_d, masking_over_cosines, smith_lambda,
)
from sim.errors import ParameterError
from sim.fresnel import CONDUCTOR, Fresnel, conductor_fast, fresnel_scalar
from sim.numerics import JIT, half_and_cos, njit, prange

#: Smallest roughness accepted (α); below it use the delta mirror.
ALPHA_MIN = 1e-7
#: Largest Blinn exponent accepted.
EXPONENT_MAX = 1e9


#: Rows per block of the two-pass kernel: geometry into L1-resident scratch, then one
#: vectorizable loop per channel for the Fresnel term.
BLOCK = 512


@njit(inline="always", **JIT)
def _ggx_smith(ix, iy, iz, ox, oy, oz, hx, hy, hz, mask, ax, ay):
    """D G / (iz oz) for GGX with Smith masking, with a single division.

    Same formulas as :func:`distribution_d` and :func:`masking_over_cosines` (GGX branch),
    with L(w) = A / (2 q), q = sqrt(wz² + A) + wz, brought over one common denominator.
    """
    ax2, ay2 = ax * ax, ay * ay
    t = hx * hx / ax2 + hy * hy / ay2 + hz * hz
    a_i = ax2 * ix * ix + ay2 * iy * iy
    a_o = ax2 * ox * ox + ay2 * oy * oy
    q_i = math.sqrt(iz * iz + a_i) + iz
    q_o = math.sqrt(oz * oz + a_o) + oz
    if mask == MASK_CORRELATED:
        den = 2.0 * iz * oz * q_i * q_o + (oz * a_i * q_o + iz * a_o * q_i)
        num = 2.0 * q_i * q_o
    else:
        den = (2.0 * iz * q_i + a_i) * (2.0 * oz * q_o + a_o)
        num = 4.0 * q_i * q_o
    return num / max(math.pi * ax * ay * t * t * den, 1e-300)


@njit(**JIT)
def _geometry_block(comp, m, kind, mask, px, py, base, cos_d):
    """base[j] = D G / (4 iz oz) and cos_d[j] = wi·h for the first m rows of a block.

    ``comp`` holds one contiguous row per component (ix, iy, iz, ox, oy, oz), and the
    GGX + Smith case has a loop of its own without branches, so both loops vectorize.
    """
    ix_, iy_, iz_, ox_, oy_, oz_ = comp[0], comp[1], comp[2], comp[3], comp[4], comp[5]
    if kind == GGX and mask != MASK_VGROOVE:
        for j in range(m):
            ix, iy, iz, ox, oy, oz = ix_[j], iy_[j], iz_[j], ox_[j], oy_[j], oz_[j]
            hx, hy, hz, c = half_and_cos(ix, iy, iz, ox, oy, oz)
            dg = _ggx_smith(ix, iy, iz, ox, oy, oz, hx, hy, hz, mask, px, py)
            base[j] = 0.25 * dg if (iz > 0.0) & (oz > 0.0) else 0.0
            cos_d[j] = c
        return
    for j in range(m):
        ix, iy, iz, ox, oy, oz = ix_[j], iy_[j], iz_[j], ox_[j], oy_[j], oz_[j]
        hx, hy, hz, c = half_and_cos(ix, iy, iz, ox, oy, oz)
        dg = distribution_d(kind, hx, hy, hz, px, py) * masking_over_cosines(
            mask, kind, ix, iy, iz, ox, oy, oz, hz, c, px, py)
        base[j] = 0.25 * dg if (iz > 0.0) & (oz > 0.0) else 0.0
        cos_d[j] = c


@njit(**JIT)
def _fresnel_block(cos_d, m, fkind, fconst, fres):
    """fres[c, j] = F_c(cos_d[j]) for the first m rows of a block."""
    for c in range(fres.shape[0]):
        q0, q1, q2 = fconst[0, c], fconst[1, c], fconst[2, c]
        row = fres[c]
        if fkind == CONDUCTOR:  # hoisted so the hot loop has no branch and vectorizes
            for j in range(m):
                row[j] = conductor_fast(cos_d[j], q0, q1, q2)
        else:
            for j in range(m):
                row[j] = fresnel_scalar(fkind, cos_d[j], q0, q1, q2)


@njit(parallel=True, **JIT)
def _microfacet_rows(wi, wo, kind, mask, px, py, fkind, fconst, scale, out):
    rows = wi.shape[0]
    channels = out.shape[1]
    for block in prange((rows + BLOCK - 1) // BLOCK):
        start = block * BLOCK
        m = min(start + BLOCK, rows) - start
        comp = np.empty((6, BLOCK))  # (rows, 3) x 2 -> one contiguous row per component
        for j in range(m):
            r = start + j
            comp[0, j] = wi[r, 0]
            comp[1, j] = wi[r, 1]
            comp[2, j] = wi[r, 2]
            comp[3, j] = wo[r, 0]
            comp[4, j] = wo[r, 1]
            comp[5, j] = wo[r, 2]
        base = np.empty(BLOCK)
        cos_d = np.empty(BLOCK)
        fres = np.empty((channels, BLOCK))
        _geometry_block(comp, m, kind, mask, px, py, base, cos_d)
        _fresnel_block(cos_d, m, fkind, fconst, fres)
        for c in range(channels):  # contiguous scratch -> interleaved (rows, channels) output
            s_c = scale[c]
            for j in range(m):
                out[start + j, c] = s_c * base[j] * fres[c, j]


@njit(**JIT)
def _d_rows(h, kind, px, py, out):
    for r in range(h.shape[0]):
        out[r] = distribution_d(kind, h[r, 0], h[r, 1], h[r, 2], px, py)


@njit(**JIT)
def _lambda_rows(w, kind, px, py, out):
    for r in range(w.shape[0]):
        out[r] = smith_lambda(kind, w[r, 0], w[r, 1], w[r, 2], px, py)


@dataclass(frozen=True)
class Distribution:
    """A microfacet normal distribution with its masking-shadowing mode.

    Parameters
    ----------
    name : {"ggx", "beckmann", "blinn"}
    px, py : float
        Roughness αx, αy in [1e-7, 10] for GGX and Beckmann; cosine-power exponents ex, ey
        in [0, 1e9] for Blinn.
    masking : {"smith-separable", "smith-correlated", "v-groove"}
    """

    name: str
    px: float
    py: float
    masking: str = "smith-correlated"

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or self.name not in DISTRIBUTION_CODES:
            raise ParameterError(f"distribution must be one of {sorted(DISTRIBUTION_CODES)}; got {self.name!r}")
        if not isinstance(self.masking, str) or self.masking not in MASKING_CODES:
            raise ParameterError(f"masking must be one of {sorted(MASKING_CODES)}; got {self.masking!r}")
        if self.name == "blinn":
            scalar_param("exponent", self.px, 0.0, EXPONENT_MAX)
            scalar_param("exponent", self.py, 0.0, EXPONENT_MAX)
        else:
            scalar_param("alpha", self.px, ALPHA_MIN, 10.0)
            scalar_param("alpha", self.py, ALPHA_MIN, 10.0)
        object.__setattr__(self, "px", float(self.px))
        object.__setattr__(self, "py", float(self.py))

    @property
    def kind(self) -> int:
        return DISTRIBUTION_CODES[self.name]

    @property
    def mask(self) -> int:
        return MASKING_CODES[self.masking]

    @property
    def is_isotropic(self) -> bool:
        return self.px == self.py

    def D(self, h: ArrayLike) -> NDArray[np.float64]:
        """Distribution of normals D(h) in 1/sr, ``(..., 3) -> (...)``."""
        h = as_directions(h, "h")
        out = np.empty(h.shape[:-1])
        _d_rows(np.ascontiguousarray(h).reshape(-1, 3), self.kind, self.px, self.py, out.reshape(-1))
        return out

    def Lambda(self, w: ArrayLike) -> NDArray[np.float64]:
        """Smith Λ(w), ``(..., 3) -> (...)`` (inf at and below the horizon)."""
        w = as_directions(w, "w")
        out = np.empty(w.shape[:-1])
        _lambda_rows(np.ascontiguousarray(w).reshape(-1, 3), self.kind, self.px, self.py, out.reshape(-1))
        return out

    def G1(self, w: ArrayLike) -> NDArray[np.float64]:
        """Smith masking G1(w) = 1 / (1 + Λ(w)), ``(..., 3) -> (...)``."""
        return 1.0 / (1.0 + self.Lambda(w))


def _check_channels(fresnel: Fresnel, scale: NDArray) -> int:
    counts = {fresnel.channels, scale.shape[0]} - {1}
    if len(counts) > 1:
        raise ParameterError(f"fresnel has {fresnel.channels} channels but scale has {scale.shape[0]}")
    return counts.pop() if counts else 1


class Microfacet(BRDF):
    """Microfacet reflection BRDF, D G F / (4 cosθi cosθo).

    Parameters
    ----------
    distribution : Distribution
        Normal distribution and masking.
    fresnel : Fresnel
        Fresnel term evaluated at the angle between wi and h.
    scale : array_like, optional
        Per-channel factor k_s in [0, 1] (default 1).

    Notes
    -----
    Energy: with F <= 1 and the exact Smith masking of GGX or Beckmann the albedo is <= 1
    (single scattering only), and ``conserves_energy`` is True.  It is False for

    * V-groove masking (Cook-Torrance): no bound is proven;
    * the Blinn distribution with Smith masking: its Λ is Walter's (2007, Sec. 5.2)
      Beckmann approximation with α = sqrt(2/(e+2)), not the exact Λ of the Blinn D, and
      the albedo exceeds 1 at grazing incidence (measured at θi = 89.9999°: 1.77 for e = 0,
      1.38 for e = 1, 1.0074 for e = 100, height-correlated; ``tests/sim/test_extremes.py``).

    References
    ----------
    R. Cook and K. Torrance, "A Reflectance Model for Computer Graphics", ACM TOG 1(1), 1982.
    B. Walter et al., "Microfacet Models for Refraction through Rough Surfaces", EGSR 2007.
    """

    def __init__(self, distribution: Distribution, fresnel: Fresnel | None = None, scale: ArrayLike = 1.0) -> None:
        from sim.brdf.base import channel_array

        self.distribution = distribution
        self.fresnel = fresnel if fresnel is not None else Fresnel.none()
        scale_arr = channel_array("ks", scale, 0.0, 1.0)
        self.channels = _check_channels(self.fresnel, scale_arr)
        self._fresnel_constants = self.fresnel.kernel_constants(self.channels)
        self._scale = broadcast_channels(scale_arr, self.channels)
        self.conserves_energy = distribution.mask != MASK_VGROOVE and distribution.kind != BLINN
        fused = (distribution.kind == GGX and distribution.mask != MASK_VGROOVE, self.fresnel.kind == CONDUCTOR,
                 self.fresnel.p0, self.fresnel.p1, self.channels)
        self.checks_rows = ggx_conductor.applies(*fused)
        self.has_float32_kernel = ggx_conductor.applies(*fused, ggx_conductor.FLOAT32)
        if self.checks_rows:
            self._fused_constants = ggx_conductor.kernel_constants(
                self._fresnel_constants, self._scale, distribution.px, distribution.py,
                distribution.mask == MASK_CORRELATED)

    @property
    def is_isotropic(self) -> bool:
        """Declared isotropy: the distribution's two roughnesses are equal."""
        return self.distribution.is_isotropic

    def __repr__(self) -> str:
        d = self.distribution
        return f"Microfacet({d.name}, px={d.px:g}, py={d.py:g}, masking={d.masking}, fresnel={self.fresnel.label})"

    def _eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> int:
        """Write f_r into ``out``; returns the number of bad rows (see ``checks_rows``)."""
        if not self.checks_rows:
            self._general_rows(wi, wo, out)
            return 0
        d = self.distribution
        return ggx_conductor.evaluate(wi, wo, d.px, d.py, d.mask == MASK_CORRELATED, self._fused_constants,
                                      out, self._general_rows)

    def _general_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        d = self.distribution
        _microfacet_rows(wi, wo, d.kind, d.mask, d.px, d.py, self.fresnel.kind, self._fresnel_constants, self._scale, out)


def cook_torrance(exponent: float, fresnel: Fresnel | None = None, scale: ArrayLike = 1.0) -> Microfacet:
    """Cook-Torrance: Blinn D (e+2)/2π cos^e θh, V-groove G, Fresnel, / (4 cosθi cosθo)."""
    return Microfacet(Distribution("blinn", exponent, exponent, "v-groove"), fresnel, scale)


__all__ = ["Distribution", "Microfacet", "cook_torrance", "BLINN", "MASK_CORRELATED", "MASK_SEPARABLE", "MASK_VGROOVE"]
