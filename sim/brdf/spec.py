"""Build BRDFs from the public sample spec (a plain dict shaped like a TOML table).

See ``shared/DESIGN.md`` ("The sample spec").  Every key is checked: unknown keys, missing
keys and out-of-range values raise :class:`sim.errors.SpecError` naming the dotted key path
and what is allowed.  Example::

    from_spec({"model": "microfacet", "distribution": "ggx", "alpha": [0.3, 0.05],
               "masking": "smith-correlated",
               "fresnel": {"conductor": {"material": "Au"}}})
"""

from __future__ import annotations

from typing import Any, Callable, Mapping

from sim.brdf.ashikhmin import AshikhminShirley
from sim.brdf.base import BRDF
from sim.brdf.lafortune import Lafortune, preset
from sim.brdf.lambertian import Lambertian
from sim.brdf.layered import Layered
from sim.brdf.microfacet import Distribution, Microfacet, cook_torrance
from sim.brdf.microsurface import Microsurface
from sim.brdf.mix import Mix
from sim.brdf.pearlescent import Pearlescent, PearlescentMC
from sim.brdf.pearlescent.params import LAYER_KEYS, layer_from_mapping
from sim.brdf.phong import BlinnPhong, Phong
from sim.brdf.specular import Mirror, SmoothGlass
from sim.brdf.thin_film import ThinFilm
from sim.errors import SimError, SpecError
from sim.fresnel import RGB_WAVELENGTHS_NM, Fresnel

_MISSING = object()


class _Table:
    """A spec table being read: tracks which keys were used so leftovers are reported."""

    def __init__(self, data: Any, path: str) -> None:
        if not isinstance(data, Mapping):
            raise SpecError(path, f"must be a table (dict); got {type(data).__name__}")
        self.data, self.path, self.used = data, path, set()

    def get(self, key: str, default: Any = _MISSING) -> Any:
        self.used.add(key)
        if key in self.data:
            return self.data[key]
        if default is _MISSING:
            raise SpecError(f"{self.path}.{key}", "is required")
        return default

    def finish(self, allowed_note: str = "") -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            allowed = ", ".join(sorted(self.used)) or "none"
            raise SpecError(f"{self.path}.{unknown[0]}", f"unknown key (allowed here: {allowed}){allowed_note}")


def _guard(path: str, build: Callable[[], BRDF | Fresnel]) -> Any:
    """Run a constructor, re-raising its parameter errors with the spec path attached."""
    try:
        return build()
    except SpecError:
        raise
    except SimError as exc:
        raise SpecError(path, str(exc)) from None


def fresnel_from_spec(spec: Any, path: str = "fresnel") -> Fresnel:
    """A :class:`Fresnel` from ``{conductor = {...}} | {dielectric = {eta}} | {schlick = {f0}} | {none = {}}``."""
    table = _Table(spec, path)
    kinds = [k for k in ("conductor", "dielectric", "schlick", "none") if k in table.data]
    if len(kinds) != 1 or len(table.data) != 1:
        raise SpecError(path, f"must hold exactly one of conductor, dielectric, schlick, none; got {sorted(table.data)}")
    kind = kinds[0]
    inner = _Table(table.get(kind), f"{path}.{kind}")
    sub = inner.path
    if kind == "conductor":
        if "material" in inner.data:
            material = inner.get("material")
            wavelengths = inner.get("wavelengths_nm", list(RGB_WAVELENGTHS_NM))
            result = _guard(f"{sub}.material", lambda: Fresnel.metal(material, wavelengths))
        else:
            n, k = inner.get("n"), inner.get("k")
            result = _guard(sub, lambda: Fresnel.conductor_nk(n, k))
    elif kind == "dielectric":
        eta = inner.get("eta")
        result = _guard(f"{sub}.eta", lambda: Fresnel.dielectric_eta(eta))
    elif kind == "schlick":
        f0 = inner.get("f0")
        result = _guard(f"{sub}.f0", lambda: Fresnel.schlick_f0(f0))
    else:
        result = Fresnel.none()
    inner.finish()
    return result


def _pair(value: Any) -> tuple[Any, Any]:
    if isinstance(value, (list, tuple)):
        if len(value) == 2:
            return value[0], value[1]
        raise ValueError(f"must be a number or a pair [x, y]; got a list of {len(value)}")
    return value, value


