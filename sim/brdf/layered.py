"""A rough dielectric coat over any base BRDF (varnish, lacquer, clear coat, glazes).

Following the two-layer case of A. Weidlich and A. Wilkie, "Arbitrarily Layered
Micro-Facet Surfaces", GRAPHITE 2007: the light the coat reflects is the coat's
microfacet BRDF; the rest refracts into the coat, is attenuated by absorption on its way
down and up, reflects off the base, and refracts out.  Their simplifications hold here:
the layer is thin against the facets (light leaves where it entered), and the coat's
medium does not scatter.  With η the coat's index relative to the outside,

    f(ωi, ωo) = f_coat(ωi, ωo)
              + T(θi) T(θo) f_base(ωi', ωo') exp(-τ (1/cos θi' + 1/cos θo')) / η²,

where ωi', ωo' are ωi, ωo refracted into the coat (Snell's law: sin θ' = sin θ / η, same
azimuth), T(ω) = 1 - E(ω) is what the rough interface does not reflect, E its own
directional albedo (each facet with its Fresnel factor, facets past their critical angle
totally: :mod:`sim.brdf.coat_albedo`; T -> 1 - F, the smooth Fresnel transmittance of
Born & Wolf Sec. 1.5.2, as α -> 0), τ is
the coat's absorption optical depth at normal incidence (σ_a d), and 1/η² is the n² law of
radiance across the interface (Nicodemus 1963, "Radiance", Am. J. Phys. 31: radiance over
n² is invariant), so that a white Lambertian base under a clear coat reflects
(1 - E(θi)) times the fraction of the base's light that escapes, never more: with
cos θo dωo = η² cos θo' dωo' (the étendue across the interface) the base's share is at
most (1 - E(ωi)) ρ_base(ωi') ≤ 1 - E(ωi), so coat and base together return at most 1 for
every η, on both sides of 1, and every roughness.  (With the smooth 1 - F about the mean
normal instead, a rough coat that reflects more than F, as it does past the facets'
critical angles when η < 1, returned up to 12 % more than came in.)

Unlike Weidlich and Wilkie, who refract about the facet normal of each reflection, the
refraction is taken about the mean surface normal, the smooth-coat limit (exact as
α -> 0).  The base then sees one pair of directions per pair (ωi, ωo), so f is exactly
reciprocal when the base is, and it costs one base evaluation.  Light reflected back down
at the coat's underside (including total internal reflection past the critical angle,
where cos θ' < sqrt(1 - 1/η²)) is not followed: single scattering, as in the paper, so the
model loses that energy rather than inventing any.  For η < 1 (a coat optically thinner
than the outside) directions past the critical angle arcsin η are totally reflected on the
way in, and the base contributes nothing there.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.brdf.coat_albedo import transmittance
from sim.brdf.base import BRDF, CHUNK_ROWS, broadcast_channels, channel_array, common_channels, row_chunks, scalar_param
from sim.brdf.microfacet import Distribution, Microfacet
from sim.errors import ParameterError
from sim.fresnel import Fresnel

#: Allowed coat index relative to the outside (the dielectric Fresnel term's range).
ETA_RANGE = (1e-3, 1e3)
#: Largest absorption optical depth; beyond it the base is invisible in float64 anyway.
TAU_MAX = 700.0


class Layered(BRDF):
    """A rough dielectric coat (GGX, height-correlated Smith) over a base BRDF.

    Parameters
    ----------
    base : BRDF
        What lies under the coat; any non-delta model (another :class:`Layered` too).
    eta : float
        The coat's refractive index relative to the outside, in [1e-3, 1e3] (1.5 for a
        typical varnish; 1 is an index-matched coat, which then only absorbs).
    alpha : float or (float, float)
        GGX roughness of the coat's top interface, αx = αy or (αx, αy), in [1e-7, 10].
    absorption : float or array_like, optional
        Normal-incidence absorption optical depth τ = σ_a d of the coat, per channel or
        scalar, in [0, 700]; 0 (default) is a clear coat.

    Raises
    ------
    ParameterError
        A delta base, parameters out of range (naming the parameter and the range), or
        channel counts that do not agree.
    """

    def __init__(self, base: BRDF, eta: float = 1.5, alpha: float | tuple[float, float] = 0.05,
                 absorption: ArrayLike = 0.0) -> None:
        self.base = self.checked_base(base)
        self.eta = scalar_param("eta", eta, *ETA_RANGE)
        ax, ay = alpha if isinstance(alpha, (tuple, list)) and len(alpha) == 2 else (alpha, alpha)
        self.interface = Fresnel.dielectric_eta(self.eta)
        self.coat = Microfacet(Distribution("ggx", ax, ay, "smith-correlated"), self.interface)
        tau = channel_array("absorption", absorption, 0.0, TAU_MAX)
        self.channels = common_channels([("base", np.ones(base.channels)), ("absorption", tau)])
        self.tau = broadcast_channels(tau, self.channels)
        self.is_reciprocal = base.is_reciprocal
        self.is_isotropic = base.is_isotropic and self.coat.is_isotropic
        self.conserves_energy = base.conserves_energy
        self.wavelengths_nm = base.wavelengths_nm  # the coat does not change what the channels stand for

    @staticmethod
    def checked_base(base: BRDF) -> BRDF:
        """``base`` if a coat can lie over it (a non-delta BRDF); else a :class:`ParameterError`."""
        if not isinstance(base, BRDF):
            raise ParameterError(f"base must be a BRDF; got {type(base).__name__}")
        if base.is_delta:
            raise ParameterError(f"base is a delta model ({base!r}); a coat needs a base with a finite BRDF")
        return base

    def __repr__(self) -> str:
        d = self.coat.distribution
        return f"Layered(eta={self.eta:g}, alpha=({d.px:g}, {d.py:g}), absorption={self.tau.tolist()}, base={self.base!r})"

    def refracted(self, w: NDArray) -> tuple[NDArray, NDArray]:
        """Directions ``w`` (M, 3) refracted into the coat and their transmittance T (M,).

        The refracted direction keeps the azimuth and has sin θ' = sin θ / η:
        (wx/η, wy/η, sqrt(wz² + (1 - 1/η²)(wx² + wy²))), which has the length of w, equals w
        for η = 1, and for η > 1 sums positive terms (no cancellation at grazing angles).
        T = 1 - E(w), E the rough interface's own directional albedo
        (:mod:`sim.brdf.coat_albedo`), so what the coat reflects and what it lets through
        never exceed what came in; T is 0 at or below the horizon and past the critical angle
        (η < 1).  Those rows get the normal, so the base is only ever evaluated at unit
        directions.
        """
        inv_eta = 1.0 / self.eta
        sin2 = w[:, 0] * w[:, 0] + w[:, 1] * w[:, 1]
        cos2_in = w[:, 2] * w[:, 2] + (1.0 - inv_eta * inv_eta) * sin2
        passes = (w[:, 2] > 0.0) & (cos2_in > 0.0)
        inside = np.empty_like(w)
        inside[:, :2] = np.where(passes[:, None], w[:, :2] * inv_eta, 0.0)
        inside[:, 2] = np.sqrt(np.where(passes, cos2_in, 1.0))
        d = self.coat.distribution
        smooth = self.interface.evaluate(np.clip(w[:, 2], 0.0, 1.0))[:, 0]
        return inside, np.where(passes, transmittance(w, smooth, self.eta, d.px, d.py), 0.0)

    def _eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        step = min(wi.shape[0], CHUNK_ROWS)
        coat, base = np.empty((step, 1)), np.empty((step, self.base.channels))
        for rows in row_chunks(wi.shape[0]):
            size = rows.stop - rows.start
            self._eval_chunk(wi[rows], wo[rows], out[rows], coat[:size], base[:size])

    def _eval_chunk(self, wi: NDArray, wo: NDArray, out: NDArray, coat: NDArray, base: NDArray) -> None:
        """Coat plus the attenuated base (module docstring) for one bounded chunk of rows."""
        self.coat._eval_rows(wi, wo, coat)
        wi_in, t_in = self.refracted(wi)
        wo_in, t_out = self.refracted(wo)
        self.base._eval_rows(wi_in, wo_in, base)
        weight = t_in * t_out / (self.eta * self.eta)
        if np.any(self.tau > 0.0):
            path = 1.0 / wi_in[:, 2] + 1.0 / wo_in[:, 2]  # cos θ' > 0 by construction (1 where T = 0)
            out[...] = weight[:, None] * base * np.exp(-self.tau * path[:, None])
        else:
            out[...] = weight[:, None] * base
        out += coat

