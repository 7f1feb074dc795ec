"""Normalized Phong and Blinn-Phong: a Lambertian term plus a cosine-power lobe.

* Phong (Phong 1975; normalization of Lewis 1994, Eq. 7):
  f_r = kd/π + ks (n+2)/(2π) cos^n α, α the angle between wo and the mirror direction of wi.
  With kd + ks <= 1 the albedo is <= 1 at every incidence (Lewis 1994, Sec. 3).
* Blinn-Phong (Blinn 1977) with the normalization (n+8)/(8π) of Akenine-Möller, Haines &
  Hoffman, *Real-Time Rendering* 3rd ed., Eq. (7.49):
  f_r = kd/π + ks (n+8)/(8π) cos^n θh.  That factor is an approximation, so this model does
  not claim energy conservation (its albedo exceeds ks at grazing incidence).

Cosine powers use :func:`sim.numerics.pow_cos` with 1 - cos computed without cancellation
(|r - wo|²/2 for Phong, (hx² + hy²)/(1 + hz) for Blinn), so exponents up to 1e9 are exact.
"""

from __future__ import annotations

import math

from numpy.typing import ArrayLike, NDArray

from sim.brdf.base import BRDF, broadcast_channels, channel_array, common_channels, scalar_param
from sim.errors import ParameterError
from sim.numerics import JIT, half_and_cos, load_pair, njit, pow_cos, prange

EXPONENT_MAX = 1e9


@njit(parallel=True, **JIT)
def _phong_rows(wi, wo, blinn, exponent, norm, kd_over_pi, ks, out):
    channels = out.shape[1]
    for r in prange(wi.shape[0]):
        up, ix, iy, iz, ox, oy, oz = load_pair(wi, wo, r, out)
        if not up:
            continue
        if blinn:
            hx, hy, hz, _ = half_and_cos(ix, iy, iz, ox, oy, oz)
            one_minus = (hx * hx + hy * hy) / (1.0 + hz)
        else:
            dx, dy, dz = -ix - ox, -iy - oy, iz - oz
            one_minus = 0.5 * (dx * dx + dy * dy + dz * dz)
        lobe = norm * pow_cos(one_minus, exponent)
        for c in range(channels):
            out[r, c] = kd_over_pi[c] + ks[c] * lobe


class Phong(BRDF):
    """Energy-normalized Phong: kd/π + ks (n+2)/(2π) cos^n α.

    Parameters
    ----------
    kd, ks : float or array_like
        Diffuse and specular albedo per channel, each in [0, 1] with kd + ks <= 1.
    exponent : float
        Cosine power n in [0, 1e9].
    """

    _blinn = False

    is_isotropic = True

    def __init__(self, kd: ArrayLike = 0.5, ks: ArrayLike = 0.5, exponent: float = 50.0) -> None:
        self.kd = channel_array("kd", kd, 0.0, 1.0)
        self.ks = channel_array("ks", ks, 0.0, 1.0)
        self.exponent = scalar_param("exponent", exponent, 0.0, EXPONENT_MAX)
        self.channels = common_channels([("kd", self.kd), ("ks", self.ks)])
        total = broadcast_channels(self.kd, self.channels) + broadcast_channels(self.ks, self.channels)
        if self.conserves_energy and (total > 1.0 + 1e-12).any():
            raise ParameterError(f"kd + ks must be <= 1 for energy conservation; got {total.tolist()}")
        self._kd_over_pi = broadcast_channels(self.kd, self.channels) / math.pi
        self._ks = broadcast_channels(self.ks, self.channels)
        n = self.exponent
        self._norm = (n + 8.0) / (8.0 * math.pi) if self._blinn else (n + 2.0) / (2.0 * math.pi)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(kd={self.kd.tolist()}, ks={self.ks.tolist()}, exponent={self.exponent:g})"

    def _eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        _phong_rows(wi, wo, self._blinn, self.exponent, self._norm, self._kd_over_pi, self._ks, out)


class BlinnPhong(Phong):
    """Blinn-Phong: kd/π + ks (n+8)/(8π) cos^n θh (approximate normalization; see module)."""

    _blinn = True
    conserves_energy = False
