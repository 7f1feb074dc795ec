"""Monte Carlo ground truth of the pearlescent layer: a random walk through the platelet medium.

Light is followed through the binder of :class:`.params.Layer` as a participating medium
of oriented platelets (A. Guillén et al., "A General Framework for Pearlescent Materials",
ACM TOG 39(6), 2020, Sec. 4: the platelets as an anisotropic medium whose extinction is
their projected area), with every interreflection:

1. Entry: a normal h of the GGX top interface is drawn from the visible normals of ωi
   (E. Heitz, "Sampling the GGX Distribution of Visible Normals", JCGT 7(4), 2018); the ray
   refracts through h carrying 1 - F(ωi·h).  The top's own reflection of ωi is not traced:
   it is the interface's microfacet BRDF, added in closed form (it never meets the medium).
2. Free paths: delta tracking (E. Woodcock et al., ANL-7050, 1965) with the majorant
   σ̄ = ρA (the largest projected area per volume, |d·m| <= 1): at each tentative event a
   platelet normal m is drawn from Beckmann(``normal_deviation``) and the collision is real
   with probability |d·m|, which samples both the anisotropic extinction ρA E_m[|d·m|] and
   the struck platelet's orientation exactly.  The binder absorbs e^{-σ_a s} per channel.
3. A real event: the facet normal m' is m tilted by a Beckmann(``roughness``) draw about
   it; the platelet reflects about m' with R(|d·m'|) or transmits straight on with
   T(|d·m'|) (:mod:`.stack`, the same tables as the fast model).  The choice is analog in
   the ray's hero channel (ray r serves channel r mod C) and the other channels are
   weighted by the balance heuristic over the C heroes (A. Wilkie et al., "Hero Wavelength
   Spectral Sampling", EGSR 2014): w_c = Π f_c / ((1/C) Σ_k Π p_k), f the channel's R or T
   at each event, p_k the probability hero k would have chosen it.  For clear platelets
   (R + T = 1) every weight is at most C, so no channel's noise runs away.
4. The base (depth H) reflects diffusely with the albedo; the top, reached from below,
   reflects (Fresnel at a visible normal of the rough interface, total reflection past the
   critical angle) or lets the ray out, where its direction and weight are recorded.

Each ray draws from its own SplitMix64 stream (G. Steele et al., "Fast Splittable
Pseudorandom Number Generators", OOPSLA 2014) keyed by (seed, ray), so a beam is the same
for every thread count and the same ray numbers serve every incidence (smooth in ωi).
f_r is estimated from the exits with :func:`sim.microsurface.kernel_estimate` (a von
Mises-Fisher kernel), as :class:`sim.brdf.microsurface.Microsurface` does, with its
standard error (:meth:`PearlescentMC.noise`, from the sum of squared terms;
:class:`sim.brdf.beams.BeamSample`, shared with the microsurface); with
``incidence_nodes`` every query is answered from one beam per θi node
(:class:`sim.brdf.beam_grid.BeamGrid`).  The
estimate conserves energy exactly for one channel and in expectation for several (the
kernel integrates to 1; ``conserves_energy`` says which); it is reciprocal only within its
noise, so ``is_reciprocal`` is False.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from sim.brdf.beams import BeamSample, checked_count
from sim.brdf.distributions import ggx_visible_normal
from sim.brdf.lambertian import Lambertian
from sim.brdf.layered import Layered
from sim.brdf.pearlescent.params import Layer
from sim.fresnel import dielectric_scalar
from sim.numerics import JIT, njit, prange

#: Events (null collisions included) a ray may take before it counts as lost.
MAX_EVENTS = 1 << 16
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_INV_2_53 = 1.0 / 9007199254740992.0


@njit(inline="always", **JIT)
def _mix(z):
    """SplitMix64's finalizer: a bijective scramble of a 64-bit integer."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(inline="always", **JIT)
