"""The fast pearlescent model (sim.brdf.pearlescent.fast): limits, invariants, extremes, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.brdf import Lambertian, Layered
from sim.brdf.pearlescent import Layer, Pearlescent
from sim.brdf.pearlescent.fast import kubelka_munk
from sim.errors import DirectionError, ParameterError
from sim.properties import albedo, reciprocity_error

SEED = Layer.from_preset("guillen-2020")


def _up(theta_deg: float, phi: float = 0.0) -> np.ndarray:
    t = math.radians(theta_deg)
    return np.array([math.sin(t) * math.cos(phi), math.sin(t) * math.sin(phi), math.cos(t)])


def _directions(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2])
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@pytest.fixture(scope="module")
def seed_model() -> Pearlescent:
    return Pearlescent(SEED)


def _inside(model: Pearlescent, wi, wo) -> np.ndarray:
    """f minus the top interface's own reflection: what the layer below returns."""
    return model.eval(wi, wo) - model.coat.coat.eval(wi, wo)


def test_kubelka_munk_limits():
    r, t = kubelka_munk(np.array([0.0, 2.0, 1e9, 3.0]), np.array([0.0, 0.0, 0.0, 1e9]))
    np.testing.assert_allclose(r, [0.0, 2.0 / 3.0, 1.0, 1.5e-9], atol=1e-12)  # S / 2K for K >> S
    np.testing.assert_allclose(t, [1.0, 1.0 / 3.0, 0.0, 0.0], atol=1e-9)
    r, t = kubelka_munk(np.array([1.0]), np.array([0.5]))
    g = math.sqrt(0.25 + 1.0)
    den = 1.5 * math.sinh(g) + g * math.cosh(g)
    assert r[0] == pytest.approx(math.sinh(g) / den, rel=1e-12) and t[0] == pytest.approx(g / den, rel=1e-12)


def test_shapes_horizon_and_declarations(seed_model):
    rng = np.random.default_rng(0)
    wi = _directions(rng, 24).reshape(2, 3, 4, 3)
    wo = _directions(rng, 4)
    f = seed_model.eval(wi, wo)
    assert f.shape == (2, 3, 4, 3) and f.dtype == np.float64 and np.all(f > 0)
    assert seed_model.eval(_up(30), np.array([0.0, 0.6, -0.8])).tolist() == [0.0, 0.0, 0.0]
    assert seed_model.eval([1.0, 0.0, 0.0], _up(30)).tolist() == [0.0, 0.0, 0.0]
    assert seed_model.is_isotropic and seed_model.is_reciprocal and not seed_model.is_delta
    assert seed_model.wavelengths_nm == (700.0, 546.1, 435.8)
    assert Pearlescent(Layer.from_preset("guillen-2020", wavelengths_nm=np.linspace(400, 700, 31))).channels == 31


@settings(max_examples=25, deadline=None)
@given(st.floats(0.0, 0.3), st.floats(0.0, 300.0), st.floats(1e-3, 0.5), st.floats(0.0, 0.3),
       st.floats(1.0, 2.5), st.floats(1e-4, 0.5), st.integers(0, 2**31))
def test_reciprocal_isotropic_finite(density, coating, deviation, roughness, eta, top, seed):
    model = Pearlescent(density=density, coating_thickness_nm=coating, normal_deviation=deviation, roughness=roughness,
                        binder_index=eta, top_roughness=top)
    rng = np.random.default_rng(seed)
    wi, wo = _directions(rng, 64), _directions(rng, 64)
    f = model.eval(wi, wo)
    assert np.all(np.isfinite(f)) and np.all(f >= 0)
    assert reciprocity_error(model, wi, wo) < 1e-12
    turn = 1.234
    rot = np.array([[math.cos(turn), -math.sin(turn), 0], [math.sin(turn), math.cos(turn), 0], [0, 0, 1]])
    np.testing.assert_allclose(model.eval(wi @ rot.T, wo @ rot.T), f, rtol=1e-9)