def _distribution(t: _Table, default: Any = _MISSING) -> Distribution:
    """``distribution``, ``alpha`` (or ``exponent`` for blinn) and ``masking`` of a table."""
    name = t.get("distribution", default)
    masking = t.get("masking", "smith-correlated")
    key = "exponent" if name == "blinn" else "alpha"
    value = t.get(key)
    try:
        px, py = _pair(value)
    except ValueError as exc:
        raise SpecError(f"{t.path}.{key}", str(exc)) from None
    return _guard(t.path, lambda: Distribution(name, px, py, masking))


def _microfacet(t: _Table) -> BRDF:
    dist = _distribution(t)
    fresnel = fresnel_from_spec(t.get("fresnel"), f"{t.path}.fresnel") if "fresnel" in t.data else None
    ks = t.get("ks", 1.0)
    return _guard(t.path, lambda: Microfacet(dist, fresnel, ks))


def _thin_film(t: _Table) -> BRDF:
    """Facets (``distribution`` default ggx, ``alpha``, ``masking``) with ``film = {eta,
    thickness_nm}`` on ``base`` (a dielectric or conductor Fresnel table), at
    ``wavelengths_nm`` (default RGB); a named metal's index is looked up at those."""
    dist = _distribution(t, "ggx")
    waves = t.get("wavelengths_nm", list(RGB_WAVELENGTHS_NM))
    waves = [float(w) for w in _guard(f"{t.path}.wavelengths_nm", lambda: ThinFilm.checked_wavelengths(waves))]
    film = _Table(t.get("film"), f"{t.path}.film")
    eta, thickness = film.get("eta"), film.get("thickness_nm")
    film.finish()
    _guard(film.path, lambda: ThinFilm.checked_film(eta, thickness))
    base_spec = t.get("base")
    inner = base_spec.get("conductor") if isinstance(base_spec, Mapping) else None
    if isinstance(inner, Mapping) and "material" in inner:
        if "wavelengths_nm" in inner and list(inner["wavelengths_nm"]) != list(waves):
            raise SpecError(f"{t.path}.base.conductor.wavelengths_nm", f"must be the film's wavelengths_nm {list(waves)} (or left out)")
        base_spec = {"conductor": {**inner, "wavelengths_nm": waves}}
    base = fresnel_from_spec(base_spec, f"{t.path}.base")
    return _guard(t.path, lambda: ThinFilm(dist, base, eta, thickness, waves))


def _cook_torrance(t: _Table) -> BRDF:
    exponent = t.get("exponent")
    fresnel = fresnel_from_spec(t.get("fresnel"), f"{t.path}.fresnel") if "fresnel" in t.data else None
    ks = t.get("ks", 1.0)
    return _guard(t.path, lambda: cook_torrance(exponent, fresnel, ks))


def _mirror(t: _Table) -> BRDF:
    fresnel = fresnel_from_spec(t.get("fresnel"), f"{t.path}.fresnel") if "fresnel" in t.data else None
    return Mirror(fresnel)


def _mix(t: _Table) -> BRDF:
    components = t.get("components")
    if not isinstance(components, (list, tuple)) or not components:
        raise SpecError(f"{t.path}.components", "must be a non-empty list of {weight, brdf} tables")
    parts = []
    for j, comp in enumerate(components):
        ct = _Table(comp, f"{t.path}.components[{j}]")
        parts.append((ct.get("weight"), from_spec(ct.get("brdf"), f"{ct.path}.brdf")))
        ct.finish()
    return _guard(f"{t.path}.components", lambda: Mix(parts))


def _layered(t: _Table) -> BRDF:
    """``coat = {eta, alpha, absorption = 0}`` over ``base = {<any sample spec>}``."""
    coat = _Table(t.get("coat"), f"{t.path}.coat")
    eta, absorption, alpha = coat.get("eta"), coat.get("absorption", 0.0), coat.get("alpha")
    try:
        alpha = _pair(alpha)
    except ValueError as exc:
        raise SpecError(f"{coat.path}.alpha", str(exc)) from None
    coat.finish()
    base = from_spec(t.get("base"), f"{t.path}.base")
    _guard(f"{t.path}.base", lambda: Layered.checked_base(base))
    return _guard(coat.path, lambda: Layered(base, eta, alpha, absorption))