def _uniform(state):
    """(next state, a uniform in [0, 1)): SplitMix64."""
    state = state + _GOLDEN
    return state, float(_mix(state) >> np.uint64(11)) * _INV_2_53


@njit(inline="always", **JIT)
def _beckmann_about(mx, my, mz, alpha, u1, u2):
    """A normal with Beckmann(α) slopes about the unit vector m (the pdf D cos θ of its tilt)."""
    if alpha <= 0.0:
        return mx, my, mz
    tan = alpha * math.sqrt(-math.log(1.0 - u1))
    c = 1.0 / math.sqrt(1.0 + tan * tan)
    s, phi = tan * c, 2.0 * math.pi * u2
    lx, ly = s * math.cos(phi), s * math.sin(phi)
    if abs(mz) < 0.999:  # frame (t1, t2, m) with t1 ⟂ z
        inv = 1.0 / math.sqrt(mx * mx + my * my)
        t1x, t1y, t1z = -my * inv, mx * inv, 0.0
    else:
        inv = 1.0 / math.sqrt(mx * mx + mz * mz)
        t1x, t1y, t1z = mz * inv, 0.0, -mx * inv
    t2x, t2y, t2z = my * t1z - mz * t1y, mz * t1x - mx * t1z, mx * t1y - my * t1x
    return lx * t1x + ly * t2x + c * mx, lx * t1y + ly * t2y + c * my, lx * t1z + ly * t2z + c * mz


