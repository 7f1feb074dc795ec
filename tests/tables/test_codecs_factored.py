"""Factored microfacet codec: known factors recovered, storage, invariants and bad input."""

from __future__ import annotations

import functools
import math

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from _codec_cases import tabulate
from sim.brdf import from_spec
from sim.brdf.base import BRDF
from tables import halfdiff3
from tables.codecs import CodecError, CodecFormatError, FitError, encode, load
from tables.codecs._factored_fit import FitData, FitOptions
from tables.codecs._factored_polish import fit_factors
from tables.codecs._factored_kernels import angles_of, node_angles
from tables.codecs.factored import (
    FactoredBRDF, factored_from_brdf, factored_from_readings, fit_samples, readings_from_log,
)
from tables.metrics import cosine_weighted_rel_rmse, sample_pairs
from tables.store import new_batch

GGX_AU = {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "masking": "smith-separable",
          "fresnel": {"conductor": {"material": "Au"}}}
NODES = (64, 32, 32, 32)


@functools.lru_cache(maxsize=None)
def ggx_au() -> BRDF:
    return from_spec(GGX_AU)


@functools.lru_cache(maxsize=None)
def ggx_fit(**kw) -> FactoredBRDF:
    return factored_from_brdf(ggx_au(), samples=1 << 15, nodes=NODES, **kw)


def _error(truth: BRDF, test: BRDF, n: int = 1 << 14) -> float:
    wi, wo = sample_pairs(n, seed=99)
    return cosine_weighted_rel_rmse(truth.eval(wi, wo), test.eval(wi, wo), wi[:, 2])


def _row(theta: np.ndarray) -> np.ndarray:
    """Unit directions at polar angles θ (φ = 0): (n, 3)."""
    return np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=-1)


def _shape_error(fitted: np.ndarray, truth: np.ndarray) -> float:
    """Largest relative difference of two curves, each normalized at its first point."""
    return float(np.max(np.abs(fitted / fitted[0] - truth / truth[0]) / (truth / truth[0])))


# ----------------------------------------------------------------- known factors
def test_ggx_conductor_comes_back_as_its_d_f_and_g():
    """A separable-Smith GGX gold: D(θh), F(θd) per channel and G1 on both sides to 1 %."""
    enc, model = ggx_fit(), ggx_au()
    fac = enc.factors
    dist, fresnel = model.distribution, model.fresnel
    th = node_angles(NODES[0], fac.warp[0, 0])
    th = th[th < math.radians(60.0)]  # where D is above 1e-2 of its peak
    d_true = dist.D(_row(th))
    for c in range(3):
        assert _shape_error(fac.tables[0][0, c, : th.size], d_true) < 0.01, f"D, channel {c}"
    td = node_angles(NODES[1], 1.0)
    td = td[td < math.radians(75.0)]
    f_true = fresnel.evaluate(np.cos(td))
    for c in range(3):
        assert _shape_error(fac.tables[1][0, c, : td.size], f_true[:, c]) < 0.01, f"F, channel {c}"
    tg = node_angles(NODES[2], 1.0)
    tg = tg[tg < math.radians(80.0)]
    g_true = dist.G1(_row(tg))
    for kind in (2, 3):
        assert _shape_error(fac.tables[kind][0, 0, : tg.size], g_true) < 0.01, f"table {kind}"
    assert np.all(fac.rho_d < 1e-3)
    assert _error(model, enc) < 0.01
    assert enc.residual["all"] < 0.01


def test_fit_reports_residual_by_region_and_float16_storage():
    enc = ggx_fit()
    assert set(enc.residual) >= {"all", "specular (θh < 10°)", "grazing (θi or θo ≥ 70°)"}
    assert all(0.0 <= v < 0.05 for v in enc.residual.values())
    assert enc.params["precision"] == "float16"  # the auto precision: float16 changes f < 0.1 %


def test_bytes_count_every_stored_number_at_its_precision():
    enc = ggx_fit()
    lobes, c = 1, 3
    numbers16 = c * NODES[0] + c * NODES[1] + NODES[2] + NODES[3] + c + 5 * lobes  # tables, ρd, warps, stretch
    assert enc.nbytes == 2 * numbers16 + 4 * lobes * c  # + the float32 amplitudes
    wide = FactoredBRDF(enc.factors, "float32", params=enc.params)
    assert wide.nbytes == 4 * numbers16 + 4 * lobes * c


