"""A coat conserves energy for every index and roughness (issue 15 sec. 2), and cosine
lobes are continuous in their exponent at 0.

The furnace is integrated independently of the model's own table: the coat's reflection
by sim.albedo (half-vector quadrature, exact for a single microfacet lobe), and the light
the base returns by Gauss-Legendre over the outgoing polar angle with the critical angle
as a breakpoint (where T jumps to 0 for a coat thinner than the outside).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.polynomial.legendre import leggauss

from sim.albedo import albedo
from sim.brdf import BlinnPhong, Distribution, Lafortune, Lambertian, Layered, Microfacet, Phong
from sim.brdf.coat_albedo import interface_albedo
from sim.fresnel import Fresnel


def _up(theta_deg: float, phi: float = 0.0) -> np.ndarray:
    t = math.radians(theta_deg)
    return np.array([math.sin(t) * math.cos(phi), math.sin(t) * math.sin(phi), math.cos(t)])


def _panels(breaks, n=200):
    x, w = leggauss(n)
    ts, ws = [], []
    for lo, hi in zip(breaks[:-1], breaks[1:]):
        ts.append(lo + (hi - lo) * (x + 1) / 2)
        ws.append(w * (hi - lo) / 2)
    return np.concatenate(ts), np.concatenate(ws)


def furnace(model: Layered, theta_deg: float, n_phi: int = 1) -> float:
    """Albedo of a coat over a white Lambertian base at incidence ``theta_deg``."""
    wi = _up(theta_deg)
    coat = albedo(model.coat, wi[None], rtol=1e-8)[0, 0]
    crit = math.asin(model.eta) if model.eta < 1 else math.pi / 2
    t, wt = _panels([0.0, crit, math.pi / 2] if crit < math.pi / 2 else [0.0, math.pi / 2])
    phis = np.linspace(0, 2 * math.pi, n_phi, endpoint=False) + (0.3 if n_phi > 1 else 0.0)
    total = 0.0
    for p in phis:
        wo = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1)
        base = model.eval(np.broadcast_to(wi, wo.shape), wo)[:, 0] - model.coat.eval(np.broadcast_to(wi, wo.shape), wo)[:, 0]
        total += np.sum(base * np.cos(t) * np.sin(t) * wt) * 2 * math.pi / len(phis)
    return coat + total


@pytest.mark.parametrize("eta,alpha,theta,was", [(0.5, 0.2, 25.0, 1.121), (0.6, 0.3, 30.0, 1.098),
                                                  (0.95, 0.1, 70.0, 1.102)])
def test_the_coats_that_returned_more_than_came_in(eta, alpha, theta, was):
    """The cases an independent check found (albedo `was` with the smooth 1 - F); the first
    one's base is an F = 1 GGX of α = 0.01, integrated by sim.albedo as a whole."""
    if eta == 0.5:
        model = Layered(Microfacet(Distribution("ggx", 0.01, 0.01), Fresnel.none()), eta, alpha)
        got = albedo(model, _up(theta)[None], rtol=1e-6)[0, 0]
    else:
        got = furnace(Layered(Lambertian(1.0), eta, alpha), theta)
    assert got <= 1.0 + 1e-6 < was


@settings(max_examples=25, deadline=None)
@given(eta=st.one_of(st.floats(0.2, 0.999), st.floats(1.001, 6.0)), alpha=st.floats(1e-4, 2.0),
       theta=st.sampled_from([0.0, 20.0, 40.0, 55.0, 70.0, 85.0]))
def test_furnace_holds_for_every_index_and_roughness(eta, alpha, theta):
    assert furnace(Layered(Lambertian(1.0), eta, alpha), theta) <= 1.0 + 1e-5


@pytest.mark.parametrize("eta", [0.7, 1.5])
def test_furnace_holds_for_an_anisotropic_coat(eta):
    model = Layered(Lambertian(1.0), eta, (0.6, 0.05))
    for theta in (0.0, 45.0, 75.0):
        assert furnace(model, theta, n_phi=24) <= 1.0 + 1e-4


@pytest.mark.parametrize("eta,alpha", [(1.5, 0.05), (1.5, 0.5), (2.4, 0.2), (1.2, 1.5)])
def test_interface_albedo_matches_an_independent_quadrature(eta, alpha):
    """Against sim.albedo where it is exact (η > 1: no critical angle in the integrand)."""
    c = np.array([0.02, 0.2, 0.5, 0.8, 1.0])
    wi = np.stack([np.sqrt(1 - c * c), 0 * c, c], -1)
    ref = albedo(Microfacet(Distribution("ggx", alpha, alpha, "smith-correlated"), Fresnel.dielectric_eta(eta)),
                 wi, rtol=1e-9)[:, 0]
    e, err = interface_albedo(wi, alpha, alpha, eta)
    np.testing.assert_allclose(e, ref, atol=3e-4)
    assert np.all(err < 1e-3)


def test_a_smooth_coat_transmits_the_fresnel_complement():
    model = Layered(Lambertian(0.5), 1.5, 1e-6)
    wi, wo = _up(60.0), _up(30.0, 1.0)
    _, t_in = model.refracted(wi[None])
    f = Fresnel.dielectric_eta(1.5).evaluate(math.cos(math.radians(60.0)))[0]
    assert t_in[0] == pytest.approx(1.0 - f, rel=1e-9)
    assert np.all(np.isfinite(model.eval(wi, wo)))


@pytest.mark.parametrize("make", [lambda n: Phong(0.2, 0.5, n), lambda n: BlinnPhong(0.2, 0.5, n),
                                  lambda n: Lafortune(0.2, [{"cxy": -1.0, "cz": 1.0, "n": n, "rho_s": 0.5}])])
def test_cosine_lobes_are_continuous_in_the_exponent_at_zero(make):
    """The lobe is max(0, cos α)^n: as n -> 0+ it tends to the half-space cos α > 0, so
    n = 0 must give the same values as n = 1e-12 on both sides of it."""
    rng = np.random.default_rng(3)
    v = rng.normal(size=(4000, 3))
    v[:, 2] = np.abs(v[:, 2])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    wi, wo = v[:2000], v[2000:]
    np.testing.assert_allclose(make(0.0).eval(wi, wo), make(1e-12).eval(wi, wo), rtol=1e-9)
