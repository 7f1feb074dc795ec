"""Reflectance and transmittance of a coated platelet: a coherent multilayer, spectral.

A pearlescent pigment flake (G. Pfaff and P. Reynders, "Angle-Dependent Optical Effects
Deriving from Submicron Structures of Films and Pigments", Chem. Rev. 99, 1999, Sec. IV) is
a substrate slab (mica) coated on both faces with a high-index film (TiO2, Fe2O3) and
embedded in a binder: the five media binder / coating / substrate / coating / binder.
A. Guillén, J. Marco, D. Gutierrez, W. Jakob and A. Jarabo, "A General Framework for
Pearlescent Materials", ACM TOG 39(6), 2020, Sec. 4, take the flake's reflectance and
transmittance from this thin-film stack, coherent in the layers, and average them over the
distribution of the substrate's thickness, whose spread (hundreds of nm, against a fringe
period of ~λ / 2n) makes the substrate effectively incoherent while the thin coatings keep
their interference colours.

The stack is summed by Airy's recursion (Born & Wolf, *Principles of Optics*, 7th ed.,
Sec. 1.6.4, applied layer by layer from the exit medium up): with r, t the amplitude
coefficients of everything below layer j and r_a the interface above it,

    r' = (r_a + r φ²) / (1 + r_a r φ²),   t' = (1 + r_a) t φ / (1 + r_a r φ²),
    φ = exp(i k0 d_j q_j),  q_j = n_j cos θj = sqrt(ε_j - sin²θ0),

using the interface coefficients of :func:`sim.brdf.thin_film._amplitudes` (s: the electric
field, p: the magnetic field, for which t = 1 + r), whose complex roots keep every
evanescent or absorbed wave decaying (|φ| <= 1), so the recursion is stable for any
thickness.  Power: R = |r|², T = Re(y_exit) / Re(y_0) |t|² with y = q (s) or q/ε (p)
(Born & Wolf Eqs. 1.5.22-23); unpolarized light averages s and p.  One layer over a
half-space reproduces :func:`sim.brdf.thin_film.film_reflectance`.

The substrate's thickness is normal, N(d̄, σ²).  Where the wave propagates in a clear
substrate (real q_s), R and T are periodic in its thickness with the fringe period
Λ = λ / (2 q_s), so the average over N(d̄, σ²) is the average over one period against the
wrapped normal density, w(δ) ∝ 1 + 2 Σ_n exp(-2π² n² σ² / Λ²) cos(2π n δ / Λ), which the
trapezoid rule on :data:`THICKNESS_NODES` equally spaced nodes integrates to exponential
accuracy for every σ away from grazing incidence (σ >> Λ is the incoherent limit, the uniform average over a period).
Gauss-Hermite quadrature does not converge here: with 96 nodes it was still off by 0.05
for the seed's mica (σ = 179.3 nm, about one fringe).  Where q_s is not real (an absorbing
substrate, or total reflection into a substrate of lower index than the binder) R and T
decay with the thickness instead, and Gauss-Hermite nodes (clipped at 0 nm) average them.

TiO2 is rutile's ordinary index, J. R. DeVore, "Refractive Indices of Rutile and
Sphalerite", JOSA 41(6), 416 (1951): n² = 5.913 + 0.2441 / (λ² - 0.0803), λ in µm
(2.55 at 700 nm, 2.65 at 546.1 nm, 2.85 at 435.8 nm; fitted over 430-1530 nm).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.brdf.thin_film import _amplitudes

#: Nodes of the substrate thickness average (per fringe period, or Gauss-Hermite): the
#: average is within 1e-5 of its converged value for cos θ >= 0.3 and 3e-3 at cos θ = 0.05
#: (near grazing the interfaces reflect almost everything and the fringes sharpen).
THICKNESS_NODES = 64


def tio2_index(wavelengths_nm: ArrayLike) -> NDArray[np.float64]:
    """Rutile TiO2 ordinary index at ``wavelengths_nm`` (DeVore 1951, module docstring), ``(...) -> (...)``."""
    lam2 = (np.asarray(wavelengths_nm, dtype=np.float64) * 1e-3) ** 2
    return np.sqrt(5.913 + 0.2441 / np.maximum(lam2 - 0.0803, 1e-3))


def stack_rt(cos0: ArrayLike, indices: Sequence[ArrayLike], thicknesses_nm: Sequence[ArrayLike],
             wavelengths_nm: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Unpolarized (R, T) of a coherent multilayer, ``(...) -> (..., C)``.

    Parameters
    ----------
    cos0 : array_like, shape (...)
        Cosine of the incidence angle in the first medium, clipped to [0, 1].
    indices : sequence of array_like, each scalar or shape (C,), complex
        Indices n + ik of the L + 2 media: incidence medium (real), L layers, exit medium
        (real).  k >= 0 absorbs.
    thicknesses_nm : sequence of array_like
        The L layers' thicknesses in nm (>= 0), each broadcastable to ``(..., C)``.
    wavelengths_nm : array_like, shape (C,)
        Vacuum wavelengths in nm.

    Returns
    -------
    R, T : ndarray, shape ``broadcast(cos0[..., None], (C,), thicknesses)``
        In [0, 1], R + T <= 1 (= 1 without absorption).  Grazing incidence (cos0 = 0)
        reflects everything.
    """
    if len(indices) != len(thicknesses_nm) + 2:
        raise ValueError(f"a stack of {len(thicknesses_nm)} layers needs {len(thicknesses_nm) + 2} indices; got {len(indices)}")
    c0 = np.clip(np.asarray(cos0, dtype=np.float64), 0.0, 1.0)[..., None]
    k0 = 2.0 * np.pi / np.asarray(wavelengths_nm, dtype=np.float64)
    eps = [np.asarray(n, dtype=np.complex128) ** 2 for n in indices]
    # q_j² = (ε_j - ε_0) + ε_0 cos²θ0: no sin²θ0 = 1 - cos²θ0 that rounds near grazing.
    q = [np.sqrt((e - eps[0]) + eps[0] * c0 * c0 + 0j) for e in eps]
    coefficients = []
    for pol in (0, 1):
        r = _amplitudes(eps[-2], q[-2], eps[-1], q[-1])[pol]
        t = 1.0 + r
        for j in range(len(indices) - 2, 0, -1):
            r_a = _amplitudes(eps[j - 1], q[j - 1], eps[j], q[j])[pol]
            phase = np.exp(1j * k0 * np.asarray(thicknesses_nm[j - 1], dtype=np.float64) * q[j])
            with np.errstate(invalid="ignore", divide="ignore"):
                den = 1.0 + r_a * r * phase * phase
                r, t = (r_a + r * phase * phase) / den, (1.0 + r_a) * t * phase / den
        coefficients.append((r, t))
    shape = np.broadcast_shapes(*(np.shape(x) for pair in coefficients for x in pair))
    grazing = np.broadcast_to(c0 <= 0.0, shape)
    reflectance, transmittance = np.zeros(shape), np.zeros(shape)
    for pol, (r, t) in enumerate(coefficients):
        y0 = q[0] if pol == 0 else q[0] / eps[0]
        y1 = q[-1] if pol == 0 else q[-1] / eps[-1]
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.real(y1) / np.real(y0)
            r_pow = np.broadcast_to(np.abs(r) ** 2, shape)
            t_pow = np.broadcast_to(ratio * np.abs(t) ** 2, shape)
        bad = grazing | ~np.isfinite(r_pow) | ~np.isfinite(t_pow)
        reflectance += 0.5 * np.where(bad, 1.0, r_pow)
        transmittance += 0.5 * np.where(bad, 0.0, t_pow)
    reflectance = np.clip(reflectance, 0.0, 1.0)
    return reflectance, np.clip(np.minimum(transmittance, 1.0 - reflectance), 0.0, 1.0)


