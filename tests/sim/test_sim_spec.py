"""sim.brdf.from_spec: every model builds from a spec, the DESIGN.md examples work, and bad
specs raise SpecError naming the dotted key path and the allowed values or range."""

from __future__ import annotations

import re

import numpy as np
import pytest

from sim.brdf import (
    AshikhminShirley, BlinnPhong, Lafortune, Lambertian, Layered, Microfacet, Microsurface, Mirror, Mix, Pearlescent,
    Phong, SmoothGlass, ThinFilm,
    from_spec, model_names, preset,
)
from sim.brdf.spec import fresnel_from_spec
from sim.errors import SimError, SpecError
from sim.fresnel import CONDUCTOR, DIELECTRIC, NONE, SCHLICK

#: One valid spec per model name (the DESIGN.md examples where it gives one).
EXAMPLES = {
    "lambertian": {"model": "lambertian", "albedo": [0.8, 0.8, 0.8]},
    "mirror": {"model": "mirror", "fresnel": {"conductor": {"material": "Ag"}}},
    "smooth-glass": {"model": "smooth-glass", "eta": 1.5},
    "phong": {"model": "phong", "kd": 0.3, "ks": 0.6, "exponent": 50},
    "blinn-phong": {"model": "blinn-phong", "kd": 0.3, "ks": 0.6, "exponent": 50},
    "cook-torrance": {"model": "cook-torrance", "exponent": 100, "fresnel": {"schlick": {"f0": [0.9, 0.6, 0.3]}}},
    "microfacet": {"model": "microfacet", "distribution": "ggx", "alpha": [0.3, 0.05], "masking": "smith-correlated",
                   "fresnel": {"conductor": {"material": "Au"}}},
    "ashikhmin-shirley": {"model": "ashikhmin-shirley", "rd": 0.4, "rs": 0.1, "nu": 10, "nv": 1000},
    "lafortune": {"model": "lafortune", "rho_d": [0.1, 0.1, 0.1],
                  "lobes": [{"cxy": -0.577, "cz": 0.577, "n": 630, "rho_s": [0.3, 0.2, 0.1]}]},
    "preset": {"model": "preset", "name": "alum-bronze"},
    "mix": {"model": "mix", "components": [
        {"weight": 0.5, "brdf": {"model": "lambertian", "albedo": 0.9}},
        {"weight": 0.3, "brdf": {"model": "microfacet", "distribution": "beckmann", "alpha": 0.2}},
        {"weight": 0.2, "brdf": {"model": "phong", "kd": 0.0, "ks": 1.0, "exponent": 1e4}}]},
    "layered": {"model": "layered", "coat": {"eta": 1.5, "alpha": 0.05, "absorption": [0.0, 0.2, 0.6]},
                "base": {"model": "lambertian", "albedo": [0.8, 0.5, 0.2]}},
    "microsurface": {"model": "microsurface", "rms_slope": 0.3, "size": 64, "rays": 2048,
                     "fresnel": {"conductor": {"material": "Ag"}}},
    "thin-film": {"model": "thin-film", "distribution": "ggx", "alpha": 0.1, "film": {"eta": 1.38, "thickness_nm": 320.0},
                  "base": {"conductor": {"material": "Cu"}}},
    "pearlescent": {"model": "pearlescent", "preset": "guillen-2020", "coating_thickness_nm": 120.0},
}
TYPES = {"lambertian": Lambertian, "mirror": Mirror, "smooth-glass": SmoothGlass, "phong": Phong,
         "blinn-phong": BlinnPhong, "cook-torrance": Microfacet, "microfacet": Microfacet,
         "ashikhmin-shirley": AshikhminShirley, "lafortune": Lafortune, "preset": Lafortune, "mix": Mix,
         "layered": Layered, "thin-film": ThinFilm, "microsurface": Microsurface, "pearlescent": Pearlescent}


def test_examples_cover_every_model_name():
    assert set(EXAMPLES) == set(model_names())


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_every_model_builds_and_evaluates(name):
    brdf = from_spec(EXAMPLES[name])
    assert isinstance(brdf, TYPES[name])
    f = brdf.eval([0.3, 0.0, np.sqrt(1 - 0.09)], [[-0.3, 0.0, np.sqrt(1 - 0.09)], [0.0, 0.6, 0.8]])
    assert f.shape == (2, brdf.channels) and np.isfinite(f).all() and (f >= 0).all()


