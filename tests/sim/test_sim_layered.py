"""The coated model (sim.brdf.layered): limits, reference values, invariants, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from sim.brdf import Distribution, Lambertian, Layered, Microfacet, Mirror, from_spec
from sim.errors import ParameterError
from sim.fresnel import Fresnel, dielectric
from sim.properties import albedo

NORMAL = np.array([0.0, 0.0, 1.0])


def _directions(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2])
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _up(theta_deg: float, phi: float = 0.0) -> np.ndarray:
    t = math.radians(theta_deg)
    return np.array([math.sin(t) * math.cos(phi), math.sin(t) * math.sin(phi), math.cos(t)])


def test_an_index_matched_clear_coat_is_invisible():
    base = Microfacet(Distribution("ggx", 0.2, 0.05), Fresnel.metal("Cu"))
    rng = np.random.default_rng(1)
    wi, wo = _directions(rng, 2000), _directions(rng, 2000)
    np.testing.assert_array_equal(Layered(base, 1.0, 0.3).eval(wi, wo), base.eval(wi, wo))


def test_normal_incidence_reference_value():
    """f(n, n) = f_coat(n, n) + (1 - E0)² ρ / (π η²), E0 the coat's own albedo at normal
    incidence (sim.albedo, independent of the coat's table); E0 -> F0 for a smooth coat."""
    rho, eta = np.array([0.8, 0.5, 0.2]), 1.5
    model = Layered(Lambertian(rho), eta, 0.1)
    coat = Microfacet(Distribution("ggx", 0.1, 0.1, "smith-correlated"), Fresnel.dielectric_eta(eta))
    e0 = albedo(coat, NORMAL[None], rtol=1e-9)[0, 0]
    expected = coat.eval(NORMAL, NORMAL) + (1 - e0) ** 2 * rho / (math.pi * eta**2)
    np.testing.assert_allclose(model.eval(NORMAL, NORMAL), expected, rtol=2e-5)  # the table errs low on T
    assert e0 != pytest.approx(((eta - 1) / (eta + 1)) ** 2, rel=1e-4)  # rough: not the smooth F0


@pytest.mark.parametrize("eta", [1.3, 1.5, 2.4])
def test_white_base_albedo_is_the_coat_plus_what_escapes(eta):
    """Under a nearly smooth coat a white Lambertian base returns (1 - F0) times the fraction
    of its light that leaves through the interface, 2 ∫ T(θo(θ')) cos θ' sin θ' dθ' over the
    escape cone: an independent check of the refraction and of the 1/η² radiance factor."""
    model = Layered(Lambertian(1.0), eta, 1e-4)
    cos_c = math.sqrt(1 - 1 / eta**2)

    def transmitted(mu_in):
        mu_out = math.sqrt(max(0.0, 1 - eta**2 * (1 - mu_in**2)))
        return 2 * (1 - float(dielectric(mu_out, eta))) * mu_in

    escape = quad(transmitted, cos_c, 1.0, epsabs=1e-13)[0]
    f0 = ((eta - 1) / (eta + 1)) ** 2
    coat_albedo = albedo(model.coat, NORMAL[None], rtol=1e-8)[0, 0]
    assert albedo(model, NORMAL[None], rtol=1e-8)[0, 0] == pytest.approx(coat_albedo + (1 - f0) * escape, rel=1e-5)
    assert coat_albedo == pytest.approx(f0, rel=1e-3)  # a nearly smooth coat reflects F0


class _Spy(Lambertian):
    """A white Lambertian base that records the directions it is evaluated at."""

    def _eval_rows(self, wi, wo, out):
        self.seen = (wi.copy(), wo.copy())
        return super()._eval_rows(wi, wo, out)


@pytest.mark.parametrize("eta", [1.5, 0.8])
def test_the_base_sees_the_directions_refracted_by_snell(eta):
    """sin θ' = sin θ / η, the same azimuth, unit length (a Lambertian base alone cannot tell);
    past the critical angle the base gets the normal, never a longer vector (T = 0 there)."""
    spy = _Spy(1.0)
    rng = np.random.default_rng(7)
    wi, wo = _directions(rng, 300), _directions(rng, 300)
    Layered(spy, eta, 0.1).eval(wi, wo)
    for w, seen in zip((wi, wo), spy.seen):
        passes = np.hypot(w[:, 0], w[:, 1]) < eta  # past the critical angle (η < 1) nothing reaches the base
        np.testing.assert_allclose(seen[passes, :2], w[passes, :2] / eta, rtol=1e-14, atol=1e-300)
        np.testing.assert_allclose(np.linalg.norm(seen, axis=1), 1.0, rtol=1e-14)
        assert np.all(seen[:, 2] > 0)


def test_absorption_attenuates_along_both_refracted_paths():
    eta, tau = 1.5, np.array([0.0, 0.3, 2.0])
    clear, tinted = Layered(Lambertian(0.7), eta, 0.2), Layered(Lambertian(0.7), eta, 0.2, tau)
    wi, wo = _up(60.0), _up(30.0, 2.0)
    coat = clear.coat.eval(wi, wo)
    cos_in = [math.sqrt(1 - math.sin(math.radians(t)) ** 2 / eta**2) for t in (60.0, 30.0)]
    expected = coat + (clear.eval(wi, wo) - coat) * np.exp(-tau * (1 / cos_in[0] + 1 / cos_in[1]))
    np.testing.assert_allclose(tinted.eval(wi, wo), expected, rtol=1e-13)
    assert np.all(Layered(Lambertian(0.7), eta, 0.2, 700.0).eval(wi, wo) == coat)  # opaque coat: the base is gone


def test_past_the_critical_angle_of_a_thinner_coat_only_the_coat_reflects():
    eta = 1 / 1.5  # critical angle 41.81°
    model = Layered(Lambertian(0.9), eta, 0.05)
    for theta in (45.0, 70.0, 89.9999, 90.0):
        wi, wo = _up(theta), _up(20.0, 1.0)
        np.testing.assert_array_equal(model.eval(wi, wo), model.coat.eval(wi, wo))
    assert np.all(model.eval(_up(30.0), _up(20.0, 1.0)) > model.coat.eval(_up(30.0), _up(20.0, 1.0)))


@st.composite
def layered_models(draw) -> Layered:
    eta = draw(st.floats(0.2, 5.0))
    alpha = (draw(st.floats(1e-6, 1.0)), draw(st.floats(1e-6, 1.0)))
    tau = draw(st.lists(st.floats(0.0, 50.0), min_size=3, max_size=3))
    base = draw(st.sampled_from([Lambertian([0.9, 0.4, 0.1]),
                                 Microfacet(Distribution("ggx", 0.3, 0.1), Fresnel.metal("Au")),
                                 Layered(Lambertian(0.6), 1.4, 0.2)]))
    return Layered(base, eta, alpha, tau)


@settings(max_examples=60, deadline=None)
@given(model=layered_models(), seed=st.integers(0, 2**31))
def test_reciprocal_positive_and_finite(model, seed):
    rng = np.random.default_rng(seed)
    wi, wo = _directions(rng, 256), _directions(rng, 256)
    f, g = model.eval(wi, wo), model.eval(wo, wi)
    assert np.all(np.isfinite(f)) and np.all(f >= 0)
    np.testing.assert_allclose(f, g, rtol=1e-12, atol=1e-300)


def test_leading_axes_broadcast_and_channels_combine():
    model = Layered(Lambertian(0.5), 1.5, 0.1, [0.0, 0.5, 1.0])  # one-channel base, three-channel coat
    assert model.channels == 3
    rng = np.random.default_rng(4)
    wi, wo = _directions(rng, 24).reshape(2, 3, 4, 3), _directions(rng, 4)
    f = model.eval(wi, wo)
    assert f.shape == (2, 3, 4, 3)
    np.testing.assert_allclose(f[1, 2], model.eval(wi[1, 2], wo), rtol=0)
    below = np.array([0.6, 0.0, -0.8])
    assert np.all(model.eval(below, NORMAL) == 0) and np.all(model.eval(NORMAL, below) == 0)


@pytest.mark.parametrize("kwargs, message", [
    (dict(base=Mirror()), "delta model"),
    (dict(base="paint"), "base must be a BRDF"),
    (dict(eta=0.0), r"eta must lie in \[0.001, 1000\]"),
    (dict(eta=float("nan")), "eta must lie in"),
    (dict(alpha=-0.1), r"alpha must lie in \[1e-07, 10\]"),
    (dict(absorption=[0.1, -1.0, 0.0]), r"absorption must lie in \[0, 700\]"),
    (dict(absorption=[0.1, 0.2]), "disagree in length"),
])
def test_bad_parameters_name_the_parameter_and_range(kwargs, message):
    args = dict(base=Lambertian([0.5, 0.5, 0.5]), eta=1.5, alpha=0.1, absorption=0.0) | kwargs
    with pytest.raises(ParameterError, match=message):
        Layered(**args)


def test_from_spec_nests_bases():
    spec = {"model": "layered", "coat": {"eta": 1.5, "alpha": [0.05, 0.02]},
            "base": {"model": "layered", "coat": {"eta": 1.3, "alpha": 0.3, "absorption": 0.5},
                     "base": {"model": "lambertian", "albedo": [0.9, 0.5, 0.1]}}}
    model = from_spec(spec)
    direct = Layered(Layered(Lambertian([0.9, 0.5, 0.1]), 1.3, 0.3, 0.5), 1.5, (0.05, 0.02))
    wi, wo = _up(40.0), _up(55.0, 2.5)
    np.testing.assert_array_equal(model.eval(wi, wo), direct.eval(wi, wo))


def test_a_coat_keeps_the_wavelengths_its_base_stands_for():
    from sim.brdf import ThinFilm

    film = ThinFilm(Distribution("ggx", 0.2, 0.2), Fresnel.dielectric_eta(1.5), 1.33, 300.0, [450.0, 550.0, 650.0])
    assert Layered(film, 1.5, 0.1).wavelengths_nm == (450.0, 550.0, 650.0)
    assert Layered(Lambertian(0.5), 1.5, 0.1).wavelengths_nm is None