@njit(parallel=True, **JIT)
def trace_layer(wi, seed, eta, alpha_top, rho_a, depth_um, sigma_a, albedo, alpha_dev, alpha_rough, refl, trans,
                out_dirs, out_weights):
    """Trace ``out_dirs.shape[0]`` rays from the incidence ``wi`` (3,) through the layer.

    Writes each ray's exit direction (M, 3) and weight per channel (M, C), 0 for rays
    absorbed or lost; returns the number of lost rays (past :data:`MAX_EVENTS`, or leaving
    a rough interface on the wrong side).  ``refl``, ``trans``: the platelet tables (N, C)
    over cos θ uniform on [0, 1]; ``sigma_a`` per µm; ``rho_a`` per µm.
    """
    rays, channels = out_dirs.shape[0], out_weights.shape[1]
    nodes = refl.shape[0] - 1
    lost = np.zeros(rays, dtype=np.int64)
    absorbing = False
    for c in range(channels):
        absorbing = absorbing or sigma_a[c] > 0.0
    for r in prange(rays):
        # A scrambled start per (seed, ray): the rays' streams are far apart on SplitMix's
        # Weyl sequence (consecutive starts would make ray r + 1 replay ray r shifted by one).
        state = _mix(_mix(np.uint64(seed) + _GOLDEN) ^ (np.uint64(r) * np.uint64(0xD1B54A32D192ED03)))
        w = np.empty(channels)
        prob = np.ones(channels)
        hero = r % channels
        out_dirs[r, 0], out_dirs[r, 1], out_dirs[r, 2] = 0.0, 0.0, 1.0
        state, u1 = _uniform(state)
        state, u2 = _uniform(state)
        hx, hy, hz = ggx_visible_normal(wi[0], wi[1], wi[2], alpha_top, alpha_top, u1, u2)
        c = wi[0] * hx + wi[1] * hy + wi[2] * hz
        rs, rp = dielectric_scalar(c, eta)
        cos_t = math.sqrt(max(0.0, 1.0 - (1.0 - c * c) / (eta * eta)))
        k = c / eta - cos_t
        dx, dy, dz = -wi[0] / eta + k * hx, -wi[1] / eta + k * hy, -wi[2] / eta + k * hz
        for ch in range(channels):
            w[ch] = 1.0 - 0.5 * (rs + rp)
        status = 0 if dz < 0.0 else -1  # 0: walking, 1: left through the top, 2: absorbed, -1: lost
        depth = 0.0
        events = 0
        while status == 0:
            events += 1
            if events > MAX_EVENTS:
                status = -1
                break
            if dz < 0.0:
                to_boundary = (depth_um - depth) / -dz
            elif dz > 0.0:
                to_boundary = depth / dz
            else:
                to_boundary = math.inf
            state, u = _uniform(state)
            free = -math.log(1.0 - u) / rho_a if rho_a > 0.0 else math.inf
            step = min(free, to_boundary)
            if absorbing:
                for ch in range(channels):
                    w[ch] *= math.exp(-sigma_a[ch] * step)
            if free < to_boundary:
                depth = min(max(depth - dz * step, 0.0), depth_um)
                state, u1 = _uniform(state)
                state, u2 = _uniform(state)
                mx, my, mz = _beckmann_about(0.0, 0.0, 1.0, alpha_dev, u1, u2)
                state, u = _uniform(state)
                if u >= abs(dx * mx + dy * my + dz * mz):
                    continue  # a null collision
                state, u1 = _uniform(state)
                state, u2 = _uniform(state)
                fx, fy, fz = _beckmann_about(mx, my, mz, alpha_rough, u1, u2)
                cos_f = dx * fx + dy * fy + dz * fz
                x = min(abs(cos_f), 1.0) * nodes
                j = min(int(x), nodes - 1)
                t = x - j
                rh = refl[j, hero] + t * (refl[j + 1, hero] - refl[j, hero])
                th = trans[j, hero] + t * (trans[j + 1, hero] - trans[j, hero])
                if rh + th <= 0.0:
                    status = 2  # the hero channel is absorbed: the other heroes carry this path
                    break
                state, u = _uniform(state)
                reflect = u * (rh + th) < rh
                table = refl if reflect else trans
                top_p = 0.0
                for ch in range(channels):
                    rc = refl[j, ch] + t * (refl[j + 1, ch] - refl[j, ch])
                    tc = trans[j, ch] + t * (trans[j + 1, ch] - trans[j, ch])
                    fc = table[j, ch] + t * (table[j + 1, ch] - table[j, ch])
                    w[ch] *= fc
                    prob[ch] *= fc / (rc + tc) if rc + tc > 0.0 else 0.0
                    top_p = max(top_p, prob[ch])
                if top_p < 1e-100:  # rescale both products (their ratio is the weight)
                    for ch in range(channels):
                        w[ch] /= top_p
                        prob[ch] /= top_p
                if reflect:
                    dx, dy, dz = dx - 2.0 * cos_f * fx, dy - 2.0 * cos_f * fy, dz - 2.0 * cos_f * fz
                continue
            if dz < 0.0:  # the base
                depth = depth_um
                alive = False
                for ch in range(channels):
                    w[ch] *= albedo[ch]
                    alive = alive or w[ch] > 0.0
                if not alive:
                    status = 2
                    break
                state, u1 = _uniform(state)
                state, u2 = _uniform(state)
                s, phi = math.sqrt(u1), 2.0 * math.pi * u2
                dx, dy, dz = s * math.cos(phi), s * math.sin(phi), math.sqrt(max(1.0 - u1, 0.0))
                if dz <= 0.0:
                    dz = 1e-300
                continue
            depth = 0.0  # the top, from below
            state, u1 = _uniform(state)
            state, u2 = _uniform(state)
            hx, hy, hz = ggx_visible_normal(dx, dy, dz, alpha_top, alpha_top, u1, u2)
            c = dx * hx + dy * hy + dz * hz
            rs, rp = dielectric_scalar(c, 1.0 / eta)
            state, u = _uniform(state)
            if u < 0.5 * (rs + rp):
                dx, dy, dz = dx - 2.0 * c * hx, dy - 2.0 * c * hy, dz - 2.0 * c * hz
                continue  # still going up (a steep facet): meets the top again at once
            cos_t = math.sqrt(max(0.0, 1.0 - eta * eta * (1.0 - c * c)))
            k = eta * c - cos_t
            ox, oy, oz = eta * dx - k * hx, eta * dy - k * hy, eta * dz - k * hz
            n = math.sqrt(ox * ox + oy * oy + oz * oz)
            if oz <= 0.0:
                status = -1
                break
            out_dirs[r, 0], out_dirs[r, 1], out_dirs[r, 2] = ox / n, oy / n, oz / n
            status = 1
        mean_p = 0.0
        for ch in range(channels):
            mean_p += prob[ch] / channels
        if status == -1:
            lost[r] = 1
        alive = status == 1 and mean_p > 0.0
        for ch in range(channels):
            out_weights[r, ch] = w[ch] / mean_p if alive else 0.0
    return lost.sum()