def test_reciprocal_model_is_exactly_reciprocal_and_smaller():
    enc = factored_from_brdf(ggx_au(), samples=1 << 14, nodes=NODES, reciprocal=True, iterations=8)
    wi, wo = sample_pairs(4096, seed=3)
    assert np.array_equal(enc.eval(wi, wo), enc.eval(wo, wi))
    assert enc.is_reciprocal and enc.nbytes < ggx_fit().nbytes
    assert _error(ggx_au(), enc) < 0.02


def test_two_lobes_fit_a_clear_coat_that_one_lobe_does_not():
    coat = from_spec({"model": "mix", "components": [
        {"weight": 0.5, "brdf": {"model": "microfacet", "distribution": "ggx", "alpha": 0.05,
                                 "fresnel": {"dielectric": {"eta": 1.5}}}},
        {"weight": 0.5, "brdf": {"model": "microfacet", "distribution": "ggx", "alpha": 0.4,
                                 "fresnel": {"conductor": {"material": "Cu"}}}}]})
    kw = {"samples": 1 << 14, "nodes": (64, 16, 16, 16), "iterations": 10, "polish": 10}
    one = factored_from_brdf(coat, **kw)
    two = factored_from_brdf(coat, lobes=2, **kw)
    e1, e2 = _error(coat, one), _error(coat, two)
    assert e2 < 0.5 * e1 and e2 < 0.03, (e1, e2)
    assert two.factors.warp[0, 0] != two.factors.warp[1, 0]  # each lobe its own θh warp


def test_restarts_keep_the_fit_closest_to_the_sample_on_validation_pairs():
    """K fits on independent sample sets; the one kept has the least validation error."""
    kw = {"samples": 1 << 12, "nodes": (24, 12, 12, 12), "iterations": 4, "polish": 2, "precision": "float32"}
    best = factored_from_brdf(ggx_au(), restarts=3, seed=5, **kw)
    errors = best.params["validation"]
    assert best.params["restarts"] == 3 and len(errors) == 3
    chosen = factored_from_brdf(ggx_au(), seed=5 + int(np.argmin(errors)), **kw)
    wi, wo = sample_pairs(512, seed=1)
    np.testing.assert_array_equal(best.eval(wi, wo), chosen.eval(wi, wo))  # the same fit, chosen
    assert "validation" not in chosen.params  # one fit: nothing to choose
    with pytest.raises(CodecError, match="restarts"):
        factored_from_brdf(ggx_au(), restarts=0, **kw)


# ----------------------------------------------------------------- storage
def test_hdf5_round_trip_through_load(tmp_path):
    enc = ggx_fit()
    with h5py.File(tmp_path / "f.h5", "w") as f:
        enc.to_hdf5(f.create_group("g"))
    with h5py.File(tmp_path / "f.h5", "r") as f:
        back = load(f["g"])
    assert isinstance(back, FactoredBRDF) and back.nbytes == enc.nbytes
    wi, wo = sample_pairs(2048, seed=5)
    assert np.array_equal(back.eval(wi, wo), enc.eval(wi, wo))
    assert back.residual == enc.residual


def test_encode_registry_from_a_table_and_decode(tmp_path):
    table = tabulate(ggx_au(), (24, 24, 24))
    enc = encode(table, "factored", samples=1 << 13, nodes=(32, 16, 16, 16), iterations=6)
    assert enc.encode_seconds > 0.0 and enc.param is table.param
    assert _error(ggx_au(), enc) < 0.05
    dec = enc.decode()
    assert dec.values.shape == table.values.shape
    with h5py.File(tmp_path / "t.h5", "w") as f:
        enc.to_hdf5(f.create_group("g"))
        back = load(f["g"])
        assert back.param.shape == table.param.shape
    with pytest.raises(CodecError, match="decode needs a parameterization"):
        factored_from_brdf(ggx_au(), samples=1 << 12, nodes=8, iterations=2).decode()
    assert enc.decode(halfdiff3(4, 4, 4)).values.shape == (4, 4, 4, 3)


