"""sim.properties: directional albedo against independent references (closed forms, scipy
quadrature in other coordinates), for broad and near-delta, isotropic and anisotropic lobes;
reciprocity error, energy check and positivity, including models built to fail them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate

from sim.brdf import BRDF, AshikhminShirley, Distribution, Lafortune, Lambertian, Microfacet, Mirror, Mix, Phong, SmoothGlass
from sim.errors import DirectionError, ParameterError
from sim.fresnel import Fresnel
from sim.albedo import G_WEIGHTS, GK_NODES, GK_WEIGHTS
from sim.properties import EnergyCheck, albedo, energy_check, incidence_grid, positivity, reciprocity_error


def direction(theta_deg: float, phi_deg: float = 0.0) -> np.ndarray:
    t, p = math.radians(theta_deg), math.radians(phi_deg)
    return np.array([math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)])


def ggx(alpha_x: float, alpha_y: float | None = None) -> Microfacet:
    return Microfacet(Distribution("ggx", alpha_x, alpha_x if alpha_y is None else alpha_y, "smith-correlated"))


# --- independent references -------------------------------------------------------------

def ggx_lambda(w, ax, ay):
    """Smith Λ of anisotropic GGX (Heitz 2014 Eq. 86), cancellation-free form."""
    a = (ax * ax * w[0] ** 2 + ay * ay * w[1] ** 2) / (w[2] * w[2])
    return a / (2.0 * (1.0 + math.sqrt(1.0 + a)))


def ggx_normal_incidence_reference(ax: float, ay: float) -> float:
    """ρ(n) for GGX, F = 1, correlated Smith, in stretched slope space (scipy dblquad).

    At normal incidence ρ = ∫ D G cosθh dωh = ∫∫ P22(x, y) G dx dy; with x = αx ρ cosβ,
    y = αy ρ sinβ and u = ρ²/(1 + ρ²) the slope density becomes du dβ / (2π), and wo stays
    above the horizon for u < 1 / (1 + αx² cos²β + αy² sin²β).
    """
    def g(u, beta):
        rho2 = u / (1.0 - u)
        x2, y2 = ax * ax * rho2 * math.cos(beta) ** 2, ay * ay * rho2 * math.sin(beta) ** 2
        s2 = x2 + y2
        wo = (2.0 * math.sqrt(x2) / (1 + s2), 2.0 * math.sqrt(y2) / (1 + s2), (1 - s2) / (1 + s2))
        return 1.0 / (1.0 + ggx_lambda(wo, ax, ay)) if wo[2] > 0 else 0.0

    umax = lambda beta: 1.0 / (1.0 + (ax * math.cos(beta)) ** 2 + (ay * math.sin(beta)) ** 2)  # noqa: E731
    val, _ = integrate.dblquad(g, 0.0, math.pi / 2, 0.0, umax, epsabs=1e-11, epsrel=1e-11)
    return 4.0 * val / (2.0 * math.pi)


def around_axis_reference(f_cos, axis: np.ndarray, peak_width: float) -> float:
    """∫ f(wo) cosθo dωo over the upper hemisphere, in polar angles (γ, χ) about ``axis``.

    wo_z = cosθa cosγ + sinθa sinγ cosχ, so the horizon is exactly γ < atan2(sinθa cosχ,
    cosθa) + π/2: nested scipy quad with a breakpoint at the lobe width.
    """
    ta = math.atan2(math.hypot(axis[0], axis[1]), axis[2])
    pa = math.atan2(axis[1], axis[0])
    e3 = axis
    e1 = np.array([-math.cos(ta) * math.cos(pa), -math.cos(ta) * math.sin(pa), math.sin(ta)])
    e2 = np.cross(e3, e1)

    def inner(chi):
        gmax = min(math.atan2(math.sin(ta) * math.cos(chi), math.cos(ta)) + math.pi / 2, math.pi)

        def fn(g):
            wo = math.cos(g) * e3 + math.sin(g) * (math.cos(chi) * e1 + math.sin(chi) * e2)
            return f_cos(wo) * max(wo[2], 0.0) * math.sin(g)

        pts = [k * peak_width for k in (1, 2, 4, 8, 16) if k * peak_width < gmax]
        return integrate.quad(fn, 0.0, gmax, points=pts or None, epsabs=1e-13, epsrel=1e-11, limit=200)[0]

    return integrate.quad(inner, 0.0, 2 * math.pi, points=[math.pi], epsabs=1e-12, epsrel=1e-10, limit=200)[0]


# --- tests ----------------------------------------------------------------------------

def test_gauss_kronrod_rule_is_exact_for_polynomials():
    for degree in range(0, 23):
        exact = (1 - (-1) ** (degree + 1)) / (degree + 1)
        assert np.dot(GK_WEIGHTS, GK_NODES ** degree) == pytest.approx(exact, abs=1e-14)
        if degree <= 13:
            assert np.dot(G_WEIGHTS, GK_NODES ** degree) == pytest.approx(exact, abs=1e-14)
    assert abs(np.dot(G_WEIGHTS, GK_NODES ** 14) - 2 / 15) > 1e-6  # the 7-point rule is only degree 13


@pytest.mark.parametrize("alpha, expected", [
    (0.1, (0.98831, 0.96920, 0.88345)), (0.5, (0.68785, 0.69825, 0.86010)), (1.0, (0.30686, 0.45069, 0.76021))])
def test_ggx_albedo_reference_values(alpha, expected):
    wi = np.array([[math.sqrt(1 - mu * mu), 0.0, mu] for mu in (1.0, 0.5, 0.1)])
    np.testing.assert_allclose(albedo(ggx(alpha), wi)[:, 0], expected, atol=2e-5)


def test_lambertian_albedo_is_exact():
    wi = np.stack([direction(t, p) for t, p in [(0, 0), (30, 10), (60, 200), (85, 90), (89.9999, 45)]])
    rho = albedo(Lambertian([0.2, 0.5, 1.0]), wi)
    np.testing.assert_allclose(rho, np.broadcast_to([0.2, 0.5, 1.0], (5, 3)), rtol=1e-10)


@pytest.mark.parametrize("exponent", [0.0, 1.0, 30.0, 1e3, 1e5, 1e7])
def test_phong_albedo_at_normal_incidence_is_ks_plus_kd(exponent):
    """Lewis (1994): the (n+2)/2π lobe integrates to exactly ks at normal incidence."""
    rho = albedo(Phong(kd=0.25, ks=0.7, exponent=exponent), [0.0, 0.0, 1.0])
    assert rho[0] == pytest.approx(0.95, abs=5e-9)


@pytest.mark.parametrize("theta_deg, exponent", [(45.0, 1e4), (80.0, 1e4), (89.0, 1e6), (89.9, 1e6), (60.0, 10.0)])
def test_phong_albedo_oblique_against_scipy(theta_deg, exponent):
    wi = direction(theta_deg, 20.0)
    r = np.array([-wi[0], -wi[1], wi[2]])
    norm = (exponent + 2) / (2 * math.pi)
    ref = around_axis_reference(lambda wo: norm * max(float(r @ wo), 0.0) ** exponent, r, 1 / math.sqrt(exponent + 1))
    assert albedo(Phong(0.0, 1.0, exponent), wi)[0] == pytest.approx(ref, rel=1e-6, abs=1e-12)


@pytest.mark.parametrize("ax, ay", [(0.3, 0.3), (0.02, 0.5), (5e-4, 0.5), (1e-6, 1e-3), (0.4, 4e-4)])
def test_anisotropic_ggx_normal_incidence_against_stretched_slope_reference(ax, ay):
    ref = ggx_normal_incidence_reference(ax, ay)
    got = albedo(ggx(ax, ay), [0.0, 0.0, 1.0])[0]
    assert got == pytest.approx(ref, abs=2e-7)


class _Opaque(BRDF):
    """Delegates to a model but hides its type, so albedo() gets no lobe-width hint and must
    resolve the anisotropy by adaptive φ subdivision alone."""

    def __init__(self, inner: BRDF) -> None:
        self.inner, self.channels = inner, inner.channels

    def _eval_rows(self, wi, wo, out):
        self.inner._eval_rows(wi, wo, out)


@pytest.mark.parametrize("ax, ay", [(5e-4, 0.5), (1e-6, 1e-3), (0.4, 4e-4)])
def test_anisotropy_without_hint_by_adaptive_azimuth(ax, ay):
    ref = ggx_normal_incidence_reference(ax, ay)
    assert albedo(_Opaque(ggx(ax, ay)), [0.0, 0.0, 1.0])[0] == pytest.approx(ref, abs=2e-7)
    wi = direction(60.0, 20.0)
    assert albedo(_Opaque(ggx(ax, ay)), wi)[0] == pytest.approx(albedo(ggx(ax, ay), wi)[0], rel=1e-6)


def test_ashikhmin_anisotropic_hint_agrees_with_plain_adaptive():
    model = AshikhminShirley(0.2, 0.8, 10.0, 1e4)
    wi = np.stack([direction(0.0), direction(60.0, 20.0)])
    np.testing.assert_allclose(albedo(model, wi), albedo(_Opaque(model), wi), rtol=1e-6)


def test_anisotropic_ggx_oblique_against_scipy():
    ax, ay = 0.15, 0.4
    wi = direction(50.0, 30.0)

    def f(wo):
        h = wi + wo
        h = h / math.sqrt(h @ h)
        t = h[0] ** 2 / ax ** 2 + h[1] ** 2 / ay ** 2 + h[2] ** 2
        d = 1.0 / (math.pi * ax * ay * t * t)
        g = 1.0 / (1.0 + ggx_lambda(wi, ax, ay) + ggx_lambda(wo, ax, ay))
        return d * g / (4.0 * wi[2] * wo[2])

    r = np.array([-wi[0], -wi[1], wi[2]])
    ref = around_axis_reference(f, r, 0.3)
    assert albedo(ggx(ax, ay), wi)[0] == pytest.approx(ref, rel=1e-7)


def test_albedo_depends_on_azimuth_only_for_anisotropic_models():
    wi = np.stack([direction(70.0, p) for p in (0.0, 45.0, 90.0, 217.0)])
    iso = albedo(ggx(0.3), wi)[:, 0]
    np.testing.assert_allclose(iso, iso[0], rtol=1e-8)
    aniso = albedo(ggx(0.05, 0.5), wi)[:, 0]
    assert abs(aniso[0] - aniso[2]) > 0.01
    assert aniso[3] == pytest.approx(albedo(ggx(0.05, 0.5), direction(70.0, 217.0 - 180.0))[0], rel=1e-8)


def test_retroreflective_lafortune_lobe_off_specular_peak():
    """Cxy = Cz = 1 gives a cosine lobe about wi itself (far from h = n): ρ = ρs cosθi."""
    lobe = Lafortune(0.0, [{"cxy": 1.0, "cz": 1.0, "n": 1e4, "rho_s": 0.5}])
    for theta in (20.0, 40.0, 60.0):
        assert albedo(lobe, direction(theta, 33.0))[0] == pytest.approx(0.5 * math.cos(math.radians(theta)), rel=1e-7)


def test_near_delta_lobes_conserve_their_energy():
    wi = np.stack([direction(0.0), direction(45.0, 10.0), direction(75.0, 100.0)])
    for model in (ggx(1e-6), ggx(1e-6, 1e-3), Microfacet(Distribution("beckmann", 1e-4, 1e-1))):
        rho = albedo(model, wi)[:, 0]
        assert np.all(rho <= 1.0 + 1e-7), model
    np.testing.assert_allclose(albedo(ggx(1e-6), wi)[:, 0], 1.0, atol=1e-7)


def test_albedo_of_delta_models_is_their_reflectance():
    wi = np.stack([direction(t) for t in (0.0, 30.0, 60.0, 89.0)])
    glass = SmoothGlass(1.5)
    np.testing.assert_allclose(albedo(glass, wi)[:, 0], [0.04, 0.0415226, 0.0891867, 0.9041849], atol=5e-8)
    mirror = Mirror(Fresnel.metal("Au"))
    np.testing.assert_array_equal(albedo(mirror, wi), mirror.reflectance(wi))


def test_albedo_of_a_mix_is_the_weighted_sum_and_shapes():
    a, b = Lambertian([0.5, 0.6, 0.7]), ggx(0.2)
    mix = Mix([(0.3, a), (0.6, b)])
    wi = np.stack([direction(t, 5.0) for t in (10.0, 50.0, 80.0)] + [np.array([1.0, 0.0, 0.0])]).reshape(2, 2, 3)
    rho = albedo(mix, wi)
    assert rho.shape == (2, 2, 3)
    np.testing.assert_allclose(rho, 0.3 * albedo(a, wi) + 0.6 * albedo(b, wi), rtol=1e-12)
    np.testing.assert_array_equal(rho[1, 1], 0.0)  # exactly at the horizon


def test_albedo_rejects_bad_arguments():
    with pytest.raises(DirectionError, match="wi"):
        albedo(Lambertian(0.5), [0.0, 0.0, 2.0])
    with pytest.raises(ParameterError, match=r"rtol must lie in \(0, 0.1\]"):
        albedo(Lambertian(0.5), [0.0, 0.0, 1.0], rtol=0.0)
    with pytest.raises(ParameterError, match="n_incidences must be >= 2"):
        incidence_grid(1)


class _Skewed(BRDF):
    """Deliberately non-reciprocal and negative/NaN-producing toy models."""

    def __init__(self, mode: str) -> None:
        self.mode = mode

    def _eval_rows(self, wi, wo, out):
        if self.mode == "skew":
            out[:, 0] = (1.0 + wi[:, 0]) / math.pi
        elif self.mode == "negative":
            out[:, 0] = wo[:, 2] - 0.5
        else:
            out[:, 0] = np.where(wo[:, 2] > 0.9, np.nan, 0.1)


def test_reciprocity_error():
    rng = np.random.default_rng(0)
    wi, wo = rng.normal(size=(300, 3)), rng.normal(size=(300, 3))
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    wi[:, 2], wo[:, 2] = abs(wi[:, 2]), abs(wo[:, 2])
    assert reciprocity_error(Phong(0.2, 0.7, 40.0), wi, wo) <= 1e-15
    assert reciprocity_error(ggx(0.1, 0.4), wi, wo) <= 1e-13
    assert reciprocity_error(_Skewed("skew"), wi, wo) > 0.5


def test_positivity_and_finiteness_check():
    assert positivity(Phong(0.2, 0.7, 1e7)) == 0.0  # below-horizon pairs give exactly 0
    assert positivity(_Skewed("negative")) < 0.0
    assert math.isnan(positivity(_Skewed("nan")))


def test_energy_check():
    check = energy_check(Lambertian([0.3, 1.0]), n_incidences=4, azimuths=(0.0,))
    assert isinstance(check, EnergyCheck)
    assert check.max_albedo == pytest.approx(1.0, abs=1e-10) and check.channel == 1
    check = energy_check(ggx(1.0), n_incidences=6, azimuths=(0.0,))
    assert check.theta_i == pytest.approx(math.radians(89.9)) and 0.98 < check.max_albedo <= 1.0
    wi, theta, phi = incidence_grid(5, (0.0, 1.0))
    assert wi.shape == (10, 3) and theta[0] == 0.0 and theta.max() == pytest.approx(math.radians(89.9))


def test_albedo_of_a_nan_model_is_nan_not_a_hang():
    rho = albedo(_Skewed("nan"), [0.0, 0.0, 1.0])
    assert math.isnan(rho[0])


def test_near_delta_grazing_scale_invariance():
    """For α, cosθi -> 0 a GGX albedo depends only on α / cosθi (the configuration is
    self-similar under scaling of slopes), so α = 1e-6 at cosθi = 1.745e-6 must match α = 1e-3 at
    cosθi = 1.745e-3 (both 0.904932...); the cut by the horizon runs through the lobe here."""
    mu = math.cos(math.radians(89.9999))
    tiny = albedo(ggx(1e-6), [math.sqrt(1 - mu * mu), 0.0, mu])[0]
    mu3 = 1e3 * mu
    small = albedo(ggx(1e-3), [math.sqrt(1 - mu3 * mu3), 0.0, mu3])[0]
    assert tiny == pytest.approx(small, abs=2e-6)
    assert 0.9 < tiny < 0.91
    assert albedo(ggx(1e-6), [1.0, 0.0, math.cos(math.pi / 2)])[0] == pytest.approx(1.0, abs=1e-6)  # α/μ -> ∞