def test_design_microfacet_variants():
    ggx = from_spec({"model": "microfacet", "distribution": "ggx", "alpha": 0.2})
    assert ggx.distribution.px == ggx.distribution.py == 0.2 and ggx.distribution.masking == "smith-correlated"
    aniso = from_spec(EXAMPLES["microfacet"])
    assert (aniso.distribution.px, aniso.distribution.py) == (0.3, 0.05) and aniso.channels == 3
    blinn = from_spec({"model": "microfacet", "distribution": "blinn", "exponent": [10, 200], "masking": "v-groove"})
    assert (blinn.distribution.px, blinn.distribution.py) == (10.0, 200.0) and not blinn.conserves_energy
    ct = from_spec(EXAMPLES["cook-torrance"])
    assert ct.distribution.name == "blinn" and ct.distribution.masking == "v-groove"


def test_spec_preset_equals_preset():
    wi, wo = np.array([0.0, 0.6, 0.8]), np.array([0.0, -0.6, 0.8])
    np.testing.assert_array_equal(from_spec(EXAMPLES["preset"]).eval(wi, wo), preset("alum-bronze").eval(wi, wo))


@pytest.mark.parametrize("spec, kind", [
    ({"conductor": {"material": "Au"}}, CONDUCTOR), ({"conductor": {"n": [0.2, 0.4, 1.2], "k": [3.0, 2.5, 2.0]}}, CONDUCTOR),
    ({"dielectric": {"eta": 1.5}}, DIELECTRIC), ({"schlick": {"f0": [0.04]}}, SCHLICK), ({"none": {}}, NONE)])
def test_fresnel_specs(spec, kind):
    assert fresnel_from_spec(spec).kind == kind


