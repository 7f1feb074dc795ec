"""Delta (ideal specular) models: the Fresnel mirror and smooth glass.

Their BRDF is a Dirac delta about the mirror direction, f_r = R(θi) δ(wo - r(wi)) /
cosθo, so :meth:`eval` returns 0 for every finite pair of directions (``is_delta`` is True).
The virtual instrument measures them through its aperture model: the reflected beam carries
the fraction :meth:`reflectance` of the incident flux into the direction
:meth:`specular_direction`.

References
----------
F. E. Nicodemus et al., NBS Monograph 160, 1977, Sec. 4 (the specular BRDF as a delta);
M. Born and E. Wolf, *Principles of Optics*, Sec. 1.5 (Fresnel reflection and transmission).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.brdf.base import BRDF, as_directions, channel_array
from sim.fresnel import Fresnel
from sim.geometry import reflect, refract


class Mirror(BRDF):
    """Ideal mirror with a Fresnel term (delta BRDF).

    Parameters
    ----------
    fresnel : Fresnel, optional
        Reflectance at the incidence angle; default a perfect mirror (F = 1).
    """

    is_delta = True

    is_isotropic = True

    def __init__(self, fresnel: Fresnel | None = None) -> None:
        self.fresnel = fresnel if fresnel is not None else Fresnel.none()
        self.channels = self.fresnel.channels

    def __repr__(self) -> str:
        return f"Mirror(fresnel={self.fresnel.label})"

    def _eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        out[...] = 0.0

    def specular_direction(self, wi: ArrayLike) -> NDArray[np.float64]:
        """Direction of the reflected beam, ``(..., 3) -> (..., 3)``."""
        return reflect(as_directions(wi, "wi"))

    def reflectance(self, wi: ArrayLike) -> NDArray[np.float64]:
        """Fraction of incident flux reflected, ``(..., 3) -> (..., C)``; 0 below the horizon."""
        wi = as_directions(wi, "wi")
        cos_i = wi[..., 2]
        r = self.fresnel.evaluate(np.clip(cos_i, 0.0, 1.0))
        return np.where((cos_i > 0.0)[..., None], r, 0.0)


class SmoothGlass(Mirror):
    """Smooth dielectric interface (delta reflection and transmission).

    The gonio-reflectometer sees only the reflected part, R(θi) from the exact dielectric
    Fresnel equations; :meth:`transmittance` (1 - R) and :meth:`transmitted_direction` are
    provided for completeness.

    Parameters
    ----------
    eta : float or array_like
        Relative index n_glass / n_outside (> 0), per channel or scalar.
    """

    def __init__(self, eta: ArrayLike = 1.5) -> None:
        self.eta = channel_array("eta", eta, 1e-6, 1e3)
        super().__init__(Fresnel.dielectric_eta(self.eta))

    def __repr__(self) -> str:
        return f"SmoothGlass(eta={self.eta.tolist()})"

    def transmittance(self, wi: ArrayLike) -> NDArray[np.float64]:
        """Fraction of incident flux transmitted, ``(..., 3) -> (..., C)``."""
        wi = as_directions(wi, "wi")
        return np.where((wi[..., 2] > 0.0)[..., None], 1.0 - self.reflectance(wi), 0.0)

    def transmitted_direction(self, wi: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Refracted direction for the first channel's eta and the TIR mask."""
        return refract(as_directions(wi, "wi"), np.full(np.shape(wi)[:-1], self.eta[0]))