def _microsurface(t: _Table) -> BRDF:
    """A ray-traced Gaussian heightfield; keys as :class:`Microsurface`'s parameters."""
    fresnel = fresnel_from_spec(t.get("fresnel"), f"{t.path}.fresnel") if "fresnel" in t.data else None
    kwargs = {key: t.get(key, default) for key, default in (
        ("rms_slope", _MISSING), ("correlation", 3.0), ("size", 512), ("seed", 0), ("rays", 1 << 16), ("kernel_deg", 2.0),
        ("incidence_nodes", None))}
    return _guard(t.path, lambda: Microsurface(fresnel=fresnel, **kwargs))


def _pearlescent(t: _Table) -> BRDF:
    """Coated platelets in a binder (:mod:`sim.brdf.pearlescent`): the keys of
    :class:`~sim.brdf.pearlescent.params.Layer`, ``preset = "guillen-2020"`` (its values,
    which the other keys override), ``wavelengths_nm`` or ``bands = 31``; ``ground_truth =
    true`` selects the Monte Carlo walk, with ``rays``, ``seed``, ``kernel_deg`` and
    ``incidence_nodes``."""
    values = {key: t.get(key) for key in (*LAYER_KEYS, "preset", "wavelengths_nm", "bands") if key in t.data}
    t.used.update((*LAYER_KEYS, "preset", "wavelengths_nm", "bands"))
    truth = t.get("ground_truth", False)
    if not isinstance(truth, bool):
        raise SpecError(f"{t.path}.ground_truth", f"must be true or false; got {truth!r}")
    walk = {key: t.get(key) for key in ("rays", "seed", "kernel_deg", "incidence_nodes") if key in t.data}
    t.used.update(("rays", "seed", "kernel_deg", "incidence_nodes"))
    if walk and not truth:
        raise SpecError(f"{t.path}.{sorted(walk)[0]}", "applies only with ground_truth = true")
    try:
        layer = layer_from_mapping(values)
        return PearlescentMC(layer, **walk) if truth else Pearlescent(layer)
    except SimError as exc:  # the messages start with the parameter's name: point at its key
        key = str(exc).split(" ", 1)[0]
        raise SpecError(f"{t.path}.{key}" if key in t.data else t.path, str(exc)) from None


def _simple(cls: type, **defaults: Any) -> Callable[[_Table], BRDF]:
    def build(t: _Table) -> BRDF:
        kwargs = {key: t.get(key, default) for key, default in defaults.items()}
        return _guard(t.path, lambda: cls(**kwargs))

    return build


_BUILDERS: dict[str, Callable[[_Table], BRDF]] = {
    "lambertian": _simple(Lambertian, albedo=_MISSING),
    "mirror": _mirror,
    "smooth-glass": _simple(SmoothGlass, eta=_MISSING),
    "phong": _simple(Phong, kd=_MISSING, ks=_MISSING, exponent=_MISSING),
    "blinn-phong": _simple(BlinnPhong, kd=_MISSING, ks=_MISSING, exponent=_MISSING),
    "cook-torrance": _cook_torrance,
    "microfacet": _microfacet,
    "ashikhmin-shirley": _simple(AshikhminShirley, rd=_MISSING, rs=_MISSING, nu=_MISSING, nv=_MISSING),
    "lafortune": _simple(Lafortune, rho_d=_MISSING, lobes=_MISSING),
    "preset": lambda t: _guard(f"{t.path}.name", lambda: preset(t.get("name"))),
    "mix": _mix,
    "layered": _layered,
    "thin-film": _thin_film,
    "microsurface": _microsurface,
    "pearlescent": _pearlescent,
}


def model_names() -> tuple[str, ...]:
    """The ``model`` values :func:`from_spec` accepts."""
    return tuple(sorted(_BUILDERS))


def from_spec(spec: Mapping[str, Any], path: str = "sample") -> BRDF:
    """Build an analytic BRDF from a sample spec table.

    Parameters
    ----------
    spec : mapping
        Must hold ``model`` (see :func:`model_names`) and that model's keys.
    path : str
        Key path used in error messages (default ``"sample"``).

    Raises
    ------
    SpecError
        Naming the key path of the first problem and the allowed values.
    """
    table = _Table(spec, path)
    model = table.get("model")
    if not isinstance(model, str):
        raise SpecError(f"{path}.model", f"must be a string, one of {', '.join(model_names())}; got {model!r}")
    if model not in _BUILDERS:
        raise SpecError(f"{path}.model", f"unknown model {model!r}; allowed: {', '.join(model_names())}")
    brdf = _BUILDERS[model](table)
    table.finish()
    return brdf