def test_corrupt_group_is_refused(tmp_path):
    enc = ggx_fit()
    with h5py.File(tmp_path / "bad.h5", "w") as f:
        enc.to_hdf5(f.create_group("neg"))
        d = f["neg/D"]
        d[0, 0, 3] = -1.0
        enc.to_hdf5(f.create_group("shape"))
        del f["shape/warp"]
        f["shape/warp"] = np.ones((2, 4), dtype=np.float16)
        enc.to_hdf5(f.create_group("nan"))
        f["nan/F"][0, 0, 0] = np.nan
        enc.to_hdf5(f.create_group("missing"))
        del f["missing/Gp"]
    with h5py.File(tmp_path / "bad.h5", "r") as f:
        with pytest.raises(CodecFormatError, match="D holds a negative"):
            load(f["neg"])
        with pytest.raises(CodecFormatError, match="warp must have shape"):
            load(f["shape"])
        with pytest.raises(CodecFormatError, match="F holds a negative or non-finite"):
            load(f["nan"])
        with pytest.raises(CodecFormatError, match="missing dataset 'Gp'"):
            load(f["missing"])


# ----------------------------------------------------------------- readings
def test_fit_from_a_campaign_log():
    rng = np.random.default_rng(1)
    n = 6000
    pose = np.stack([rng.uniform(0, 1.3, n), rng.uniform(0, 2 * math.pi, n),
                     rng.uniform(0, 1.3, n), rng.uniform(0, 2 * math.pi, n)], axis=-1)
    from sim.geometry import spherical_to_cartesian

    wi, wo = spherical_to_cartesian(pose[:, 0], pose[:, 1]), spherical_to_cartesian(pose[:, 2], pose[:, 3])
    value = ggx_au().eval(wi, wo)
    rows = new_batch(n, 3, commanded=pose, actual=pose, value=value)
    rows["flags"][:100] = 1  # saturated: dropped
    rows["value"][:100] = 1e9
    wi_l, wo_l, f_l = readings_from_log(rows)
    assert wi_l.shape == (n - 100, 3)
    enc = factored_from_readings(wi_l, wo_l, f_l, nodes=(48, 16, 16, 16), iterations=10)
    assert _error(ggx_au(), enc) < 0.03


# ----------------------------------------------------------------- invariants
@settings(max_examples=40)
@given(st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)), min_size=2, max_size=2),
       st.floats(0.0, 1e-9))
def test_eval_is_finite_non_negative_and_zero_below_horizon(vecs, tiny):
    enc = ggx_fit()
    w = np.array(vecs, dtype=np.float64)
    norms = np.linalg.norm(w, axis=1)
    w = np.where(norms[:, None] > 1e-3, w / np.maximum(norms, 1e-300)[:, None], [[0.0, 0.0, 1.0]])
    grazing = np.array([math.sqrt(1.0 - tiny * tiny), 0.0, tiny])  # within 1e-9 of the horizon
    for wi, wo in ((w[0], w[1]), (grazing, w[1]), (grazing, grazing[[1, 0, 2]])):
        f = enc.eval(wi, wo)
        assert f.shape == (3,) and np.all(np.isfinite(f)) and np.all(f >= 0.0)
        if wi[2] <= 0.0 or wo[2] <= 0.0:
            assert np.all(f == 0.0)


def test_n_dimensional_input_broadcasts():
    enc = ggx_fit()
    wi, wo = sample_pairs(24, seed=2)
    out = enc.eval(wi.reshape(2, 3, 4, 3), wo[:4])
    assert out.shape == (2, 3, 4, 3)
    assert np.array_equal(out[1, 2], enc.eval(wi.reshape(2, 3, 4, 3)[1, 2], wo[:4]))


def test_extreme_values_fit_or_fail_typed():
    """A 1e12 spike every 97 readings: a finite model or a FitError, never NaN factors;
    1e300 is refused up front (its square overflows)."""
    wi, wo, weight = fit_samples(4096, seed=4)
    f = ggx_au().eval(wi, wo)
    f[::97] = 1e12
    try:
        enc = factored_from_readings(wi, wo, f, weight, nodes=16, iterations=4, polish=4)
    except FitError:
        pass
    else:
        assert all(np.all(np.isfinite(t)) for t in enc.factors.tables)
        assert np.all(np.isfinite(enc.eval(wi, wo)))
    f[5] = 1e300
    with pytest.raises(CodecError, match=r"f\[5\].*above 1e\+100"):
        factored_from_readings(wi, wo, f, weight)


