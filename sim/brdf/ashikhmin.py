"""The anisotropic Phong BRDF of Ashikhmin & Shirley (2000).

f_r = f_s + f_d with (M. Ashikhmin and P. Shirley, "An Anisotropic Phong BRDF Model",
JGT 5(2), 2000, Eqs. 4 and 5):

    f_s = sqrt((nu+1)(nv+1)) / (8π) · hz^((nu hx² + nv hy²)/(1 - hz²))
          / ((h·k) max(iz, oz)) · F(h·k),     F = rs + (1 - rs)(1 - h·k)^5
    f_d = 28 rd / (23π) (1 - rs) (1 - (1 - iz/2)^5) (1 - (1 - oz/2)^5)

The specular lobe's normalization is approximate (the paper's Sec. 3.1), so the model does
not claim energy conservation at grazing incidence; it is reciprocal.
"""

from __future__ import annotations

import math

from numpy.typing import ArrayLike, NDArray

from sim.brdf.base import BRDF, broadcast_channels, channel_array, common_channels, scalar_param
from sim.errors import ParameterError
from sim.fresnel import schlick_scalar
from sim.numerics import JIT, half_and_cos, load_pair, njit, pow_cos, prange

EXPONENT_MAX = 1e9


@njit(inline="always", **JIT)
def _pow5(x: float) -> float:
    x2 = x * x
    return x2 * x2 * x


@njit(parallel=True, **JIT)
def _ashikhmin_rows(wi, wo, nu, nv, rd, rs, out):
    channels = out.shape[1]
    norm = math.sqrt((nu + 1.0) * (nv + 1.0)) / (8.0 * math.pi)
    for r in prange(wi.shape[0]):
        up, ix, iy, iz, ox, oy, oz = load_pair(wi, wo, r, out)
        if not up:
            continue
        hx, hy, hz, k_dot_h = half_and_cos(ix, iy, iz, ox, oy, oz)
        s = hx * hx + hy * hy
        exponent = (nu * hx * hx + nv * hy * hy) / s if s > 0.0 else 0.0
        lobe = norm * pow_cos(s / (1.0 + hz), exponent) / (k_dot_h * max(iz, oz))
        diffuse = 28.0 / (23.0 * math.pi) * (1.0 - _pow5(1.0 - 0.5 * iz)) * (1.0 - _pow5(1.0 - 0.5 * oz))
        for c in range(channels):
            out[r, c] = lobe * schlick_scalar(k_dot_h, rs[c]) + diffuse * rd[c] * (1.0 - rs[c])


class AshikhminShirley(BRDF):
    """Ashikhmin-Shirley anisotropic Phong BRDF.

    Parameters
    ----------
    rd, rs : float or array_like
        Diffuse and specular reflectance per channel, in [0, 1].
    nu, nv : float
        Phong exponents along the tangent x and bitangent y, in [0, 1e9].
    """

    conserves_energy = False

    def __init__(self, rd: ArrayLike = 0.5, rs: ArrayLike = 0.05, nu: float = 100.0, nv: float = 100.0) -> None:
        self.rd = channel_array("rd", rd, 0.0, 1.0)
        self.rs = channel_array("rs", rs, 0.0, 1.0)
        self.nu = scalar_param("nu", nu, 0.0, EXPONENT_MAX)
        self.nv = scalar_param("nv", nv, 0.0, EXPONENT_MAX)
        self.channels = common_channels([("rd", self.rd), ("rs", self.rs)])
        self._rd = broadcast_channels(self.rd, self.channels)
        self._rs = broadcast_channels(self.rs, self.channels)

    def __repr__(self) -> str:
        return f"AshikhminShirley(rd={self.rd.tolist()}, rs={self.rs.tolist()}, nu={self.nu:g}, nv={self.nv:g})"

    def _eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        _ashikhmin_rows(wi, wo, self.nu, self.nv, self._rd, self._rs, out)


__all__ = ["AshikhminShirley", "ParameterError"]
