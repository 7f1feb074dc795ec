"""The fast pearlescent BRDF: single scattering by the oriented platelets, the rest in closed form.

The layer (A. Guillén et al., "A General Framework for Pearlescent Materials", ACM TOG
39(6), 2020, Sec. 4-5): a binder of index η and thickness H over a Lambertian base of
albedo a, holding platelets (area per volume ρA, orientations Beckmann(``normal_deviation``),
facets Beckmann(``roughness``)) that reflect R(θ) and transmit T(θ) straight on
(:mod:`.stack`), under a GGX interface.  Outside,

    f(ωi, ωo) = f_top(ωi, ωo) + T_top(ωi) T_top(ωo) f_in(ωi', ωo') / η²

exactly as :class:`sim.brdf.layered.Layered` (whose T = 1 - E this model reuses,
tabulated over cos θ, and whose refraction about the mean normal it repeats in its kernel:
ωi', ωo' with sin θ' = sin θ / η, the n² law of radiance).  Inside, with
μ = cos θ' and depth rates (per unit of vertical depth) of reflection s(μ) = ρA ĉ(μ) R̄(μ)
and absorption k(μ) = ρA ĉ(μ) (1 - R̄ - T̄) + σ_a / μ (ĉ of :mod:`.params`):

* single scattering by one platelet at depth z, attenuated on the way down and up (the
  slab single-scattering integral of a medium with the microflake-like phase function
  ρA p(h) R(ωi'·h) / 4 of flat mirrors with normal density p(h); H. C. van de Hulst,
  *Multiple Light Scattering*, 1980, Sec. 5.2; Guillén et al. Sec. 4.2):

      f_ss = ρA p(h) R(ωi'·h) / (4 μi μo) · (1 - e^{-H(βi + βo)}) / (βi + βo),  β = s + k,

  p(h) = D(h) cos θh, D Beckmann of width sqrt(normal_deviation² + roughness²);
* the rest of what the platelets send up without reaching the base, in a lobe of width
  √3 times that (the third order dominates), carrying R_ms(μ) = R_L / (1 - F R_L) - A_ss:
  R_L, T_L the platelet slab's reflectance and transmittance at μ, exact for aligned
  platelets, which keep |μ| and so make each μ a two-flux problem with constant rates
  (P. Kubelka and F. Munk, Z. Tech. Phys. 12, 1931, the hyperbolic solution), F the top's
  reflectance from below (1 past the critical angle), A_ss the single-scattering albedo
  s (1 - e^{-2Hβ}) / 2β; the lobe is written p_ms(h) N(μi) N(μo) / (4 μi μo) with
  N = sqrt(R_ms / ĉ_ms), reciprocal by construction;
* the base: g(μ) = T_L / (1 - F R_L) reaches it from μ (and, by reciprocity, leaves the
  layer from it), the layer and the top send u(μ) = R_L + T_L² F / (1 - F R_L) back down,
  U = ∫ u 2μ dμ, and the base term is a g(μi) g(μo) / (π (1 - a U)).

The rough top refracts each way through a tilted facet, which turns a direction inside
by k(μ') δ for a facet slope δ, k = |cos θ / η - cos θ'| (to first order, from Snell's law
about the facet normal), and a half vector by half that; with the GGX top's slope spread
taken as α_top per axis (measured on the walk: 10.2° of outgoing spread for α_top = 0.2
at 40°, where this gives 10.4°), the lobes' widths become
α² + (k(μi)² + k(μo)²) α_top² / 2 (slope variances add; symmetric, so still reciprocal).

With a white base and no absorption every term but the lobes' shapes is exact in the
two-flux picture (R_L + T_L = 1 gives u + e = 1, all light leaves); the model is
reciprocal (every factor is symmetric in ωi', ωo').  What it neglects, measured against
:class:`.monte_carlo.PearlescentMC` by ``bench/bench_pearlescent.py``: the change of |μ| at
each platelet (the lobes' exact shapes, the energy a lobe sends past the critical angle,
which is lost), the rough top's refraction (about the mean normal, its blur only as the widths above),
and correlations
between the way down and up (none in a medium).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sim.brdf.base import BRDF, CHUNK_ROWS, row_chunks
from sim.brdf.distributions import BECKMANN, distribution_d
from sim.brdf.lambertian import Lambertian
from sim.brdf.layered import Layered
from sim.brdf.pearlescent.params import Layer, mean_projection
from sim.numerics import JIT, njit, prange

#: The multiple-scattering lobe's width over the single-scattering one's.
MS_WIDTH = math.sqrt(3.0)
#: Nodes of the tables over the outside cosine (uniform on [0, 1]).
OUT_NODES = 2049
#: Gauss-Legendre nodes of U = ∫ u(μ) 2μ dμ, on each side of the critical angle.
U_NODES = 64


def kubelka_munk(S: NDArray, K: NDArray) -> tuple[NDArray, NDArray]:
    """(R, T) of a slab of scattering and absorption optical depths S, K (two-flux, stable for any depth).

    With γ = sqrt(K² + 2KS): R = S A / ((S + K) A + B), T = e^{-γ} / ((S + K) A + B),
    A = (1 - e^{-2γ}) / 2γ, B = (1 + e^{-2γ}) / 2 (the hyperbolic solution times e^{-γ}).
    """
    S, K = np.minimum(S, 1e12), np.minimum(K, 1e12)
    g = np.sqrt(K * K + 2.0 * K * S)
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.where(g > 1e-12, -np.expm1(-2.0 * g) / (2.0 * g), 1.0 - g)
    b = 0.5 * (1.0 + np.exp(-2.0 * g))
    den = (S + K) * a + b
    return S * a / den, np.exp(-g) / den


@njit(inline="always", **JIT)
def _lerp(table, j, t, c):
    return table[j, c] + t * (table[j + 1, c] - table[j, c])


@njit(parallel=True, **JIT)
def _inside_rows(wi, wo, top, a_ss, a_ms, a_top, eta, rho_a, depth, refl, beta, norm_ms, diffuse, t_over_eta, out):
    """out[r] = top[r] + T(θi) T(θo) / η² (f_ss + f_ms + f_base) at the pairs refracted (module docstring).

    ``wi``, ``wo``: the outside directions, refracted here as :meth:`Layered.refracted`
    does (sin θ' = sin θ / η, the same azimuth).  ``refl`` (N, C) is tabulated over cos θ
    uniform on [0, 1] in the binder; ``beta``, ``norm_ms``, ``diffuse`` (N', C) and
    ``t_over_eta`` (N',) = T_top / η over the outside cosine, uniform on [0, 1]; ``norm_ms``
    and ``diffuse`` carry that factor already."""
    nodes = refl.shape[0] - 1
    nodes_t = beta.shape[0] - 1
    channels = out.shape[1]
    a_ss2, a_ms2, blur = a_ss * a_ss, a_ms * a_ms, 0.5 * a_top * a_top
    inv_eta = 1.0 / eta
    spread = 1.0 - inv_eta * inv_eta
    for r in prange(wi.shape[0]):
        for c in range(channels):
            out[r, c] = top[r, 0]
        ci, co = wi[r, 2], wo[r, 2]
        if ci <= 0.0 or co <= 0.0:
            continue
        ix, iy, ox, oy = wi[r, 0] * inv_eta, wi[r, 1] * inv_eta, wo[r, 0] * inv_eta, wo[r, 1] * inv_eta
        iz = math.sqrt(ci * ci + spread * (wi[r, 0] * wi[r, 0] + wi[r, 1] * wi[r, 1]))
        oz = math.sqrt(co * co + spread * (wo[r, 0] * wo[r, 0] + wo[r, 1] * wo[r, 1]))
        xh, xi, xo = 0.0, min(ci, 1.0) * nodes_t, min(co, 1.0) * nodes_t
        ji, jo = min(int(xi), nodes_t - 1), min(int(xo), nodes_t - 1)
        ti, to = xi - ji, xo - jo
        weight = (t_over_eta[ji] + ti * (t_over_eta[ji + 1] - t_over_eta[ji])) * (
            t_over_eta[jo] + to * (t_over_eta[jo + 1] - t_over_eta[jo]))
        hx, hy, hz = ix + ox, iy + oy, iz + oz
        inv = 1.0 / math.sqrt(hx * hx + hy * hy + hz * hz)
        hx, hy, hz = hx * inv, hy * inv, hz * inv
        ch = min(0.5 * ((ix * hx + iy * hy + iz * hz) + (ox * hx + oy * hy + oz * hz)), 1.0)
        k_i = abs(ci * inv_eta - iz)
        k_o = abs(co * inv_eta - oz)
        widen = blur * (k_i * k_i + k_o * k_o)
        w_ss, w_ms = math.sqrt(a_ss2 + widen), math.sqrt(a_ms2 + widen)
        p_ss = distribution_d(BECKMANN, hx, hy, hz, w_ss, w_ss) * hz
        p_ms = distribution_d(BECKMANN, hx, hy, hz, w_ms, w_ms) * hz
        lobe = 0.25 / (iz * oz)
        xh = ch * nodes
        jh = min(int(xh), nodes - 1)
        th = xh - jh
        for c in range(channels):
            b = depth * (_lerp(beta, ji, ti, c) + _lerp(beta, jo, to, c))
            att = depth * (-math.expm1(-b) / b) if b > 1e-12 else depth
            f_ss = weight * rho_a * p_ss * _lerp(refl, jh, th, c) * lobe * att
            f_ms = p_ms * _lerp(norm_ms, ji, ti, c) * _lerp(norm_ms, jo, to, c) * lobe
            f_base = _lerp(diffuse, ji, ti, c) * _lerp(diffuse, jo, to, c)
            out[r, c] += f_ss + f_ms + f_base


class Pearlescent(BRDF):
    """Pearlescent paint: coated platelets in a clear binder over a diffuse base (fast model).

    Parameters
    ----------
    layer : Layer, optional
        The layer's parameters (:class:`.params.Layer`); or give them as keywords.
    **params
        Keywords of :class:`.params.Layer` (``density``, ``coating_thickness_nm``,
        ``normal_deviation``, ``roughness``, ``substrate_*``, ``albedo``, ``binder_*``,
        ``thickness_um``, ``top_roughness``, ``wavelengths_nm``).

    Notes
    -----
    Channels are the wavelengths ``wavelengths_nm`` (RGB primaries by default), each exact
    at its wavelength.  Reciprocal by construction.  Energy conservation is not claimed:
    the two-flux bookkeeping returns exactly what enters, but the lobes leave through the
    top's transmittance at their own directions, not at the mirror one they are booked
    at, and near grazing that transmittance changes across a lobe.  Measured (white base,
    clear binder and platelets, ``tests/sim/test_sim_pearlescent.py``): the seed pigment's
    albedo lies in [0.965, 1.010] from 0° to 89.9999°; over density 0.005-0.5, normal
    deviation 1e-3-0.3, top roughness 1e-4-0.3, binder index 1.2-2.5 and θi up to 89.9°
    the largest albedo is 1.047 (density 0.5, deviation 0.3, η = 1.2, at 89.9°), and a
    rough top at grazing loses up to 42 % (the lobe's half past the critical angle).
    """

    is_isotropic = True
    is_reciprocal = True
    conserves_energy = False

    def __init__(self, layer: Layer | None = None, **params: object) -> None:
        self.layer = layer if layer is not None else Layer(**params)
        lay = self.layer
        self.channels = lay.channels
        self.wavelengths_nm = lay.wavelengths_nm
        self.coat = Layered(Lambertian(1.0), lay.binder_index, lay.top_roughness)
        self.alpha_ss = lay.facet_alpha
        self.alpha_ms = MS_WIDTH * lay.facet_alpha
        self._build_tables()

    def __repr__(self) -> str:
        lay = self.layer
        return (f"Pearlescent(density={lay.density:g}, coating={lay.coating!r}, coating_thickness_nm={lay.coating_thickness_nm:g}, "
                f"normal_deviation={lay.normal_deviation:g}, roughness={lay.roughness:g}, "
                f"substrate_thickness_nm={lay.substrate_thickness_nm:g}±{lay.substrate_deviation_nm:g}, "
                f"albedo={lay.albedo.tolist()}, channels={self.channels})")

    def top_reflectance_inside(self, mu: NDArray, cos_out: NDArray | None = None) -> NDArray[np.float64]:
        """F(μ): what the top reflects of light arriving from below at cos θ' = μ (M,):
        1 past the critical angle, else 1 - T_top of the matching outside direction, whose
        cosine ``cos_out`` may be given (exact where μ crowds at the critical angle; at the
        critical angle itself, the limit: T_top just above the horizon)."""
        eta = self.layer.binder_index
        mu_c = math.sqrt(max(1.0 - 1.0 / (eta * eta), 0.0))
        out = np.ones_like(mu)
        ok = mu >= mu_c
        if cos_out is None:
            cos_out = eta * np.sqrt(np.maximum(mu * mu - mu_c * mu_c, 0.0))
        c = np.clip(cos_out[ok], 1e-9, 1.0)
        w = np.stack([np.sqrt(1.0 - c * c), np.zeros(c.size), c], axis=-1)
        out[ok] = 1.0 - self.coat.refracted(w)[1]
        return out

    def slab(self, mu: NDArray, cos_out: NDArray | None = None) -> dict[str, NDArray]:
        """The two-flux quantities at inside cosines ``mu`` (M,) (outside cosines ``cos_out``
        if known): rates s, k (1/µm, (M, C)), R_L, T_L, the top's F (M, 1), u and g
        (module docstring)."""
        lay, tab = self.layer, self.layer.tables
        nodes = tab["mu"]
        r = np.stack([np.interp(mu, nodes, tab["R"][:, c]) for c in range(self.channels)], -1)
        t = np.stack([np.interp(mu, nodes, tab["T"][:, c]) for c in range(self.channels)], -1)
        c_hat = (mean_projection(mu, lay.normal_deviation) / np.maximum(mu, 1e-12))[:, None]
        h = lay.thickness_um
        rho_a = lay.density / (lay.platelet_nm * 1e-3)
        s = rho_a * c_hat * r
        k = rho_a * c_hat * np.maximum(1.0 - r - t, 0.0) + lay.binder_absorption / h / np.maximum(mu, 1e-12)[:, None]
        r_l, t_l = kubelka_munk(s * h, k * h)
        f = self.top_reflectance_inside(mu, cos_out)[:, None]
        loop = np.maximum(1.0 - f * r_l, 1e-300)
        return {"s": s, "k": k, "R_L": r_l, "T_L": t_l, "F": f, "u": r_l + t_l * t_l * f / loop, "g": t_l / loop,
                "loop": loop}

    def _build_tables(self) -> None:
        lay, tab = self.layer, self.layer.tables
        eta = lay.binder_index
        mu_c = math.sqrt(max(1.0 - 1.0 / (eta * eta), 0.0))
        # Over the outside cosines, uniform: the light refracted from outside has μ in
        # [μc, 1], and grazing light crowds at μc (85°-90° outside is μc + [0, 3e-4] for
        # η = 1.5), where F falls from 1; below μc F is 1, trapped light that no node blends in.
        cos_out = np.linspace(0.0, 1.0, OUT_NODES)
        mu = np.sqrt(1.0 - (1.0 - cos_out * cos_out) / (eta * eta))
        sl = self.slab(mu, cos_out)
        h = lay.thickness_um
        beta = sl["s"] + sl["k"]
        with np.errstate(invalid="ignore", divide="ignore"):
            a_ss = np.where(beta * h > 1e-12, sl["s"] * (-np.expm1(-2.0 * beta * h)) / (2.0 * beta), sl["s"] * h)
        r_ms = np.maximum(sl["R_L"] / sl["loop"] - np.nan_to_num(a_ss), 0.0)
        c_ms = (mean_projection(mu, self.alpha_ms) / np.maximum(mu, 1e-12))[:, None]
        # U = ∫ u(μ) 2μ dμ, split at the critical angle where F jumps to 1.
        x, w = np.polynomial.legendre.leggauss(U_NODES)
        total = np.zeros(self.channels)
        for lo, hi in ((0.0, mu_c), (mu_c, 1.0)):
            if hi > lo:
                m = 0.5 * (hi - lo) * x + 0.5 * (hi + lo)
                total += np.sum(self.slab(m)["u"] * (2.0 * m * 0.5 * (hi - lo) * w)[:, None], axis=0)
        self.U = total
        a = lay.albedo
        self._rho_a = lay.density / (lay.platelet_nm * 1e-3)
        self._refl = np.ascontiguousarray(tab["R"])
        self._beta = np.ascontiguousarray(np.minimum(np.nan_to_num(beta, posinf=1e12), 1e12))
        # T_top / η at each node, folded into the tables: the kernel then multiplies
        # T(θi) T(θo) / η² in with the lookups it makes anyway.  The node at the horizon
        # holds the limit from above (a rough top lets some grazing light in: 1 - E > 0).
        c = np.maximum(cos_out, 1e-9)
        w = np.stack([np.sqrt(1.0 - c * c), np.zeros(c.size), c], axis=-1)
        t_over_eta = self.coat.refracted(w)[1] / eta
        self._t_over_eta = np.ascontiguousarray(t_over_eta)
        self._norm_ms = np.ascontiguousarray(np.sqrt(r_ms / c_ms) * t_over_eta[:, None])
        self._diffuse = np.ascontiguousarray(sl["g"] * np.sqrt(a / (math.pi * np.maximum(1.0 - a * self.U, 1e-12)))
                                             * t_over_eta[:, None])

    def _eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        step = min(wi.shape[0], CHUNK_ROWS)
        top = np.empty((step, 1))
        lay = self.layer
        for rows in row_chunks(wi.shape[0]):
            a, b, f = wi[rows], wo[rows], top[: rows.stop - rows.start]
            self.coat.coat._eval_rows(a, b, f)
            _inside_rows(a, b, f, self.alpha_ss, self.alpha_ms, lay.top_roughness, lay.binder_index, self._rho_a,
                         lay.thickness_um, self._refl, self._beta, self._norm_ms, self._diffuse, self._t_over_eta,
                         out[rows])

__all__ = ["Pearlescent", "kubelka_munk"]
