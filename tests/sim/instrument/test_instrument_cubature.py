"""The measurement integral: convergence to eval, finite-aperture bias, delta overlap."""

from __future__ import annotations

import math

import numpy as np
import pytest

from instrument_testing import ready
from sim.brdf import Distribution, Lambertian, Microfacet, Mirror, SmoothGlass, from_spec
from sim.fresnel import Fresnel
from sim.instrument import DEG, InstrumentConfig, reachable
from sim.instrument.cubature import cap_intersection

SPECS = [
    {"model": "phong", "kd": 0.3, "ks": 0.5, "exponent": 50},
    {"model": "blinn-phong", "kd": 0.3, "ks": 0.5, "exponent": 80},
    {"model": "ashikhmin-shirley", "rd": 0.3, "rs": 0.2, "nu": 100, "nv": 20},
    {"model": "cook-torrance", "exponent": 200},
    {"model": "microfacet", "distribution": "beckmann", "alpha": [0.3, 0.05]},
]


def models():
    out = [Lambertian([0.2, 0.5, 0.8]), Microfacet(Distribution("ggx", 0.15, 0.04), Fresnel.metal("Au"))]
    return out + [from_spec(s) for s in SPECS]


def poses(n=24, seed=3):
    rng = np.random.default_rng(seed)
    p = np.column_stack([rng.uniform(0, 1.3, n), rng.uniform(0, 6.2, n), rng.uniform(0, 1.3, n), rng.uniform(0, 6.2, n)])
    specular = np.array([[0.5, 0.3, 0.5, 0.3 + math.pi], [0.9, 1.0, 0.9, 1.0 + math.pi]])
    p = np.vstack([p, specular])
    return p[reachable(p)]


def directions(p):
    wi = np.stack([np.sin(p[:, 0]) * np.cos(p[:, 1]), np.sin(p[:, 0]) * np.sin(p[:, 1]), np.cos(p[:, 0])], -1)
    wo = np.stack([np.sin(p[:, 2]) * np.cos(p[:, 3]), np.sin(p[:, 2]) * np.sin(p[:, 3]), np.cos(p[:, 2])], -1)
    return wi, wo


@pytest.mark.parametrize("model", models(), ids=repr)
def test_readings_converge_to_eval_as_the_cones_shrink(model):
    p = poses()
    wi, wo = directions(p)
    truth = model.eval(wi, wo)
    errors = []
    for cone in (1e-3, 1e-6, 1e-10):  # 1e-10: BRDFs with a kink (max(cosθi, cosθo)) converge as O(δ)
        inst = ready(model, InstrumentConfig.ideal().with_cones(cone, cone))
        value = inst.measure_batch(p).value
        errors.append(np.max(np.abs(value - truth) / np.maximum(np.abs(truth), 1e-300)))
    assert errors[-1] < 1e-9
    assert errors[0] >= errors[-1] or errors[0] < 1e-12


