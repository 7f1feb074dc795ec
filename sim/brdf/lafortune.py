"""Generalized cosine lobes of Lafortune et al. (1997) and the Ngan (2005) MERL presets.

    f_r = ρd/π + Σ_j ρs,j (n_j + 2)/(2π) · max(0, [Cxy,j (ix ox + iy oy) + Cz,j iz oz] / m_j)^(n_j)

(E. Lafortune, S.-C. Foo, K. Torrance, D. Greenberg, "Non-Linear Approximation of
Reflectance Functions", SIGGRAPH 1997, Eq. 3, isotropic Cx = Cy = Cxy), with m_j =
max(|Cxy,j|, |Cz,j|).  Dividing by m_j separates the lobe's *shape* (direction and
exponent) from its *magnitude* ρs,j: Ngan, Durand & Matusik ("Experimental Analysis of BRDF
Models", EGSR 2005) report C as a unit vector and the magnitude in ρs, and with this
normalization a lobe with Cxy = -Cz is exactly the normalized Phong lobe of
:class:`sim.brdf.phong.Phong`.  The lobe is reciprocal (symmetric in wi and wo).

1 - base/m is computed as |r - wo|²/2 - (a + 1)(ix ox + iy oy) - (b - 1) iz oz with
a = Cxy/m, b = Cz/m and r the mirror of wi, which has no cancellation for near-specular
lobes (a ≈ -1, b ≈ 1) with exponents up to 1e9.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from functools import lru_cache
from importlib import resources

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.brdf.base import BRDF, broadcast_channels, channel_array, common_channels, scalar_param
from sim.errors import ParameterError
from sim.numerics import JIT, load_pair, njit, pow_cos, prange

EXPONENT_MAX = 1e9


@njit(parallel=True, **JIT)
def _lafortune_rows(wi, wo, rd_over_pi, cxy, cz, exponent, rho_s, out):
    channels = out.shape[1]
    lobes = cxy.shape[0]
    for r in prange(wi.shape[0]):
        up, ix, iy, iz, ox, oy, oz = load_pair(wi, wo, r, out)
        if not up:
            continue
        for c in range(channels):
            out[r, c] = rd_over_pi[c]
        p = ix * ox + iy * oy
        q = iz * oz
        dx, dy, dz = -ix - ox, -iy - oy, iz - oz
        mirror_gap = 0.5 * (dx * dx + dy * dy + dz * dz)
        for j in range(lobes):
            one_minus = mirror_gap - (cxy[j] + 1.0) * p - (cz[j] - 1.0) * q
            lobe = (exponent[j] + 2.0) / (2.0 * math.pi) * pow_cos(one_minus, exponent[j])
            for c in range(channels):
                out[r, c] += rho_s[j, c] * lobe


class Lafortune(BRDF):
    """Isotropic Lafortune BRDF: a diffuse term plus generalized cosine lobes.

    Parameters
    ----------
    rho_d : float or array_like
        Diffuse albedo per channel in [0, 1].
    lobes : sequence of dict
        Each ``{"cxy": float, "cz": float, "n": float, "rho_s": float or list}``; (cxy, cz)
        not both zero, n in [0, 1e9], rho_s per channel >= 0.
    name : str, optional
        Label (preset name).

    Notes
    -----
    Fitted lobes do not in general conserve energy, so ``conserves_energy`` is False.
    """

    conserves_energy = False

    is_isotropic = True

    def __init__(self, rho_d: ArrayLike, lobes: list[dict], name: str = "") -> None:
        self.name = name
        self.rho_d = channel_array("rho_d", rho_d, 0.0, 1.0)
        if not isinstance(lobes, (list, tuple)):
            raise ParameterError(f"lobes must be a list of lobe tables; got {type(lobes).__name__}")
        rho_s, cxy, cz, ns = [], [], [], []
        for j, lobe in enumerate(lobes):
            if not isinstance(lobe, Mapping):
                raise ParameterError(f"lobes[{j}] must be a table {{cxy, cz, n, rho_s}}; got {lobe!r}")
            cxy_j = scalar_param(f"lobes[{j}].cxy", lobe.get("cxy"), -1e6, 1e6)
            cz_j = scalar_param(f"lobes[{j}].cz", lobe.get("cz"), -1e6, 1e6)
            m = max(abs(cxy_j), abs(cz_j))
            if m == 0.0:
                raise ParameterError(f"lobes[{j}]: cxy and cz must not both be 0")
            cxy.append(cxy_j / m)
            cz.append(cz_j / m)
            ns.append(scalar_param(f"lobes[{j}].n", lobe.get("n"), 0.0, EXPONENT_MAX))
            rho_s.append(channel_array(f"lobes[{j}].rho_s", lobe.get("rho_s"), 0.0, 1e6))
        self.channels = common_channels([("rho_d", self.rho_d)] + [(f"lobes[{j}].rho_s", a) for j, a in enumerate(rho_s)])
        self._rd_over_pi = broadcast_channels(self.rho_d, self.channels) / math.pi
        self._cxy = np.array(cxy, dtype=np.float64)
        self._cz = np.array(cz, dtype=np.float64)
        self._n = np.array(ns, dtype=np.float64)
        self._rho_s = np.array([broadcast_channels(a, self.channels) for a in rho_s], dtype=np.float64).reshape(
            len(rho_s), self.channels
        )

    def __repr__(self) -> str:
        return f"Lafortune({self.name or 'custom'}, lobes={len(self._n)}, channels={self.channels})"

    def _eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        _lafortune_rows(wi, wo, self._rd_over_pi, self._cxy, self._cz, self._n, self._rho_s, out)


@lru_cache(maxsize=1)
def _ngan_fits() -> dict[str, dict]:
    text = resources.files("sim").joinpath("data/ngan2005_lafortune1_fits.csv").read_text()
    lines = text.strip().splitlines()
    header = lines[0].split(",")
    fits = {}
    for line in lines[1:]:
        row = dict(zip(header, line.split(",")))
        fits[row["name"]] = {
            "rho_d": [float(row[f"rho_d_{c}"]) for c in "rgb"],
            "lobes": [{
                "cxy": float(row["Cxy"]), "cz": float(row["Cz"]), "n": float(row["n"]),
                "rho_s": [float(row[f"rho_s_{c}"]) for c in "rgb"],
            }],
        }
    return fits


def preset_names() -> tuple[str, ...]:
    """Names of the Ngan et al. (2005) single-lobe Lafortune fits to the MERL materials."""
    return tuple(sorted(_ngan_fits()))


def preset(name: str) -> Lafortune:
    """The RGB Lafortune fit of Ngan et al. (2005) to a MERL material, e.g. ``"alum-bronze"``.

    Raises
    ------
    ParameterError
        Unknown preset name (the message lists close matches).
    """
    fits = _ngan_fits()
    if name not in fits:
        import difflib

        close = difflib.get_close_matches(name, fits, n=5)
        raise ParameterError(f"unknown preset {name!r}; close matches: {close or 'none'} ({len(fits)} presets)")
    fit = fits[name]
    return Lafortune(fit["rho_d"], fit["lobes"], name=name)