class PearlescentMC(BeamSample):
    """Monte Carlo ground truth of :class:`.fast.Pearlescent` (module docstring).

    Parameters
    ----------
    layer : Layer, optional
        The layer (or its keywords in ``params``).
    rays : int
        Rays per incidence, in [256, 2**24] (default 2**18).
    seed : int
        Seed of the walks (>= 0).
    kernel_deg : float
        Angular width (1/sqrt(κ)) of the estimate's kernel in degrees, in [0.1, 30].
    incidence_nodes : int, optional
        Answer every query from a grid of this many beams in θi
        (:class:`sim.brdf.beam_grid.BeamGrid`, 1° exit grid; the layer is isotropic), so a
        table costs this many beams, not one per node; the top's own reflection is added
        exactly, not interpolated.  Default None: one beam per distinct wi.

    Notes
    -----
    ``eval`` is f_top (the top interface's reflection, closed form) plus the kernel
    estimate of everything that entered; :meth:`noise` its standard error.  Incidences
    are traced once each and cached (:data:`sim.brdf.beams.CACHED_BEAMS`);
    :meth:`traced` is the walk's part alone.
    """

    is_isotropic = True

    def __init__(self, layer: Layer | None = None, rays: int = 1 << 18, seed: int = 0, kernel_deg: float = 2.0,
                 incidence_nodes: int | None = None, **params: object) -> None:
        self.seed = checked_count("seed", seed, 0)
        self._init_beams(rays, kernel_deg, incidence_nodes)
        self.layer = layer if layer is not None else Layer(**params)
        self.channels = self.layer.channels
        self.wavelengths_nm = self.layer.wavelengths_nm
        # One channel: every weight is a product of R + T, albedos and absorptions, at most 1,
        # and the kernel's mass is what left.  Several: the balance weights reach up to C,
        # so a beam's albedo exceeds 1 by its noise (it conserves energy in expectation).
        self.conserves_energy = self.channels == 1
        self.coat = Layered(Lambertian(1.0), self.layer.binder_index, self.layer.top_roughness)

    def __repr__(self) -> str:
        nodes = "" if self.grid is None else f", incidence_nodes={self.grid.beams}"
        return (f"PearlescentMC(rays={self.rays}, seed={self.seed}, kernel_deg={self.kernel_deg:g}{nodes}, "
                f"layer={self.layer!r})")

    def _trace(self, wi: NDArray) -> tuple[NDArray, NDArray, int]:
        """The walk's beam from ``wi`` (module docstring)."""
        lay = self.layer
        dirs, weights = np.empty((self.rays, 3)), np.empty((self.rays, self.channels))
        lost = int(trace_layer(wi, self.seed, lay.binder_index, lay.top_roughness,
                               lay.density / (lay.platelet_nm * 1e-3), lay.thickness_um,
                               lay.binder_absorption / lay.thickness_um, lay.albedo, lay.normal_deviation,
                               lay.roughness, lay.tables["R"], lay.tables["T"], dirs, weights))
        return dirs, weights, lost

    def _eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        """The top's own reflection (closed form) plus the traced rest."""
        top = np.empty((wi.shape[0], 1))
        self.coat.coat._eval_rows(wi, wo, top)
        self._traced_rows(wi, wo, out)
        out += top


__all__ = ["PearlescentMC", "trace_layer", "MAX_EVENTS"]