@pytest.mark.parametrize("spec, path, message", [
    ({"model": "lambertian", "albedo": 0.5, "colour": 1}, "sample.colour", "unknown key"),
    ({"model": "lambertian", "albedo": 1.5}, "sample", r"albedo must lie in \[0, 1\]"),
    ({"model": "lambertian"}, "sample.albedo", "is required"),
    ({"model": "velvet"}, "sample.model", "unknown model 'velvet'; allowed: ashikhmin-shirley"),
    ({"model": "microsurface"}, "sample.rms_slope", "is required"),
    ({"model": "microsurface", "rms_slope": 0.2, "rays": 10}, "sample", r"rays must be an integer in \[256, 16777216\]"),
    ({"model": "thin-film", "alpha": 0.1, "film": {"eta": 1.38}, "base": {"dielectric": {"eta": 1.5}}},
     "sample.film.thickness_nm", "is required"),
    ({"model": "thin-film", "alpha": 0.1, "film": {"eta": 1.38, "thickness_nm": -1}, "base": {"dielectric": {"eta": 1.5}}},
     "sample.film", r"thickness_nm must lie in \[0, 100000\]"),
    ({"model": "thin-film", "alpha": 0.1, "film": {"eta": 1.38, "thickness_nm": 9}, "base": {"dielectric": {"eta": 1.5}},
      "wavelengths_nm": "red"}, "sample.wavelengths_nm", "must be a number or a list"),
    ({"model": "thin-film", "alpha": 0.1, "film": {"eta": 1.38, "thickness_nm": 100}, "base": {"schlick": {"f0": 0.5}}},
     "sample", "dielectric or conductor"),
    ({"model": "thin-film", "alpha": 0.1, "film": {"eta": 1.38, "thickness_nm": 100},
      "base": {"conductor": {"material": "Au", "wavelengths_nm": [500.0]}}}, "sample.base.conductor.wavelengths_nm", "film's"),
    ({"model": "microfacet", "distribution": "ggx"}, "sample.alpha", "is required"),
    ({"model": "layered", "base": {"model": "lambertian", "albedo": 0.5}}, "sample.coat", "is required"),
    ({"model": "layered", "coat": {"eta": 1.5, "alpha": 0.1, "tint": 1}, "base": {"model": "lambertian", "albedo": 0.5}},
     "sample.coat.tint", "unknown key"),
    ({"model": "layered", "coat": {"eta": 0.0, "alpha": 0.1}, "base": {"model": "lambertian", "albedo": 0.5}},
     "sample.coat", r"eta must lie in \[0.001, 1000\]"),
    ({"model": "layered", "coat": {"eta": 1.5, "alpha": 0.1, "absorption": -1}, "base": {"model": "lambertian", "albedo": 0.5}},
     "sample.coat", r"absorption must lie in \[0, 700\]"),
    ({"model": "layered", "coat": {"eta": 1.5, "alpha": 0.1}, "base": {"model": "mirror"}}, "sample.base", "delta"),
    ({"model": "layered", "coat": {"eta": 1.5, "alpha": 0.1}, "base": {"model": "lambertian", "albedo": 2}},
     "sample.base", r"albedo must lie in \[0, 1\]"),
    ({"model": "microfacet", "distribution": "ggx", "alpha": -0.1}, "sample", r"alpha must lie in \[1e-07, 10\]"),
    ({"model": "microfacet", "distribution": "ggx", "alpha": [0.1, 0.2, 0.3]}, "sample.alpha", "pair"),
    ({"model": "microfacet", "distribution": "gauss", "alpha": 0.1}, "sample", "distribution must be one of"),
    ({"model": "microfacet", "distribution": "ggx", "alpha": 0.1, "masking": "none"}, "sample", "masking must be one of"),
    ({"model": "microfacet", "distribution": "ggx", "alpha": 0.1, "fresnel": {"conductor": {"material": "Xx"}}},
     "sample.fresnel.conductor.material", "unknown metal"),
    ({"model": "microfacet", "distribution": "ggx", "alpha": 0.1, "fresnel": {"dielectric": {"eta": 1.5, "k": 0}}},
     "sample.fresnel.dielectric.k", "unknown key"),
    ({"model": "microfacet", "distribution": "ggx", "alpha": 0.1, "fresnel": {"dielectric": {"eta": 1.5}, "none": {}}},
     "sample.fresnel", "exactly one of"),
    ({"model": "phong", "kd": 0.6, "ks": 0.6, "exponent": 10}, "sample", r"kd \+ ks must be <= 1"),
    ({"model": "phong", "kd": 0.1, "ks": 0.6, "exponent": -1}, "sample", r"exponent must lie in \[0, 1e\+09\]"),
    ({"model": "mix", "components": [{"weight": 0.7, "brdf": {"model": "lambertian", "albedo": 0.5}},
                                     {"weight": 0.6, "brdf": {"model": "lambertian", "albedo": 0.5}}]},
     "sample.components", r"weights sum to 1.3 > 1"),
    ({"model": "mix", "components": [{"weight": 0.5, "brdf": {"model": "lambertian", "albedo": 0.5}, "w": 1}]},
     "sample.components[0].w", "unknown key"),
    ({"model": "mix", "components": [{"weight": 0.5, "brdf": {"model": "mirror"}}]}, "sample.components", "delta"),
    ({"model": "mix", "components": [{"weight": 1.5, "brdf": {"model": "lambertian", "albedo": 0.5}}]},
     "sample.components", r"components\[0\].weight must lie in \[0, 1\]"),
    ({"model": "mix", "components": [{"weight": 0.5, "brdf": {"model": "lambertian", "albedo": 2}}]},
     "sample.components[0].brdf", r"albedo must lie in \[0, 1\]"),
    ({"model": "lafortune", "rho_d": 0.1, "lobes": [{"cxy": 0, "cz": 0, "n": 1, "rho_s": 1}]}, "sample", "must not both be 0"),
    ({"model": "preset", "name": "alum-bronz"}, "sample.name", r"close matches: \['alum-bronze'\]"),
    ({"model": "ashikhmin-shirley", "rd": 0.4, "rs": 0.1, "nu": -1, "nv": 1}, "sample", r"nu must lie in \[0"),
    ("lambertian", "sample", "must be a table"),
])
def test_bad_specs_name_the_key_and_range(spec, path, message):
    with pytest.raises(SpecError, match=message) as info:
        from_spec(spec)
    assert info.value.path == path
    assert str(info.value).startswith(path + ":")
    assert isinstance(info.value, SimError) and isinstance(info.value, ValueError)


@pytest.mark.parametrize("spec, key", [
    ({"model": ["x"]}, "sample.model"),
    ({"model": "microfacet", "distribution": ["ggx"], "alpha": 0.1}, "distribution"),
    ({"model": "microfacet", "distribution": "ggx", "alpha": 0.1, "masking": ["v"]}, "masking"),
    ({"model": "microfacet", "distribution": "ggx", "alpha": 0.1, "fresnel": {"conductor": {"material": ["Au"]}}}, "material"),
    ({"model": "microfacet", "distribution": "ggx", "alpha": 0.1,
      "fresnel": {"conductor": {"material": "Au", "wavelengths_nm": "abc"}}}, "wavelengths_nm"),
    ({"model": "lafortune", "rho_d": 0.1, "lobes": [1]}, "lobes[0]"),
])
def test_malformed_values_raise_spec_errors_naming_the_key(spec, key):
    from sim.errors import SpecError

    with pytest.raises(SpecError, match=re.escape(key)):
        from_spec(spec)


def test_mix_of_empty_direction_arrays_is_empty():
    mix = from_spec({"model": "mix", "components": [{"weight": 0.5, "brdf": {"model": "lambertian", "albedo": 0.5}}]})
    assert mix.eval(np.zeros((0, 3)), np.zeros((0, 3))).shape == (0, 1)
