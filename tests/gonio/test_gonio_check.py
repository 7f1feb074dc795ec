"""``gonio check``: the report's cases, its judgement, and its exit status."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gonio.cli import main
from gonio.commands import check
from sim.brdf import Distribution, Lambertian, Microfacet
from sim.brdf.base import BRDF


class Broken(BRDF):
    """A model that breaks every rule the report checks."""

    channels = 1

    def _eval_rows(self, wi, wo, out):
        out[:, 0] = wi[:, 0] - 0.5 * wo[:, 1]  # negative and not reciprocal
        out[: min(1, out.shape[0]), 0] = math.nan


class Hot(Lambertian):
    """Claims energy conservation with an albedo of 1.2."""

    def __init__(self):
        super().__init__(1.0)
        self._value = self._value * 1.2


def test_direction_set_holds_the_stiff_pairs():
    wi, wo = check.direction_pairs()
    assert np.allclose(np.linalg.norm(wi, axis=1), 1.0) and np.allclose(np.linalg.norm(wo, axis=1), 1.0)
    pairs = {(tuple(a), tuple(b)) for a, b in zip(np.round(wi, 12), np.round(wo, 12))}
    assert ((0.0, 0.0, 1.0), (0.0, 0.0, 1.0)) in pairs  # wi = wo at the normal
    assert ((1.0, 0.0, 0.0), (-1.0, 0.0, 0.0)) in pairs  # grazing, mirrored
    assert np.any(np.all(np.isclose(wi, -wo), axis=1))  # wi = -wo
    assert np.any(wi[:, 2] == 0.0)  # exactly 90°
    assert np.any(np.isclose(np.degrees(np.arccos(np.clip(wi[:, 2], -1, 1))), 89.9999, atol=1e-6))


def test_a_healthy_stiff_model_passes():
    row = check.check_case("ggx a=1e-4", Microfacet(Distribution("ggx", 1e-4, 1e-4)), *check.direction_pairs())
    assert row.failures == []
    assert row.nan_inf == 0 and row.min_value >= 0.0 and row.reciprocity <= 1e-12
    assert row.max_albedo <= 1.0 + 1e-3 and row.f32_path == 0.0


def test_a_broken_model_fails_on_every_count():
    row = check.check_case("broken", Broken(), *check.direction_pairs())
    text = "; ".join(row.failures)
    assert "NaN/Inf" in text and "negative" in text and "reciprocity" in text
    hot = check.check_case("hot", Hot(), *check.direction_pairs())
    assert any("albedo" in f for f in hot.failures)


@pytest.mark.parametrize("cases,status", [([("lambertian", Lambertian(0.5))], 0),
                                          ([("lambertian", Lambertian(0.5)), ("broken", Broken())], 1)])
def test_exit_status_follows_the_failures(monkeypatch, capsys, cases, status):
    monkeypatch.setattr(check, "model_cases", lambda: cases)
    assert main(["check", "--models-only"]) == status
    out = capsys.readouterr().out
    assert "nan/inf" in out and "recip" in out and "max albedo" in out and "f32 vs f64" in out
    assert ("FAIL" in out) == bool(status)


def test_the_catalog_covers_the_stiff_parameters():
    names = [n for n, _ in check.model_cases()]
    for alpha in check.ALPHAS:
        assert any(f"a={alpha:g}" in n for n in names)
    assert any("1e+07" in n for n in names) and any("k=1e4" in n for n in names)
    assert any("eta=1/1.5" in n for n in names) and any("eta=1" == n.split()[-1] for n in names)
    assert any("aniso" in n for n in names)


def test_a_codec_that_multiplies_its_source_albedo_fails(monkeypatch, capsys):
    """Issue 17: the check passed a low-rank codec at 12.2 against a source of 0.97."""
    source = Lambertian(0.08)
    ok = check.check_case("fine codec", Lambertian(0.1), *check.direction_pairs(), codec=True, source=source)
    hot = check.check_case("hot codec", Lambertian(0.8), *check.direction_pairs(), codec=True, source=source)
    assert ok.failures == [] and math.isclose(ok.albedo_change, 0.1 / 0.08, rel_tol=1e-3)
    assert math.isclose(hot.albedo_change, 10.0, rel_tol=1e-3)
    assert any("albedo x10 of its source's" in f for f in hot.failures)
    dark = check.check_case("dark codec", Lambertian(0.001), *check.direction_pairs(), codec=True, source=source)
    assert dark.failures == []  # below ALBEDO_FLOOR both: no energy to lose
    monkeypatch.setattr(check, "model_cases", lambda: [])
    monkeypatch.setattr(check, "codec_cases", lambda: [("hot codec", Lambertian(0.8), source)])
    assert main(["check"]) == 1
    out = capsys.readouterr().out
    assert "albedo x" in out and "10.000" in out and "FAIL" in out