def thickness_nodes(mean_nm: float, deviation_nm: float, nodes: int = THICKNESS_NODES) -> tuple[NDArray, NDArray]:
    """Gauss-Hermite nodes (thicknesses in nm, clipped at 0) and weights (summing to 1) of N(mean, deviation²)."""
    if deviation_nm <= 0.0:
        return np.array([max(mean_nm, 0.0)]), np.ones(1)
    x, w = np.polynomial.hermite_e.hermegauss(nodes)
    return np.maximum(mean_nm + deviation_nm * x, 0.0), w / w.sum()


def platelet_rt(cos_b: ArrayLike, wavelengths_nm: ArrayLike, binder_index: float, coating_index: ArrayLike,
                coating_nm: float, substrate_index: ArrayLike, substrate_nm: float, substrate_deviation_nm: float,
                nodes: int = THICKNESS_NODES) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(R, T) of a coated platelet in its binder, ``(...) -> (..., C)``, averaged over the substrate thickness.

    Parameters
    ----------
    cos_b : array_like, shape (...)
        Cosine of the incidence angle on the platelet, in the binder.
    wavelengths_nm : array_like, shape (C,)
    binder_index : float
        Real index of the binder on both sides of the platelet.
    coating_index, substrate_index : array_like, scalar or shape (C,), complex
        Indices n + ik of the coating (both faces) and of the substrate.
    coating_nm : float
        Thickness of each coating film in nm (0: a bare substrate platelet).
    substrate_nm, substrate_deviation_nm : float
        Mean and standard deviation of the substrate thickness in nm.
    nodes : int
        Gauss-Hermite nodes of the average.
    """
    c = np.asarray(cos_b, dtype=np.float64)[..., None]  # (..., 1) -> stack result (..., K, C)
    waves = np.asarray(wavelengths_nm, dtype=np.float64)
    media = [binder_index, coating_index, substrate_index, coating_index, binder_index]
    eps_b, eps_s = complex(binder_index) ** 2, np.asarray(substrate_index, dtype=np.complex128) ** 2
    c_clip = np.clip(c, 0.0, 1.0)
    q_s = np.sqrt((eps_s - eps_b) + eps_b * c_clip[..., None] ** 2 + 0j)  # (..., 1, C)
    periodic = (np.abs(q_s.imag) <= 1e-12 * np.abs(q_s)) & (q_s.real > 0.0)
    if substrate_deviation_nm <= 0.0:
        r, t = stack_rt(c, media, [coating_nm, np.full((1, 1), substrate_nm), coating_nm], waves)
        return r[..., 0, :], t[..., 0, :]
    x = (np.arange(nodes) + 0.5) / nodes - 0.5  # offsets in periods, (K,)
    period = waves / (2.0 * np.where(periodic, q_s.real, 1.0))  # (..., 1, C)
    harmonics = np.arange(1, nodes // 2 + 1)
    damping = np.exp(-2.0 * np.pi**2 * harmonics**2 * (substrate_deviation_nm / period[..., None]) ** 2)
    w = 1.0 + 2.0 * np.sum(damping * np.cos(2.0 * np.pi * harmonics * x[:, None, None]), axis=-1)  # (..., K, C)
    w = np.maximum(w, 0.0)
    w /= w.sum(axis=-2, keepdims=True)
    d = substrate_nm + period * x[:, None]
    r, t = stack_rt(c, media, [coating_nm, d, coating_nm], waves)
    reflectance, transmittance = np.sum(r * w, axis=-2), np.sum(t * w, axis=-2)
    if not np.all(periodic):
        d_gh, w_gh = thickness_nodes(substrate_nm, substrate_deviation_nm, nodes)
        r, t = stack_rt(c, media, [coating_nm, d_gh[:, None], coating_nm], waves)
        decaying = ~periodic[..., 0, :]
        reflectance = np.where(decaying, np.einsum("...kc,k->...c", r, w_gh), reflectance)
        transmittance = np.where(decaying, np.einsum("...kc,k->...c", t, w_gh), transmittance)
    return reflectance, transmittance


__all__ = ["stack_rt", "platelet_rt", "thickness_nodes", "tio2_index", "THICKNESS_NODES"]
