"""Error metrics against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.brdf import Distribution, Lambertian, Microfacet
from tables.metrics import (
    albedo_error, compare, cosine_weighted_rel_rmse, image_error, image_rmse, log_rmse, max_relative_error, psnr,
    sample_pairs,
)


def test_cosine_weighted_rel_rmse_by_hand():
    f = np.array([[1.0], [2.0]])
    g = np.array([[1.5], [2.0]])
    cos_i = np.array([1.0, 0.5])
    # num = sqrt((1·0.5)² + 0) = 0.5; den = sqrt(1² + (0.5·2)²) = sqrt(2)
    assert cosine_weighted_rel_rmse(f, g, cos_i) == pytest.approx(0.5 / math.sqrt(2.0), rel=1e-15)
    assert cosine_weighted_rel_rmse(f, f, cos_i) == 0.0
    assert cosine_weighted_rel_rmse(np.zeros((2, 1)), np.zeros((2, 1)), cos_i) == 0.0


def test_log_rmse_by_hand():
    e = math.e
    f = np.array([0.0, e - 1.0])
    g = np.array([e - 1.0, e * e - 1.0])
    assert log_rmse(f, g, eps=1.0) == pytest.approx(1.0, rel=1e-14)  # ln(g+1) - ln(f+1) = 1 everywhere
    assert log_rmse(f, f) == 0.0


def test_max_relative_error_by_hand():
    f = np.array([1.0, 0.0, 4.0])
    g = np.array([1.1, 0.0005, 2.0])
    assert max_relative_error(f, g, floor=1e-3) == pytest.approx(0.5)  # 0.1, 0.0005/0.001, 2/4


def test_albedo_error_of_two_lambertians_is_the_albedo_difference():
    assert albedo_error(Lambertian(0.5), Lambertian(0.3)) == pytest.approx(0.2, abs=1e-12)


def test_image_rmse_and_psnr_by_hand():
    a = np.zeros((4, 4, 3))
    a[0, 0, 0] = 1.0
    b = a + 0.1
    assert image_rmse(a, b) == pytest.approx(0.1)
    assert psnr(a, b) == pytest.approx(20.0)  # 20 log10(1 / 0.1)
    assert psnr(a, a) == math.inf
    with pytest.raises(ValueError, match="shape"):
        image_rmse(a, b[:2])


def test_sample_pairs_cover_the_80_degree_caps_uniformly():
    wi, wo = sample_pairs(20000, seed=5)
    assert np.allclose(np.linalg.norm(wi, axis=1), 1.0) and np.allclose(np.linalg.norm(wo, axis=1), 1.0)
    c80 = math.cos(math.radians(80.0))
    assert wi[:, 2].min() >= c80 and wo[:, 2].min() >= c80
    assert wi[:, 2].mean() == pytest.approx(0.5 * (1.0 + c80), abs=0.01)  # uniform in solid angle


def test_compare_reports_every_metric_and_zero_for_identical_models():
    m = Microfacet(Distribution("ggx", 0.3, 0.3))
    same = compare(m, m, n=2000)
    assert set(same) == {"cos_rel_rmse", "log_rmse", "max_rel_error", "albedo_error"}
    assert all(v == 0.0 for v in same.values())
    other = compare(m, Lambertian(0.5), n=2000, albedo=False)
    assert other["cos_rel_rmse"] > 0.1 and "albedo_error" not in other


def test_image_error_of_a_model_against_itself_and_a_darker_one():
    m = Microfacet(Distribution("ggx", 0.3, 0.3))
    same = image_error(m, m, size=16)
    assert same == {"image_rmse": 0.0, "psnr_db": math.inf}
    # a Lambertian at half the albedo: the image halves, so RMSE = RMS(image)/2 and PSNR is finite
    full, half = Lambertian(0.8), Lambertian(0.4)
    err = image_error(full, half, size=16)
    from tables.render import render_point_light

    img = render_point_light(full, size=16)
    assert err["image_rmse"] == pytest.approx(0.5 * np.sqrt(np.mean(img ** 2)), rel=1e-12)
    assert err["psnr_db"] == pytest.approx(20 * math.log10(img.max() / err["image_rmse"]), rel=1e-12)
