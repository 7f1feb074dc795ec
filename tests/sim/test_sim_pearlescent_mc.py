"""The pearlescent ground truth (sim.brdf.pearlescent.monte_carlo): furnace, limits, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.brdf import Lambertian, Layered
from sim.brdf.pearlescent import Layer, Pearlescent, PearlescentMC
from sim.errors import ParameterError
from sim.properties import albedo

RAYS = 1 << 15


def _up(theta_deg: float, phi: float = 0.0) -> np.ndarray:
    t = math.radians(theta_deg)
    return np.array([math.sin(t) * math.cos(phi), math.sin(t) * math.sin(phi), math.cos(t)])


def _hemisphere(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    z, phi = rng.uniform(0.0, 1.0, n), rng.uniform(0.0, 2.0 * math.pi, n)
    s = np.sqrt(1.0 - z * z)
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=-1)


def _escaped(model: PearlescentMC, wi: np.ndarray) -> np.ndarray:
    """What the beam carried out, per channel (the estimate's albedo before the kernel)."""
    return model.beam(wi).weights.sum(axis=0) / model.rays


@pytest.mark.parametrize("theta", [0.0, 50.0, 80.0])
def test_furnace_within_the_noise(theta):
    """Clear binder and platelets over a white base: the top's albedo plus what escaped is
    1 - (E[F] - E_top), E_top <= E[F] the masking's share, within a few standard errors."""
    model = PearlescentMC(Layer.from_preset("guillen-2020", albedo=1.0), rays=RAYS)
    wi = _up(theta)
    weights = model.beam(wi).weights
    out = weights.sum(axis=0) / model.rays
    sigma = weights.std(axis=0) / math.sqrt(model.rays)
    total = albedo(model.coat.coat, wi[None], rtol=1e-6)[0] + out
    assert np.all(total <= 1.0 + 4 * sigma) and np.all(total >= 0.985 - 4 * sigma)
    assert model.lost_fraction(wi) < 1e-3


def test_deterministic_and_cached():
    a = PearlescentMC(rays=RAYS, seed=3)
    b = PearlescentMC(rays=RAYS, seed=3)
    wo = _hemisphere(64)
    np.testing.assert_array_equal(a.eval(_up(30), wo), b.eval(_up(30), wo))
    assert a.beam(_up(30)) is a.beam(_up(30))
    assert not np.array_equal(PearlescentMC(rays=RAYS, seed=4).eval(_up(30), wo), a.eval(_up(30), wo))


def test_no_platelets_is_the_binder_over_the_base():
    """density 0: the clear binder over a Lambertian base, all interreflections: f - f_top =
    (Layered's base term) / (1 - a U), U the internal diffuse reflectance (0.596, η = 1.5)."""
    a = 0.8
    model = PearlescentMC(Layer(density=0.0, albedo=a, top_roughness=1e-4), rays=1 << 17, kernel_deg=6.0)
    layered = Layered(Lambertian(a), 1.5, 1e-4)
    wi, wo = _up(20.0), np.array([_up(t, 2.0) for t in (0.0, 20.0, 35.0, 50.0)])
    expected = np.repeat((layered.eval(wi, wo) - layered.coat.eval(wi, wo)) / (1 - a * 0.596), 3, axis=1)
    got = model.eval(wi, wo) - model.coat.coat.eval(wi, wo)
    np.testing.assert_allclose(got, expected, rtol=0.06)
    assert np.all(model.noise(wi, wo) < 0.03 * expected)


def test_agrees_with_the_fast_model_within_its_stated_error():
    """The fast model's light from below the top against the walk's, cosine-weighted over
    the hemisphere at 40°: within 12 % (measured 7 %, bench/bench_pearlescent.py)."""
    layer = Layer.from_preset("guillen-2020")
    truth, fast = PearlescentMC(layer, rays=1 << 17), Pearlescent(layer)
    wi, wo = _up(40.0), _hemisphere(2048)
    top = fast.coat.coat.eval(wi, wo)
    g, f = (truth.eval(wi, wo) - top) * wo[:, 2:], (fast.eval(wi, wo) - top) * wo[:, 2:]
    assert math.sqrt(np.sum((f - g) ** 2) / np.sum(g * g)) < 0.12
    np.testing.assert_allclose(f.mean(axis=0), g.mean(axis=0), rtol=0.03)  # the albedos


def test_below_horizon_and_bad_input():
    model = PearlescentMC(rays=RAYS)
    assert model.eval(_up(30), [0.0, 0.6, -0.8]).tolist() == [0.0, 0.0, 0.0]
    assert model.eval([1.0, 0.0, 0.0], _up(30)).tolist() == [0.0, 0.0, 0.0]
    assert model.noise(_up(30), np.array([_up(10), _up(60)])).shape == (2, 3)
    for kwargs, key in ((dict(rays=10), "rays"), (dict(seed=-1), "seed"), (dict(kernel_deg=0.0), "kernel_deg"),
                        (dict(density=2.0), "density")):
        with pytest.raises(ParameterError, match=key):
            PearlescentMC(**kwargs)


def test_reported_noise_is_the_spread_over_seeds():
    wi = _up(40.0)
    wo = np.array([_up(t, p) for t in (10.0, 30.0, 40.0, 60.0) for p in (0.5, math.pi)])
    values = np.array([PearlescentMC(rays=1 << 14, seed=s).eval(wi, wo) for s in range(12)])
    reported = PearlescentMC(rays=1 << 14, seed=0).noise(wi, wo)
    ratio = np.mean(values.std(axis=0, ddof=1)) / np.mean(reported)
    assert 0.7 < ratio < 1.4


def test_incidence_nodes_answer_every_query_from_one_beam_per_theta():
    """The BeamGrid of main's section 3: an isotropic layer from n beams; at a node's own
    θi the grid agrees with the direct beam within the noise, and the top is added exactly."""
    grid = PearlescentMC(rays=1 << 14, kernel_deg=4.0, incidence_nodes=4)  # θi nodes 0, 29.7, 59.3, 89°
    direct = PearlescentMC(rays=1 << 14, kernel_deg=4.0)
    t = math.radians(89.0 / 3.0)
    wi = np.array([math.sin(t) * math.cos(1.0), math.sin(t) * math.sin(1.0), math.cos(t)])
    wo = np.array([_up(10.0, 2.0), _up(30.0, 1.0 + math.pi), _up(50.0, 0.3)])
    g, d = grid.eval(wi, wo), direct.eval(wi, wo)
    sigma = direct.noise(wi, wo)
    assert np.all(np.abs(g - d) < 4 * sigma + 0.03 * d)
    assert grid.grid.beams == 4 and grid.noise(wi, wo).shape == (3, 3)
    spec = _up(29.667, 1.0 + math.pi)
    assert grid.eval(wi, spec)[0] > 10.0  # the top's sharp highlight, not smeared by the 1° grid