@pytest.mark.parametrize("albedo_", [1.0, 0.6])
def test_furnace(albedo_):
    """A clear binder with clear platelets over a white base returns all the light, up to
    the lobes' leaving through the top at their own directions (not flagged conserving):
    measured within [0.965, 1.010] from 0 to 89.9999° for the seed pigment."""
    model = Pearlescent(Layer.from_preset("guillen-2020", albedo=albedo_))
    assert not model.conserves_energy
    rho = albedo(model, np.array([_up(t) for t in (0.0, 30.0, 60.0, 80.0, 89.0, 89.9999)]), rtol=1e-4)
    if albedo_ == 1.0:
        assert np.all(rho < 1.011) and np.all(rho > 0.96)
    else:
        assert np.all(rho < 1.0)


@pytest.mark.parametrize("params", [dict(density=0.5, normal_deviation=0.3, binder_index=1.2),
                                    dict(density=0.5, normal_deviation=0.05, top_roughness=0.3)])
def test_furnace_at_the_worst_measured_points(params):
    """The largest albedos of the documented sweep (class Notes): bounded by 1.05."""
    model = Pearlescent(albedo=1.0, **params)
    rho = albedo(model, np.array([_up(t) for t in (60.0, 89.9)]), rtol=1e-4)
    assert rho.max() < 1.05


def test_no_platelets_is_the_binder_over_the_base():
    """density 0: Layered's single pass of the base, times 1/(1 - a U), the light the top
    sends back to the base; U is the smooth interface's internal diffuse reflectance,
    0.596 for η = 1.5 (1 - (1 - r_e)/η² with r_e = 0.0918, Judd 1942)."""
    model = Pearlescent(density=0.0, albedo=[0.2, 0.6, 1.0], top_roughness=1e-7)
    np.testing.assert_allclose(model.U, 0.596, atol=1.5e-3)
    layered = Layered(Lambertian([0.2, 0.6, 1.0]), 1.5, 1e-7)
    rng = np.random.default_rng(3)
    wi, wo = _directions(rng, 200), _directions(rng, 200)
    top = layered.coat.eval(wi, wo)
    np.testing.assert_allclose(model.eval(wi, wo) - top, (layered.eval(wi, wo) - top) / (1 - model.layer.albedo * model.U),
                               rtol=1e-4, atol=1e-15)  # T_top resampled on the model's own table


def test_aligned_platelets_concentrate_into_the_specular_direction():
    """normal deviation -> 0 (no facet roughness): the platelet lobe narrows about the
    mirror direction, the off-specular value falls to the base's."""
    wi = _up(40.0)
    spec, off = _up(40.0, math.pi), _up(46.0, math.pi)
    peaks, offs = [], []
    for dev in (0.05, 0.01, 0.002):
        model = Pearlescent(normal_deviation=dev, roughness=0.0, top_roughness=1e-3)
        peaks.append(_inside(model, wi, spec)[1])
        offs.append(_inside(model, wi, off)[1])
    far = _up(60.0, math.pi)  # the base's value: no lobe reaches there at any of these widths
    base = _inside(Pearlescent(normal_deviation=0.002, roughness=0.0, top_roughness=1e-3), wi, far)[1]
    assert peaks[0] < peaks[1] < peaks[2] and peaks[2] / peaks[0] > 100
    assert offs[0] > 10 * offs[2] and offs[2] == pytest.approx(base, rel=0.2)


