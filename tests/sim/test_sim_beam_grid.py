"""sim.brdf.beam_grid: a ray-traced sample answered from one beam per incidence."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.brdf import Microsurface, from_spec
from sim.errors import ParameterError, SpecError
from sim.geometry import rotate_about_normal

SMALL = {"rms_slope": 0.4, "size": 64, "rays": 4096}


def _dir(theta_deg, phi_deg):
    t, p = math.radians(theta_deg), math.radians(phi_deg)
    return np.array([math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)])


@pytest.fixture(scope="module")
def gridded():
    return Microsurface(**SMALL, incidence_nodes=4)


def test_at_its_nodes_the_grid_is_the_folded_beam_estimate(gridded):
    direct = Microsurface(**SMALL)
    theta_i = math.degrees(gridded.grid.theta_i[2])
    wi = _dir(theta_i, 0.0)
    for theta_o, phi in ((20.0, 30.0), (55.0, 170.0), (70.0, 0.0)):
        expect = 0.5 * (direct.eval(wi, _dir(theta_o, phi)) + direct.eval(wi, _dir(theta_o, -phi)))
        np.testing.assert_allclose(gridded.eval(wi, _dir(theta_o, phi)), expect, rtol=1e-9)


def test_isotropic_mirror_symmetric_and_zero_below_the_horizon(gridded):
    rng = np.random.default_rng(2)
    v = rng.normal(size=(400, 3))
    v[:, 2] = np.abs(v[:, 2])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    wi, wo = v[:200], v[200:]
    f = gridded.eval(wi, wo)
    turn = 1.234
    np.testing.assert_allclose(gridded.eval(rotate_about_normal(wi, turn), rotate_about_normal(wo, turn)), f,
                               rtol=1e-9, atol=1e-12)
    flip = np.array([1.0, -1.0, 1.0])
    np.testing.assert_allclose(gridded.eval(wi * flip, wo * flip), f, rtol=1e-9, atol=1e-12)
    assert np.all(np.isfinite(f)) and np.all(f >= 0)
    below = wo * np.array([1.0, 1.0, -1.0])
    assert np.all(gridded.eval(wi, below) == 0.0)
    assert gridded.eval(wi.reshape(20, 10, 3), wo.reshape(20, 10, 3)).shape == (20, 10, 1)
    assert gridded.is_isotropic and not Microsurface(**SMALL).is_isotropic


def test_the_noise_falls_as_one_over_the_root_of_the_rays():
    wi, wo = _dir(30.0, 0.0)[None].repeat(64, 0), np.stack([_dir(t, p) for t in (10, 30, 50, 70)
                                                            for p in range(0, 360, 23)])
    coarse = Microsurface(**SMALL, incidence_nodes=3)
    fine = Microsurface(**{**SMALL, "rays": 4 * SMALL["rays"]}, incidence_nodes=3)
    ratio = np.median(fine.grid.noise(wi, wo) / np.maximum(coarse.grid.noise(wi, wo), 1e-300))
    assert 0.4 < ratio < 0.6
    f, err = Microsurface(**SMALL).estimate(_dir(30.0, 0.0), wo)
    assert np.all(err >= 0) and np.all(err[f > 0] <= f[f > 0] * (1 + 1e-12))  # one ray in the kernel: err = f


@pytest.mark.parametrize("nodes", [1, 0, 2000, 3.5, True])
def test_bad_incidence_nodes_are_refused(nodes):
    with pytest.raises(ParameterError, match="incidence_nodes"):
        Microsurface(**SMALL, incidence_nodes=nodes)


def test_the_spec_key():
    assert from_spec({"model": "microsurface", **SMALL, "incidence_nodes": 3}).grid.beams == 3
    with pytest.raises(SpecError, match="incidence_nodes"):
        from_spec({"model": "microsurface", **SMALL, "incidence_nodes": -1})


def test_near_the_horizon_the_grid_holds_its_last_exit_node(gridded):
    wi = _dir(0.0, 0.0)
    last = gridded.eval(wi, _dir(89.0, 40.0))
    for theta_o in (89.5, 89.95, 89.9999):
        np.testing.assert_allclose(gridded.eval(wi, _dir(theta_o, 40.0)), last, rtol=1e-6)


def test_the_plane_of_incidence_keeps_its_own_noise():
    """Δφ = 0 and π are their own mirror: nothing is averaged there, so the noise is the beam's."""
    sample = Microsurface(**SMALL, incidence_nodes=2)
    wi = _dir(0.0, 0.0)
    wo = _dir(30.0, 0.0)
    _, err = Microsurface(**SMALL).estimate(wi, wo[None])
    np.testing.assert_allclose(sample.grid.noise(wi[None], wo[None]), err, rtol=1e-9)