def _frame(c):
    helper = np.where(abs(c[..., 2:3]) < 0.9, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    t1 = np.cross(helper, c)
    t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
    return t1, np.cross(c, t1)


def _cone_nodes(c, half, n_rho, n_psi):
    """Gauss-Legendre in ρ (weight sin ρ) and in ψ: an independent product rule."""
    x, w = np.polynomial.legendre.leggauss(n_rho)
    rho, w_rho = 0.5 * half * (x + 1), 0.5 * half * w
    y, v = np.polynomial.legendre.leggauss(n_psi)
    psi, w_psi = math.pi * (y + 1), math.pi * v
    t1, t2 = _frame(c)
    R, P = np.meshgrid(rho, psi, indexing="ij")
    W = np.outer(w_rho * np.sin(rho), w_psi)
    d = (np.cos(R)[..., None] * c + np.sin(R)[..., None] * (np.cos(P)[..., None] * t1 + np.sin(P)[..., None] * t2))
    return d.reshape(-1, 3), (W / W.sum()).reshape(-1)


def independent_average(model, wi, wo, beam, aperture):
    di, vi = _cone_nodes(wi, beam, 10, 20)
    do, vo = _cone_nodes(wo, aperture, 40, 48)
    f = model.eval(di[:, None, :], do[None, :, :])
    return np.einsum("ijc,i,j->c", f, vi, vo)


@pytest.mark.parametrize("pose", [(30, 0, 40, 180), (35, 20, 35, 200), (35, 0, 36.5, 180), (60, 0, 20, 90)])
def test_finite_aperture_bias_matches_an_independent_quadrature(pose):
    model = Microfacet(Distribution("ggx", 0.1, 0.1))
    beam, aperture = 0.5 * DEG, 2.0 * DEG
    cfg = InstrumentConfig.ideal(cubature_rtol=1e-7).with_cones(beam, aperture)
    p = np.array([pose], dtype=float) * DEG
    inst = ready(model, cfg)
    value = inst.measure_batch(p).value[0]
    wi, wo = directions(p)
    reference = independent_average(model, wi[0], wo[0], beam, aperture)
    centre = model.eval(wi, wo)[0]
    assert value == pytest.approx(reference, rel=2e-6)
    assert abs(reference - centre) / centre > 1e-4  # the bias is real, not below the tolerance


def test_wide_lobes_stop_at_the_probe_and_sharp_ones_refine():
    p = np.array([[30, 0, 40, 180], [30, 0, 30, 180]], dtype=float) * DEG
    wide = ready(Lambertian(0.5), InstrumentConfig.ideal()).measure_batch(p[:1])
    assert wide.points[0] == 17
    sharp = ready(Microfacet(Distribution("ggx", 1e-3, 1e-3)), InstrumentConfig.ideal()).measure_batch(p[1:])
    assert sharp.points[0] > 1000
    off = ready(Lambertian(0.5), InstrumentConfig.ideal()).measure_batch(p[:1], integrate=False)
    assert off.points[0] == 1


def _specular_reading(model, offset_deg=0.0, config=None):
    cfg = config if config is not None else InstrumentConfig.ideal()
    p = np.array([[30, 0, 30 + offset_deg, 180]], dtype=float) * DEG
    return ready(model, cfg).measure_batch(p)


def test_mirror_reads_the_beam_aperture_overlap():
    cfg = InstrumentConfig.ideal()
    fresnel = Fresnel.metal("Au")
    r = _specular_reading(Mirror(fresnel))
    omega = cfg.detector.solid_angle
    expected = fresnel.evaluate(np.array(math.cos(30 * DEG))) / (math.cos(30 * DEG) * omega)
    np.testing.assert_allclose(r.value[0], expected, rtol=1e-12)
    assert r.points[0] == 0
    assert np.all(_specular_reading(Mirror(fresnel), 1.0).value == 0.0)  # 1° off: beam misses the aperture
    glass = _specular_reading(SmoothGlass(1.5)).value[0, 0]
    assert 0.0 < glass < 0.1 * expected[0]


def test_mirror_partial_overlap_is_the_cap_intersection():
    cfg = InstrumentConfig.ideal()
    edge = (cfg.detector.aperture_half_angle) / DEG  # aperture edge on the reflected beam axis
    half = _specular_reading(Mirror(), edge).value[0, 0]
    full = _specular_reading(Mirror(), 0.0).value[0, 0]
    ratio = half * math.cos((30 + edge) * DEG) / (full * math.cos(30 * DEG))
    assert 0.4 < ratio < 0.6  # about half the reflected beam enters the aperture


def test_sharp_ggx_reads_like_the_mirror_at_the_specular_pose_and_zero_away():
    mirror = _specular_reading(Mirror()).value[0, 0]
    sharp = _specular_reading(Microfacet(Distribution("ggx", 1e-4, 1e-4)))
    assert np.isfinite(sharp.value).all()
    # the GGX tails (∝ α²/θ²) carry ~5e-4 of the flux past the 0.5° aperture
    assert sharp.value[0, 0] == pytest.approx(mirror, rel=2e-3)
    assert sharp.value[0, 0] < mirror
    away = _specular_reading(Microfacet(Distribution("ggx", 1e-4, 1e-4)), 3.0).value[0, 0]
    assert 0.0 <= away < 1e-5 * mirror


def test_noisy_specular_readings_are_finite():
    for model in (Mirror(), Microfacet(Distribution("ggx", 1e-4, 1e-4))):
        r = _specular_reading(model, 0.0, InstrumentConfig())
        assert np.isfinite(r.value).all() and np.isfinite(r.uncertainty).all() and r.value[0, 0] > 1e3


def test_cap_intersection_against_monte_carlo():
    rng = np.random.default_rng(0)
    n = 2_000_000
    r1, r2 = 0.2, 0.3
    z = rng.uniform(math.cos(r1), 1.0, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    s = np.sqrt(1 - z * z)
    pts = np.stack([s * np.cos(phi), s * np.sin(phi), z], -1)
    area1 = 2 * math.pi * (1 - math.cos(r1))
    for d in (0.05, 0.15, 0.3, 0.45):
        c2 = np.array([math.sin(d), 0.0, math.cos(d)])
        mc = area1 * np.mean(pts @ c2 >= math.cos(r2))
        assert cap_intersection(r1, r2, np.array([d]))[0] == pytest.approx(mc, rel=3e-3)
    assert cap_intersection(r1, r2, np.array([0.6]))[0] == 0.0
    assert cap_intersection(r1, r2, np.array([0.05]))[0] == pytest.approx(area1, rel=1e-14)


def test_cap_intersection_small_angle_branch_is_continuous():
    d = np.linspace(1e-5, 9e-4, 50)
    lens = cap_intersection(4.99999e-4, 5e-4, d)  # r1 + r2 < 1e-3: planar lens
    sphere = cap_intersection(5.00001e-4, 5e-4, d)  # spherical formula
    np.testing.assert_allclose(lens, sphere, rtol=2e-4)


def test_sample_tilt_moves_the_specular_peak_by_twice_the_tilt():
    tilt = 0.3 * DEG
    cfg = InstrumentConfig.ideal(sample_tilt=tilt, sample_tilt_azimuth=0.0)  # normal tilted toward the light
    scan = np.arange(28.5, 30.5, 0.02)
    poses = np.column_stack([np.full(scan.size, 30.0), np.zeros(scan.size), scan, np.full(scan.size, 180.0)]) * DEG
    values = ready(Mirror(), cfg).measure_batch(poses).value[:, 0]
    peak = np.sum(scan * values) / np.sum(values)
    assert peak == pytest.approx(30.0 - 2 * 0.3, abs=0.01)