@pytest.mark.parametrize("theta", [0.0, 1e-9, 60.0, 89.9999, 90.0 - 1e-12])
def test_extremes_are_finite(theta):
    wi = _up(theta)
    wo = np.array([_up(t, p) for t in (0.0, 45.0, 89.9999) for p in (0.0, math.pi)] + [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    for params in (dict(density=0.5, thickness_um=1e4), dict(density=1e-9), dict(normal_deviation=1e-4, roughness=0.0),
                   dict(normal_deviation=1.0, roughness=1.0), dict(binder_index=1.0), dict(binder_index=3.0),
                   dict(binder_absorption=700.0), dict(coating_k=5.0, coating=5.0), dict(top_roughness=1e-7)):
        f = Pearlescent(**params).eval(wi, wo)
        assert np.all(np.isfinite(f)) and np.all(f >= 0), params
        assert np.all(f[-2:] == 0.0)


@pytest.mark.parametrize("key, value", [("density", 0.6), ("density", -0.1), ("normal_deviation", 0.0),
                                        ("coating_thickness_nm", 1e4), ("albedo", 1.2), ("coating", "ZnO"),
                                        ("binder_index", 0.9), ("thickness_um", math.nan), ("coating", True),
                                        ("wavelengths_nm", [200.0, 500.0, 600.0])])
def test_bad_parameters_name_the_key(key, value):
    with pytest.raises(ParameterError, match=key):
        Pearlescent(**{key: value})


def test_bad_directions(seed_model):
    for bad in ([0.0, 0.0, 2.0], [math.nan, 0.0, 1.0], [0.0, math.inf, 1.0]):
        with pytest.raises(DirectionError):
            seed_model.eval(bad, _up(10))
    with pytest.raises(ParameterError, match="unknown pearlescent preset"):
        Layer.from_preset("nacre")


def test_from_spec():
    from sim.brdf import PearlescentMC, from_spec
    from sim.errors import SpecError

    wi, wo = _up(30.0), _up(30.0, math.pi)
    seed = from_spec({"model": "pearlescent", "preset": "guillen-2020"})
    np.testing.assert_array_equal(seed.eval(wi, wo), Pearlescent(SEED).eval(wi, wo))
    np.testing.assert_array_equal(from_spec({"model": "pearlescent"}).eval(wi, wo), seed.eval(wi, wo))  # the defaults
    assert from_spec({"model": "pearlescent", "bands": 31}).wavelengths_nm[::10] == (400.0, 500.0, 600.0, 700.0)
    truth = from_spec({"model": "pearlescent", "ground_truth": True, "rays": 512, "seed": 2})
    assert isinstance(truth, PearlescentMC) and truth.rays == 512 and not truth.is_reciprocal
    for spec, path in (({"densty": 0.1}, "sample.densty"), ({"density": 0.9}, "sample.density"),
                       ({"rays": 512}, "sample.rays"), ({"ground_truth": 1}, "sample.ground_truth"),
                       ({"bands": 7}, "sample.bands"), ({"albedo": [0.5, 2.0, 0.5]}, "sample.albedo"),
                       ({"bands": 31, "wavelengths_nm": [500.0]}, "sample")):
        with pytest.raises(SpecError) as err:
            from_spec({"model": "pearlescent", **spec})
        assert err.value.path == path


def test_the_specular_lobes_hue_shifts_with_angle_as_the_film_predicts():
    """The platelet lobe's spectrum (black base, dilute platelets, so the lobe is the
    platelets' reflectance) peaks where 2 n d cos θt = λ/2, θt the angle in the coating,
    sin θt = sin θ / n: from 550 nm at normal incidence toward the blue as θ grows."""
    n, d = 2.5, 55.0
    waves = np.arange(400.0, 701.0, 5.0)
    model = Pearlescent(coating=n, coating_thickness_nm=d, density=0.005, albedo=0.0, wavelengths_nm=waves)
    peaks = []
    for theta in (0.0, 40.0, 60.0):
        lobe = _inside(model, _up(theta), _up(theta, math.pi))
        peak = float(waves[np.argmax(lobe)])
        cos_t = math.sqrt(1.0 - (math.sin(math.radians(theta)) / n) ** 2)
        assert peak == pytest.approx(4.0 * n * d * cos_t, abs=12.0)
        peaks.append(peak)
    assert peaks[0] > peaks[1] > peaks[2]
