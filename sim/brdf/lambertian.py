"""The Lambertian (ideal diffuse) BRDF, f_r = ρ/π.

References
----------
J. H. Lambert, *Photometria*, 1760; in BRDF form e.g. Nicodemus et al., "Geometrical
Considerations and Nomenclature for Reflectance", NBS Monograph 160, 1977, Eq. (32).
"""

from __future__ import annotations

import math

from numpy.typing import ArrayLike, NDArray

from sim.brdf.base import BRDF, channel_array
from sim.numerics import JIT, njit, prange


@njit(parallel=True, **JIT)
def _lambertian_rows(wi, wo, value, out):
    channels = out.shape[1]
    for r in prange(wi.shape[0]):
        up = wi[r, 2] > 0.0 and wo[r, 2] > 0.0
        for c in range(channels):
            out[r, c] = value[c] if up else 0.0


class Lambertian(BRDF):
    """Ideal diffuse reflector with per-channel albedo ρ in [0, 1]: f_r = ρ/π (1/sr).

    Its directional albedo is exactly ρ at every incidence.
    """

    is_isotropic = True

    def __init__(self, albedo: ArrayLike = 0.8) -> None:
        self.albedo = channel_array("albedo", albedo, 0.0, 1.0)
        self.channels = int(self.albedo.shape[0])
        self._value = self.albedo / math.pi

    def __repr__(self) -> str:
        return f"Lambertian(albedo={self.albedo.tolist()})"

    def _eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        _lambertian_rows(wi, wo, self._value, out)