# ----------------------------------------------------------------- bad input
def test_bad_readings_and_options_are_typed_errors():
    wi, wo = sample_pairs(256, seed=1)
    f = np.ones((256, 3))
    bad = f.copy()
    bad[17, 1] = np.nan
    with pytest.raises(CodecError, match=r"f\[17\].*non-finite"):
        factored_from_readings(wi, wo, bad)
    bad[17, 1] = -1.0
    with pytest.raises(CodecError, match=r"f\[17\]"):
        factored_from_readings(wi, wo, bad)
    with pytest.raises(CodecError, match="rows"):
        factored_from_readings(wi, wo[:10], f)
    with pytest.raises(CodecError, match="wi"):
        factored_from_readings(wi * 2.0, wo, f)
    with pytest.raises(FitError, match="only 10 readings"):
        factored_from_readings(wi[:10], wo[:10], f[:10])
    for kw, what in (({"nodes": 1}, "nodes"), ({"lobes": 0}, "lobes"), ({"colour": 1}, "unknown"),
                     ({"warp_h": 3.0}, "warp_h"), ({"eps": -1.0}, "eps"), ({"precision": "int8"}, "precision")):
        with pytest.raises(CodecError, match=what):
            factored_from_readings(wi, wo, f, **kw)
    with pytest.raises(CodecError, match="tables.Table"):
        encode(ggx_au(), "factored")


def test_a_factor_going_negative_or_non_finite_is_a_fit_error(monkeypatch):
    import tables.codecs._factored_fit as fit

    wi, wo, weight = fit_samples(2048, seed=6)
    data = FitData(angles_of(wi, wo), ggx_au().eval(wi, wo), weight * wi[:, 2] ** 2)
    monkeypatch.setattr(fit, "nnls", lambda a, b, maxiter=None: (np.full(a.shape[1], np.nan), 0.0))
    with pytest.raises(FitError, match="non-finite"):
        fit_factors(data, FitOptions(nodes=(8, 8, 8, 8), iterations=2))
    monkeypatch.setattr(fit, "nnls", lambda a, b, maxiter=None: (-np.ones(a.shape[1]), 0.0))
    with pytest.raises(FitError, match="factor D went non-finite or negative"):
        fit_factors(data, FitOptions(nodes=(8, 8, 8, 8), iterations=2))


def test_a_diverging_fit_is_a_fit_error(monkeypatch):
    import tables.codecs._factored_fit as fit

    wi, wo, weight = fit_samples(2048, seed=6)
    data = FitData(angles_of(wi, wo), ggx_au().eval(wi, wo), weight * wi[:, 2] ** 2)
    real = fit.update_table

    def blow_up(data, fac, W, table, active, smooth, values):  # a solver that overshoots x1000
        real(data, fac, W, table, active, smooth, values)
        fac.tables[table] *= 1e3

    monkeypatch.setattr(fit, "update_table", blow_up)
    with pytest.raises(FitError, match="diverged"):
        fit_factors(data, FitOptions(nodes=(8, 8, 8, 8), iterations=3))


def test_factored_codec_in_a_gonio_study(tmp_path):
    """The study sweep takes the codec by name: one row (no interpolation method), bytes, error."""
    from gonio.study import run_study

    codec = {"codec": "factored", "nodes": [16, 8, 8, 8], "samples": 4096, "iterations": 3, "polish": 3}
    result = run_study({"sample": "gold-ggx", "out": str(tmp_path), "resolutions": [4], "plans": ["reduced"],
                        "integration_s": [0.01], "codecs": [codec], "methods": ["linear", "nearest"],
                        "queries": 1000})
    rows = [r for r in result.rows if r["codec"].startswith("factored")]
    assert len(rows) == 1 and rows[0]["method"] == "-"
    assert 0 < rows[0]["bytes"] < 1000 and 0.0 < rows[0]["cos_rel_rmse"] < 1.0
