"""Analytic fits: exact parameter recovery from noise-free samples, noise within the propagated σ."""

from __future__ import annotations

import math

import h5py
import numpy as np
import pytest

from _codec_cases import tabulate
from sim.brdf import Lafortune, cook_torrance
from sim.brdf.base import BRDF
from sim.brdf.microfacet import Distribution, Microfacet
from sim.fresnel import Fresnel
from tables import Table
from tables.codecs import CodecError, encode, load
from tables.metrics import sample_pairs

KD = [0.1, 0.2, 0.3]
F0 = [0.9, 0.6, 0.3]


class DiffusePlus(BRDF):
    """kd/π + a specular BRDF (the form the microfacet fits use), for building test samples."""

    def __init__(self, kd, spec):
        self.kd, self.spec, self.channels = np.asarray(kd), spec, spec.channels

    def _eval_rows(self, wi, wo, out):
        self.spec._eval_rows(wi, wo, out)
        out[(wi[:, 2] > 0) & (wo[:, 2] > 0)] += self.kd / math.pi


def _ggx(alpha):
    return DiffusePlus(KD, Microfacet(Distribution("ggx", alpha, alpha), Fresnel.schlick_f0(F0)))


def _assert_recovered(fitted: dict, truth: dict, rel=1e-3):
    for key, value in truth.items():
        assert fitted[key] == pytest.approx(value, rel=rel, abs=rel * 1e-2), key


def _truth(kd_name, kd, spec_name, spec, width_name, width, extra=None):
    t = {f"{kd_name}[{j}]": v for j, v in enumerate(kd)}
    t.update({f"{spec_name}[{j}]": v for j, v in enumerate(spec)})
    t[width_name] = width
    t.update(extra or {})
    return t


@pytest.mark.parametrize("alpha", [0.15, 0.01])  # 0.01: a near-specular lobe, dynamic range ~1e4
def test_ggx_fit_recovers_noise_free_parameters(alpha):
    enc = encode(tabulate(_ggx(alpha)), "fit", model="ggx")
    _assert_recovered(enc.parameters, _truth("kd", KD, "f0", F0, "alpha", alpha))
    assert enc.nbytes == 7 * 8


def test_cook_torrance_fit_recovers_noise_free_parameters():
    sample = DiffusePlus(KD, cook_torrance(300.0, Fresnel.schlick_f0(F0)))
    enc = encode(tabulate(sample), "fit", model="cook-torrance")
    _assert_recovered(enc.parameters, _truth("kd", KD, "f0", F0, "exponent", 300.0))


def test_lafortune_fit_recovers_noise_free_parameters():
    psi = 0.7
    sample = Lafortune([0.2, 0.3, 0.4], [{"cxy": -math.cos(psi), "cz": math.sin(psi), "n": 80.0,
                                          "rho_s": [2.0, 1.5, 1.0]}])
    enc = encode(tabulate(sample), "fit", model="lafortune")
    _assert_recovered(enc.parameters, _truth("rho_d", [0.2, 0.3, 0.4], "rho_s", [2.0, 1.5, 1.0], "n", 80.0,
                                             {"psi": psi}))


def test_noisy_fit_lies_within_the_propagated_uncertainty():
    clean = tabulate(_ggx(0.2))
    rng = np.random.default_rng(7)
    noisy = Table(clean.param, clean.values * (1.0 + 0.02 * rng.standard_normal(clean.values.shape)))
    enc = encode(noisy, "fit", model="ggx")
    truth = _truth("kd", KD, "f0", F0, "alpha", 0.2)
    for key, value in truth.items():
        sigma = enc.std[key]
        assert 0.0 < sigma < 0.05 * max(value, 0.1)
        assert abs(enc.parameters[key] - value) <= 5.0 * sigma + 1e-9, key


def test_fit_is_evaluated_as_the_model_and_round_trips(tmp_path):
    truth = _ggx(0.3)
    enc = encode(tabulate(truth), "fit", model="ggx")
    wi, wo = sample_pairs(2000, seed=4)
    assert np.allclose(enc.eval(wi, wo), truth.eval(wi, wo), rtol=1e-6)
    with h5py.File(tmp_path / "f.h5", "w") as f:
        enc.to_hdf5(f.create_group("f"))
    with h5py.File(tmp_path / "f.h5", "r") as f:
        back = load(f["f"])
    assert back.parameters == enc.parameters
    assert np.array_equal(back.decode().values, enc.decode().values)


def test_fit_rejects_unknown_models_and_metrics():
    table = tabulate(_ggx(0.3), (8, 8, 8))
    with pytest.raises(CodecError, match="unknown model"):
        encode(table, "fit", model="abc")
    with pytest.raises(CodecError, match="metric"):
        encode(table, "fit", metric="l1")
