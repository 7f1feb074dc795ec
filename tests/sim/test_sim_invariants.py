"""Property-based tests (hypothesis) over random directions and random model parameters:
finiteness, positivity, reciprocity, zero below the horizon, broadcasting shape rules and
equivalence of chunked broadcasting with same-shape evaluation; and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import sim.brdf.base as base
from sim.brdf import (
    AshikhminShirley, BlinnPhong, Distribution, Lafortune, Lambertian, Microfacet, Mix, Phong, cook_torrance,
)
from sim.errors import DirectionError, ParameterError, SimError
from sim.fresnel import Fresnel
from sim.properties import reciprocity_error

SETTINGS = settings(max_examples=40, deadline=None)

unit = st.floats(0.0, 1.0)
log_alpha = st.floats(-6.0, 0.0).map(lambda x: 10.0 ** x)
log_exponent = st.one_of(st.just(0.0), st.floats(0.0, 9.0).map(lambda x: 10.0 ** x))
fresnels = st.one_of(
    st.just(Fresnel.none()),
    st.floats(0.01, 5.0).flatmap(lambda n: st.floats(0.0, 1e4).map(lambda k: Fresnel.conductor_nk(n, k))),
    st.floats(0.2, 4.0).map(Fresnel.dielectric_eta),
    unit.map(Fresnel.schlick_f0),
)
masks = st.sampled_from(["smith-separable", "smith-correlated", "v-groove"])


@st.composite
def microfacets(draw):
    name = draw(st.sampled_from(["ggx", "beckmann", "blinn"]))
    if name == "blinn":
        px, py = draw(log_exponent), draw(log_exponent)
    else:
        px, py = draw(log_alpha), draw(log_alpha)
    return Microfacet(Distribution(name, px, py, draw(masks)), draw(fresnels), draw(unit))


@st.composite
def phongs(draw):
    kd = draw(unit)
    ks = draw(st.floats(0.0, 1.0 - kd))
    return draw(st.sampled_from([Phong, BlinnPhong]))(kd, ks, draw(log_exponent))


models = st.one_of(
    microfacets(), phongs(),
    st.builds(lambda e, f: cook_torrance(e, f), log_exponent, fresnels),
    st.builds(AshikhminShirley, unit, unit, log_exponent, log_exponent),
    st.builds(lambda rd, a, b, n, r: Lafortune(rd, [{"cxy": a, "cz": b, "n": n, "rho_s": r}]),
              unit, st.floats(-1, 1).filter(lambda v: abs(v) > 1e-3), st.floats(-1, 1), log_exponent, st.floats(0, 10)),
    st.builds(Lambertian, unit),
)

angles = st.tuples(st.floats(0.0, math.pi), st.floats(0.0, 2 * math.pi))  # full sphere: below-horizon too


def to_dirs(pairs):
    t = np.array([p[0] for p in pairs])
    f = np.array([p[1] for p in pairs])
    return np.stack([np.sin(t) * np.cos(f), np.sin(t) * np.sin(f), np.cos(t)], axis=-1)


@SETTINGS
@given(models, st.lists(angles, min_size=1, max_size=12), st.lists(angles, min_size=1, max_size=12))
def test_random_models_and_directions(model, a, b):
    wi = to_dirs(a)[:, None, :]
    wo = to_dirs(b)[None, :, :]
    f = model.eval(wi, wo)
    assert f.shape == (len(a), len(b), model.channels)
    assert np.isfinite(f).all() and (f >= 0).all()
    below = (wi[..., 2] <= 0) | (wo[..., 2] <= 0)
    assert np.all(f[below] == 0.0)
    if model.is_reciprocal:
        assert reciprocity_error(model, wi, wo) <= 1e-12
        np.testing.assert_allclose(model.eval(wo, wi), f, rtol=1e-12, atol=0.0)  # (A, 1) x (1, B) both ways


@SETTINGS
@given(models)
def test_broadcast_rules_and_chunked_equals_same_shape(model):
    rng = np.random.default_rng(5)
    wi = rng.normal(size=(4, 1, 3))
    wo = rng.normal(size=(1, 5, 3))
    wi /= np.linalg.norm(wi, axis=-1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=-1, keepdims=True)
    wi[..., 2], wo[..., 2] = np.abs(wi[..., 2]), np.abs(wo[..., 2])
    f = model.eval(wi, wo)
    assert f.shape == (4, 5, model.channels)
    same = model.eval(np.broadcast_to(wi, (4, 5, 3)).copy(), np.broadcast_to(wo, (4, 5, 3)).copy())
    np.testing.assert_array_equal(f, same)
    old = base.CHUNK_ROWS
    try:
        base.CHUNK_ROWS = 3  # many small chunks, ragged last one
        np.testing.assert_array_equal(model.eval(wi, wo), same)
    finally:
        base.CHUNK_ROWS = old


@pytest.mark.parametrize("wi_shape, wo_shape, out", [
    ((3,), (3,), ()), ((3,), (7, 3), (7,)), ((7, 3), (3,), (7,)), ((1, 1, 3), (2, 3, 3), (2, 3)),
    ((2, 1, 4, 3), (3, 1, 3), (2, 3, 4)), ((1, 3), (6, 3), (6,))])
def test_output_shapes_nd(wi_shape, wo_shape, out):
    model = Mix([(0.5, Lambertian([0.1, 0.2, 0.3])), (0.5, Microfacet(Distribution("ggx", 0.3, 0.3)))])
    wi = np.broadcast_to(np.array([0.0, 0.6, 0.8]), wi_shape)
    wo = np.broadcast_to(np.array([0.0, -0.6, 0.8]), wo_shape)
    f = model.eval(wi, wo)
    assert f.shape == out + (3,)
    np.testing.assert_array_equal(f.reshape(-1, 3), np.broadcast_to(model.eval([0.0, 0.6, 0.8], [0.0, -0.6, 0.8]), (f.size // 3, 3)))


# --- bad input ----------------------------------------------------------------------------

MODEL = Microfacet(Distribution("ggx", 0.2, 0.2))


@pytest.mark.parametrize("wi, wo, message", [
    ([0.0, 1.0], [0.0, 0.0, 1.0], r"wi must have shape \(\.\.\., 3\); got shape \(2,\)"),
    ([0.0, 0.0, 1.0], 1.0, r"wo must have shape \(\.\.\., 3\); got shape \(\)"),
    (np.zeros((2, 3)) + [0, 0, 1], np.zeros((4, 3)) + [0, 0, 1], r"leading shapes \(2,\) and \(4,\) do not broadcast"),
    ([[0.0, 0.0, 1.0], [np.nan, 0.0, 1.0]], [0.0, 0.0, 1.0], r"wi\[1\] = \[nan, 0.0, 1.0\] is not a finite unit vector"),
    ([0.0, 0.0, 1.0], [0.0, np.inf, 0.0], r"wo\[\] = .* is not a finite unit vector"),
    ([0.0, 0.0, 1.0 + 2e-5], [0.0, 0.0, 1.0], r"length must be 1 within 1e-05; got 1.00002"),
    ([0.0, 0.0, 1.0], [[0.0, 0.6, 0.8], [0.0, 0.0, 0.0]], r"wo\[1\]"),
    (np.array(["a", "b", "c"]), [0.0, 0.0, 1.0], "real numeric array"),
    ([0.0, 0.0, 1.0 + 0j], [0.0, 0.0, 1.0], "real numeric array"),
])
def test_bad_directions(wi, wo, message):
    with pytest.raises(DirectionError, match=message):
        MODEL.eval(wi, wo)


def test_unit_tolerance_and_float32():
    ok = MODEL.eval([0.0, 0.0, 1.0 + 5e-6], [0.0, 0.0, 1.0 - 5e-6])
    assert np.isfinite(ok).all()
    rng = np.random.default_rng(2)
    w = rng.normal(size=(100, 3)).astype(np.float32)
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    assert np.abs(np.linalg.norm(w.astype(np.float64), axis=1) - 1).max() > 1e-9  # really float32-rounded
    assert np.isfinite(MODEL.eval(np.abs(w), np.abs(w[::-1]))).all()


@pytest.mark.parametrize("build, message", [
    (lambda: Distribution("ggx", -0.1, 0.1), r"alpha must lie in \[1e-07, 10\]; got -0.1"),
    (lambda: Distribution("beckmann", 0.1, 0.0), r"alpha must lie in \[1e-07, 10\]; got 0.0"),
    (lambda: Distribution("blinn", -1.0, 1.0), r"exponent must lie in \[0, 1e\+09\]"),
    (lambda: Distribution("ggx", math.nan, 0.1), "alpha must lie in"),
    (lambda: Lambertian(1.2), r"albedo must lie in \[0, 1\]; got \[1.2\]"),
    (lambda: Lambertian([0.5, -0.1]), r"albedo must lie in \[0, 1\]"),
    (lambda: Phong(0.7, 0.5, 10.0), r"kd \+ ks must be <= 1"),
    (lambda: AshikhminShirley(0.5, 1.5, 1.0, 1.0), r"rs must lie in \[0, 1\]"),
    (lambda: Mix([(0.6, Lambertian(0.5)), (0.6, Lambertian(0.5))]), r"mix weights sum to 1.2 > 1"),
    (lambda: Mix([(-0.1, Lambertian(0.5))]), r"components\[0\].weight must lie in \[0, 1\]"),
    (lambda: Mix([(0.5, Lambertian([0.1, 0.2])), (0.5, Lambertian([0.1, 0.2, 0.3]))]), "different channel counts"),
    (lambda: Microfacet(Distribution("ggx", 0.1, 0.1), scale=2.0), r"ks must lie in \[0, 1\]"),
    (lambda: Fresnel.dielectric_eta(-1.5), "eta must be finite and > 0"),
    (lambda: Fresnel.conductor_nk(0.2, -3.0), "k must be finite and >= 0"),
])
def test_bad_parameters(build, message):
    with pytest.raises(ParameterError, match=message) as info:
        build()
    assert isinstance(info.value, SimError) and isinstance(info.value, ValueError)
