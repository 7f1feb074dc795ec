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
    assert set(same) == {"cos_rel_rmse", "log_rmse", "max_rel_error", "albedo_error", "hemi_rel_rmse",
                         "pairs_90", "concentrated", "lobe_rel_rmse"}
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


# -- errors over the whole hemispheres, their concentration, and the lobe estimate (issue 13) --

def _gold(alpha: float):
    from sim.brdf import from_spec

    return from_spec({"model": "microfacet", "distribution": "ggx", "alpha": alpha,
                      "fresnel": {"conductor": {"material": "Au"}}})


def test_lobe_pair_weights_estimate_one_and_are_zero_below_the_horizon():
    from tables.metrics import lobe_pairs

    wi, wo, weight = lobe_pairs(1 << 18, seed=3)
    assert abs(weight.mean() - 1.0) < 0.01
    assert np.all(weight[wo[:, 2] <= 0.0] == 0.0) and np.all(weight >= 0.0) and np.all(np.isfinite(weight))
    assert np.allclose(np.linalg.norm(wi, axis=1), 1.0) and np.allclose(np.linalg.norm(wo, axis=1), 1.0)


def test_lobe_estimate_agrees_with_many_uniform_pairs_on_a_smooth_difference():
    from tables.metrics import hemisphere_pairs, lobe_rel_rmse

    ref, test = _gold(0.5), _gold(0.6)
    num = den = 0.0
    for seed in range(4):  # 4M uniform pairs (0.2371 with 16M)
        wi, wo = hemisphere_pairs(1 << 20, 100 + seed)
        f, g = ref.eval(wi, wo), test.eval(wi, wo)
        num += float(np.sum(wi[:, 2:3] ** 2 * (g - f) ** 2))
        den += float(np.sum(wi[:, 2:3] ** 2 * f * f))
    assert lobe_rel_rmse(ref, test, 1 << 16, seed=0) == pytest.approx((num / den) ** 0.5, rel=0.02)


def test_lobe_estimate_of_a_spike_matches_sixteen_million_uniform_pairs():
    from tables.metrics import lobe_rel_rmse

    # Reference: 0.4572, from 16 x 2^20 uniform hemisphere pairs (seeds 100-115); 4M uniform
    # pairs still scatter by several percent here, 64K by +-15 %.
    assert lobe_rel_rmse(_gold(0.02), _gold(0.03), 1 << 16, seed=0) == pytest.approx(0.4572, rel=0.02)


def test_a_spike_makes_uniform_pairs_unreliable_and_the_lobe_estimate_stays_within_ten_percent():
    from tables.metrics import compare

    ref, test = _gold(0.02), _gold(0.03)
    runs = [compare(ref, test, n=1 << 15, seed=s, albedo=False) for s in range(4)]
    lobe = [r["lobe_rel_rmse"] for r in runs]
    assert max(lobe) / min(lobe) < 1.1
    assert all(r["concentrated"] == 1.0 and 0.0 < r["pairs_90"] < 0.01 for r in runs)
    smooth = compare(_gold(0.5), _gold(0.6), n=1 << 15, seed=0, albedo=False)
    assert smooth["concentrated"] == 0.0 and smooth["pairs_90"] > 0.05


def test_error_concentration_counts_the_pairs_that_carry_the_error():
    from tables.metrics import error_concentration

    f = np.ones((100, 3))
    g = f.copy()
    assert error_concentration(f, g, np.ones(100)) == 0
    g[:3] += 10.0  # three pairs carry it all
    g[3:] += 0.01
    assert error_concentration(f, g, np.ones(100)) == 3
    g = f + 0.5  # spread evenly: 90 of 100
    assert error_concentration(f, g, np.ones(100)) == 90
