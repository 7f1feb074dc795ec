"""Renderer: a Lambertian sphere against the analytic image; environment lighting; EXR out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.brdf import Lambertian
from tables.metrics import psnr
from tables.render import (
    environment_directions, read_image, render_environment, render_point_light, sphere_hits, write_image,
)


def test_lambertian_sphere_under_a_point_light_matches_rho_over_pi_cos_e():
    rho = np.array([0.8, 0.5, 0.2])
    light = np.array([1.5, -2.0, 4.0])
    size = 48
    img = render_point_light(Lambertian(rho), size, light, intensity=3.0)
    # Independent geometry: pixel centres, normals, cosθ and 1/d² by hand.
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    x, y = np.meshgrid(c, -c)
    inside = x * x + y * y < 1.0
    n = np.stack([x, y, np.sqrt(np.clip(1.0 - x * x - y * y, 0.0, None))], axis=-1)
    d = light - n
    dist2 = np.sum(d * d, axis=-1)
    cos = np.clip(np.sum(n * d, axis=-1) / np.sqrt(dist2), 0.0, None)
    irradiance = 3.0 * cos / dist2
    expected = np.where(inside[..., None], rho / math.pi * irradiance[..., None], 0.0)
    assert np.allclose(img, expected, rtol=1e-12, atol=1e-15)
    assert img.shape == (size, size, 3) and img.max() > 0.0


def test_lambertian_sphere_in_a_uniform_environment_has_radiance_rho():
    env = np.ones((32, 64, 3))
    img = render_environment(Lambertian([0.5, 0.5, 0.5]), env, size=24)
    inside, _ = sphere_hits(24)
    # L = ρ/π ∫ cosθ dω = ρ; the midpoint rule over texels is accurate to ~1 % at this size.
    assert np.allclose(img[inside], 0.5, rtol=0.02)
    assert np.all(img[~inside] == 0.0)


def test_environment_texel_solid_angles_sum_to_four_pi():
    _, d_omega = environment_directions(16, 32)
    assert d_omega.sum() == pytest.approx(4.0 * math.pi, rel=2e-3)


def test_images_round_trip_through_openexr(tmp_path):
    img = render_point_light(Lambertian([0.3, 0.6, 0.9]), 16)
    write_image(tmp_path / "s.exr", img)
    back = read_image(tmp_path / "s.exr")
    assert back.shape == img.shape
    assert np.allclose(back, img, rtol=1e-6, atol=1e-12)
    assert psnr(img, back) > 100.0
