"""Numerical stability of every model in stiff and extreme cases (issue 2).

Every model of :mod:`sim.brdf` is swept over roughness α ∈ {1e-6 … 1}, anisotropy ratio
1e-3, cosine powers up to 1e7 (1e9 where accepted), θ = 0, 89.9999° and exactly 90°, wi = wo,
wi mirrored (h = n), wi = -wo, conductors with k up to 1e4, eta = 1, eta < 1 past the
critical angle and float32 inputs.  Asserted: no NaN/Inf, f >= 0, exactly 0 below the
horizon, reciprocity to 1e-12 for ``is_reciprocal`` models, albedo <= 1 + 1e-3 for
``conserves_energy`` models; and the models that do not conserve energy are documented with
their measured maximum albedo.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.brdf import (
    AshikhminShirley, BlinnPhong, Distribution, Lafortune, Lambertian, Layered, Microfacet, Mirror, Mix, Phong,
    Microsurface, Pearlescent, PearlescentMC, SmoothGlass, ThinFilm, cook_torrance, preset,
)
from sim.brdf.microfacet import ALPHA_MIN
from sim.fresnel import Fresnel
from sim.properties import albedo, reciprocity_error

ALPHAS = (1e-6, 1e-4, 1e-3, 0.01, 0.1, 1.0)
EXPONENTS = (0.0, 1.0, 100.0, 1e4, 1e7, 1e9)
RATIO = 1e-3
MASKINGS = ("smith-separable", "smith-correlated", "v-groove")
FRESNELS = {
    "none": Fresnel.none(),
    "Au": Fresnel.metal("Au"),
    "k1e4": Fresnel.conductor_nk(0.05, 1e4),
    "k1e4-n3": Fresnel.conductor_nk(3.0, 1e4),
    "eta1": Fresnel.dielectric_eta(1.0),
    "eta1/1.5": Fresnel.dielectric_eta(1 / 1.5),
    "eta1.5": Fresnel.dielectric_eta(1.5),
    "schlick": Fresnel.schlick_f0([0.04, 0.5, 1.0]),
}


def catalog() -> list[tuple[str, object]]:
    """(id, model) for every model class over its extreme parameters."""
    models: list[tuple[str, object]] = [
        ("lambertian", Lambertian([0.0, 0.5, 1.0])),
        ("mirror", Mirror()), ("mirror-k1e4", Mirror(FRESNELS["k1e4"])),
        ("glass-1.5", SmoothGlass(1.5)), ("glass-eta1", SmoothGlass(1.0)), ("glass-1/1.5", SmoothGlass(1 / 1.5)),
    ]
    for e in EXPONENTS:
        models += [(f"phong-{e:g}", Phong(0.2, 0.8, e)), (f"blinn-phong-{e:g}", BlinnPhong(0.0, 1.0, e)),
                   (f"cook-torrance-{e:g}", cook_torrance(e)),
                   (f"ashikhmin-{e:g}", AshikhminShirley(0.3, 0.7, e, e)),
                   (f"ashikhmin-aniso-{e:g}", AshikhminShirley(0.3, 0.7, e, max(e * RATIO, 0.0))),
                   (f"lafortune-{e:g}", Lafortune(0.1, [{"cxy": -1.0, "cz": 0.99, "n": e, "rho_s": 0.9},
                                                       {"cxy": 1.0, "cz": 1.0, "n": e, "rho_s": 0.1}]))]
        for masking in MASKINGS:
            models.append((f"blinn-{masking}-{e:g}", Microfacet(Distribution("blinn", e, e, masking))))
            models.append((f"blinn-{masking}-{e:g}-aniso", Microfacet(Distribution("blinn", e, min(e / RATIO, 1e9), masking))))
    for name in ("ggx", "beckmann"):
        for a in ALPHAS:
            for masking in MASKINGS:
                models.append((f"{name}-{masking}-{a:g}", Microfacet(Distribution(name, a, a, masking))))
                models.append((f"{name}-{masking}-{a:g}-aniso",
                               Microfacet(Distribution(name, max(a * RATIO, ALPHA_MIN), a, masking))))
    for label, fresnel in FRESNELS.items():
        for a in (1e-6, 0.1, 1.0):
            models.append((f"ggx-{a:g}-F-{label}", Microfacet(Distribution("ggx", a, a), fresnel)))
        models.append((f"cook-torrance-F-{label}", cook_torrance(100.0, fresnel)))
    models.append(("alum-bronze", preset("alum-bronze")))
    models.append(("mix", Mix([(0.3, Lambertian(0.9)), (0.3, Phong(0.0, 1.0, 1e7)),
                               (0.4, Microfacet(Distribution("ggx", 1e-6, 1e-3), FRESNELS["Au"]))])))
    white = Lambertian(1.0)
    for eta in (1.0, 1.5, 1 / 1.5, 4.0):
        for a in (1e-6, 0.1, 1.0):
            models.append((f"layered-eta{eta:.3g}-{a:g}", Layered(white, eta, a)))
    models.append(("layered-absorbing-over-gold", Layered(Microfacet(Distribution("ggx", 1e-3, 1e-3), FRESNELS["Au"]),
                                                          1.5, (1e-6, 1e-3), [0.0, 1.0, 700.0])))
    for label, base in (("Au", FRESNELS["Au"]), ("k1e4", FRESNELS["k1e4"]), ("glass", FRESNELS["eta1.5"])):
        for a in (1e-6, 0.1, 1.0):
            for eta2, d in ((1.33, 300.0), (0.5, 2000.0), (2.4, 1e5)):
                models.append((f"thin-film-{label}-{a:g}-{eta2:g}-{d:g}", ThinFilm(Distribution("ggx", a, a), base, eta2, d)))
    for label, base, eta2, d in (("glass", FRESNELS["eta1.5"], 1.0, 300.0), ("eta1", FRESNELS["eta1"], 1.33, 0.0),
                                 ("eta1", FRESNELS["eta1"], 1.0, 0.0), ("eta1", FRESNELS["eta1"], 1.33, 300.0)):
        models.append((f"thin-film-degenerate-{label}-{eta2:g}-{d:g}", ThinFilm(Distribution("ggx", 0.1, 0.1), base, eta2, d)))
    for slope in (0.0, 0.3, 3.0):
        models.append((f"microsurface-{slope:g}", Microsurface(slope, size=32, rays=256, fresnel=FRESNELS["k1e4"], kernel_deg=10.0)))
    models.append(("layered-twice", Layered(Layered(Lambertian([0.9, 0.5, 0.1]), 1.3, 0.3, 0.5), 1.6, 0.01)))
    models += [
        ("pearlescent-seed", Pearlescent()),
        ("pearlescent-dense-aligned", Pearlescent(density=0.5, normal_deviation=1e-4, roughness=0.0, thickness_um=1e4,
                                                  top_roughness=1e-7)),
        ("pearlescent-rough-eta3", Pearlescent(normal_deviation=1.0, roughness=1.0, top_roughness=1.0, binder_index=3.0)),
        ("pearlescent-eta1-empty", Pearlescent(density=0.0, binder_index=1.0)),
        ("pearlescent-absorbing", Pearlescent(binder_absorption=700.0, coating=5.0, coating_k=5.0, density=1e-9)),
        ("pearlescent-mc", PearlescentMC(rays=256, kernel_deg=10.0)),
        ("pearlescent-mc-1ch", PearlescentMC(rays=256, kernel_deg=10.0, wavelengths_nm=[546.1], albedo=1.0)),
    ]
    return models


MODELS = catalog()
IDS = [m[0] for m in MODELS]


def extreme_directions() -> np.ndarray:
    """Unit directions at θ = 0, 1e-8, 1e-4, 30°, 60°, 89°, 89.9999°, exactly 90° and below."""
    rows = [[0.0, 0.0, 1.0]]
    for theta in (1e-8, 1e-4, math.radians(30), math.radians(60), math.radians(89), math.radians(89.9999)):
        for phi in (0.0, math.pi / 4, math.pi / 2, 2.0, math.pi):
            rows.append([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)])
    for phi in (0.0, math.pi / 2, 2.0):  # exactly on the horizon, and cos(π/2) = 6e-17 just above
        rows.append([math.cos(phi), math.sin(phi), 0.0])
        rows.append([math.cos(phi), math.sin(phi), math.cos(math.pi / 2)])
    rows += [[0.6, 0.0, -0.8], [0.0, 0.0, -1.0], [1e-4, 0.0, -math.sqrt(1 - 1e-8)]]
    return np.array(rows)


def extreme_pairs() -> tuple[np.ndarray, np.ndarray]:
    """All pairs of :func:`extreme_directions`, plus wi = wo, mirrored (h = n) and wi = -wo."""
    d = extreme_directions()
    wi = np.repeat(d, len(d), axis=0)
    wo = np.tile(d, (len(d), 1))
    mirrored = d * np.array([-1.0, -1.0, 1.0])
    return np.concatenate([wi, d, d, d]), np.concatenate([wo, d, mirrored, -d])


WI, WO = extreme_pairs()
BELOW = (WI[:, 2] <= 0.0) | (WO[:, 2] <= 0.0)


@pytest.mark.parametrize("model", [m for _, m in MODELS], ids=IDS)
def test_finite_nonnegative_and_zero_below_horizon(model):
    f = model.eval(WI, WO)
    assert f.shape == (WI.shape[0], model.channels) and f.dtype == np.float64
    bad = ~np.isfinite(f).all(axis=1)
    assert not bad.any(), f"non-finite at wi={WI[bad][0]}, wo={WO[bad][0]}"
    neg = (f < 0).any(axis=1)
    assert not neg.any(), f"negative at wi={WI[neg][0]}, wo={WO[neg][0]}: {f[neg][0]}"
    assert np.all(f[BELOW] == 0.0)


@pytest.mark.parametrize("model", [m for _, m in MODELS if m.is_reciprocal], ids=[i for i, m in MODELS if m.is_reciprocal])
def test_reciprocity(model):
    assert reciprocity_error(model, WI, WO) <= 1e-12


@pytest.mark.parametrize("model", [m for _, m in MODELS], ids=IDS)
def test_float32_inputs(model):
    wi32, wo32 = WI.astype(np.float32), WO.astype(np.float32)
    f = model.eval(wi32, wo32)
    assert f.dtype == np.float64 and np.isfinite(f).all() and (f >= 0).all()
    np.testing.assert_array_equal(f, model.eval(wi32.astype(np.float64), wo32.astype(np.float64)))


def test_special_values_at_the_extremes():
    n = np.array([0.0, 0.0, 1.0])
    # α = 1e-6 at the exact specular configuration: D(n) = 1/(π α²), G = 1, F = 1
    f = Microfacet(Distribution("ggx", 1e-6, 1e-6)).eval(n, n)[0]
    assert f == pytest.approx(1 / (math.pi * 1e-12) / 4, rel=1e-12)
    # Phong n = 1e7 exactly on the mirror direction: (n + 2)/2π
    wi = np.array([math.sin(1.0), 0.0, math.cos(1.0)])
    assert Phong(0.0, 1.0, 1e7).eval(wi, wi * [-1, -1, 1])[0] == pytest.approx((1e7 + 2) / (2 * math.pi), rel=1e-12)
    # eta = 1: no reflection at all; eta = 1/1.5 past the critical angle: F = 1
    g = Distribution("ggx", 0.1, 0.1)
    wi = np.array([math.sin(1.2), 0.0, math.cos(1.2)])  # 68.8° > 41.8°, h = n so wi·h = cos 68.8°
    np.testing.assert_array_equal(Microfacet(g, FRESNELS["eta1"]).eval(wi, wi * [-1, -1, 1]), [0.0])
    tir = Microfacet(g, FRESNELS["eta1/1.5"]).eval(wi, wi * [-1, -1, 1])
    np.testing.assert_allclose(tir, Microfacet(g).eval(wi, wi * [-1, -1, 1]), rtol=1e-15)
    # k = 1e4: a nearly perfect conductor
    cond = Microfacet(g, FRESNELS["k1e4"]).eval(wi, wi * [-1, -1, 1])[0] / Microfacet(g).eval(wi, wi * [-1, -1, 1])[0]
    assert 1 - 1e-4 < cond <= 1.0


# --- energy conservation --------------------------------------------------------------

ENERGY_INCIDENCES = np.array([
    [0.0, 0.0, 1.0],
    [math.sin(0.8), 0.0, math.cos(0.8)],
    [0.0, math.sin(1.4), math.cos(1.4)],
    [math.sin(math.radians(89.9999)) * math.cos(0.7), math.sin(math.radians(89.9999)) * math.sin(0.7),
     math.cos(math.radians(89.9999))],
])
CONSERVING = [(i, m) for i, m in MODELS if m.conserves_energy and not m.is_delta]

#: The Blinn distribution with Smith masking (Beckmann Λ with α = sqrt(2/(e+2)), Walter 2007
#: Sec. 5.2) is *not* flagged conserving: its max albedo over ENERGY_INCIDENCES, all at
#: θi = 89.9999°, measured here (an independent scipy dblquad over wo confirms the excess:
#: e = 1, correlated: 1.1028 at 80°, 1.3144 at 88°).
BLINN_SMITH_EXCESS = {
    ("smith-separable", 0.0): 1.344506, ("smith-correlated", 0.0): 1.772412,
    ("smith-separable", 1.0): 1.252005, ("smith-correlated", 1.0): 1.381973,
    ("smith-correlated", 100.0): 1.007426,
}


def _energy_params():
    for i, m in CONSERVING:
        yield pytest.param(m, id=i)


@pytest.mark.parametrize("masking, exponent", sorted(BLINN_SMITH_EXCESS))
def test_blinn_smith_is_flagged_and_its_excess_measured(masking, exponent):
    model = Microfacet(Distribution("blinn", exponent, exponent, masking))
    assert not model.conserves_energy
    rho = albedo(model, ENERGY_INCIDENCES, rtol=1e-5)
    assert rho.max() == pytest.approx(BLINN_SMITH_EXCESS[(masking, exponent)], rel=1e-4)


@pytest.mark.parametrize("model", list(_energy_params()))
def test_energy_conserving_models_have_albedo_at_most_one(model):
    # rtol 1e-4 is ten times finer than the 1e-3 allowance below (1e-5 cost the thick-film
    # cases 10-15 s each, their fringes resolved to no purpose)
    rho = albedo(model, ENERGY_INCIDENCES, rtol=1e-4)
    assert np.all(np.isfinite(rho)) and np.all(rho >= 0)
    assert rho.max() <= 1.0 + 1e-3, f"albedo {rho.max():.6f} > 1 at incidence {ENERGY_INCIDENCES[np.argmax(rho.max(axis=1))]}"


@pytest.mark.parametrize("model", [m for _, m in MODELS if m.is_delta], ids=[i for i, m in MODELS if m.is_delta])
def test_delta_models_reflectance_in_unit_interval(model):
    d = extreme_directions()
    r = albedo(model, d)
    assert np.all((r >= 0) & (r <= 1)) and np.all(r[d[:, 2] <= 0] == 0)


def test_non_conserving_models_are_flagged_and_measured():
    """Which models do not conserve energy, and by how much (measured with sim.properties).

    * Blinn-Phong with the (n+8)/8π normalization (Akenine-Möller et al.): an approximation;
      max albedo 1.0748 (n = 10, ks = 1, normal incidence), checked here against a 1-D quad.
    * Lafortune: fitted lobes are unconstrained (ρs per lobe up to 1e6); two unit lobes give 2.
      The 100 Ngan 2005 fits themselves stay below 0.46 (light-red-paint, 0.4541 at 78°).
    * Ashikhmin-Shirley: approximate lobe normalization (paper Sec. 3.1); measured max 0.9996
      (rs = 1, n = 1e4, normal incidence), i.e. the flag is conservative in practice.
    * Cook-Torrance (V-groove): no bound proven; measured max 1 + 3e-9 over exponents 0 … 1e9.
    """
    from scipy import integrate

    n = 10.0
    bp = BlinnPhong(0.0, 1.0, n)
    # normal incidence: wo at 2θh, dωo = 4 cosθh dωh  ->  1-D integral over θh in [0, π/4]
    ref = integrate.quad(lambda t: (n + 8) / (8 * math.pi) * math.cos(t) ** n * math.cos(2 * t)
                         * 4 * math.cos(t) * math.sin(t) * 2 * math.pi, 0, math.pi / 4, epsabs=1e-13)[0]
    got = albedo(bp, [0.0, 0.0, 1.0])[0]
    assert got == pytest.approx(ref, rel=1e-8) and got == pytest.approx(1.074777, abs=1e-6)
    two_lobes = Lafortune(0.0, [{"cxy": 1.0, "cz": 1.0, "n": 10.0, "rho_s": 1.0},
                                {"cxy": -1.0, "cz": 1.0, "n": 10.0, "rho_s": 1.0}])
    assert albedo(two_lobes, [0.0, 0.0, 1.0])[0] == pytest.approx(2.0, rel=1e-8)
    assert albedo(preset("light-red-paint"), [math.sin(1.3589), 0.0, math.cos(1.3589)]).max() == pytest.approx(0.4540, abs=1e-3)
    assert albedo(AshikhminShirley(0.0, 1.0, 1e4, 1e4), [0.0, 0.0, 1.0])[0] == pytest.approx(0.99960, abs=1e-5)
    ct = albedo(cook_torrance(1e3), np.stack([[0.0, 0.0, 1.0], [math.sin(0.99), 0.0, math.cos(0.99)]]))
    assert np.all(ct <= 1.0 + 1e-6)
    for model in (bp, two_lobes, preset("alum-bronze"), AshikhminShirley(), cook_torrance(10.0),
                  Microfacet(Distribution("ggx", 0.1, 0.1, "v-groove"))):
        assert not model.conserves_energy, model
