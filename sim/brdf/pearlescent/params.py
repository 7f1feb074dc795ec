"""The pearlescent layer's parameters, validated, and the tables both evaluators share.

Parameters follow A. Guillén et al., "A General Framework for Pearlescent Materials", ACM
TOG 39(6), 2020 (Sec. 4 and Table 1 of the seed's example pigment): platelet ``density``,
``coating_thickness_nm``, ``normal_deviation``, platelet ``roughness``, ``substrate`` index
with its ``substrate_thickness_nm`` and ``substrate_deviation_nm``, and the base's
``albedo``; the binder adds its index, absorption, thickness and top roughness.

Units and meanings here:

* ``density`` is the platelets' volume fraction (0.02 = 2 %).  With platelets of
  thickness t_p = 2 d_coat + d̄_sub, their area per unit volume is ρA = density / t_p, so a
  binder of thickness H holds a vertical platelet optical depth τ_p = density · H / t_p
  (0.02 · 40 µm / 0.74 µm = 1.08 for the preset).
* ``normal_deviation`` and ``roughness`` are Beckmann widths α (the RMS of tan θ of the
  normals): the platelets' normals about the surface normal, and the facets of a platelet's
  faces about its own normal (0.05: an RMS tilt of 2.9°).
* The extinction of the medium along a direction d is σ_t(d) = ρA E_m[|d·m|] (the
  platelets' mean projected area; Guillén et al. Sec. 4, as for any medium of oriented
  flat scatterers), m distributed as Beckmann(``normal_deviation``).  In the vertical:
  σ_t(d) / |d_z| = ρA ĉ(|d_z|), ĉ(μ) = E_m[|d·m|] / μ, which is 1 for aligned platelets
  at every angle (a platelet's projected area and the path through a layer scale as μ and
  1/μ).  ĉ is computed by Gauss-Laguerre quadrature over tan²θm = α² t, t ~ Exp(1), with
  the azimuthal mean E_φ|a cos φ + b| = |b| (|b| >= a) or (2/π)(b asin(b/a) + sqrt(a² - b²)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.brdf.base import broadcast_channels, channel_array, common_channels, scalar_param
from sim.brdf.pearlescent.stack import platelet_rt, tio2_index
from sim.errors import ParameterError
from sim.fresnel import RGB_WAVELENGTHS_NM

#: Allowed ranges (inclusive) of the scalar parameters, in the units of their names.
RANGES: dict[str, tuple[float, float]] = {
    "density": (0.0, 0.5),
    "coating_thickness_nm": (0.0, 1000.0),
    "coating_k": (0.0, 5.0),
    "normal_deviation": (1e-4, 1.0),
    "roughness": (0.0, 1.0),
    "substrate_index": (1.0, 4.0),
    "substrate_thickness_nm": (1.0, 1e5),
    "substrate_deviation_nm": (0.0, 1e5),
    "binder_index": (1.0, 3.0),
    "thickness_um": (0.01, 1e4),
    "top_roughness": (1e-7, 1.0),
}
#: Range of a constant coating index (the coating ``"TiO2"`` is dispersive instead).
COATING_INDEX_RANGE = (1.0, 5.0)
#: Wavelength range in nm of the channels.
WAVELENGTH_RANGE_NM = (300.0, 2500.0)
#: The 31 bands of a spectral measurement: 400-700 nm every 10 nm.
BANDS_31 = tuple(float(w) for w in np.linspace(400.0, 700.0, 31))
#: cos θ nodes of the platelet tables (uniform in cos θ in the binder).
TABLE_NODES = 513
#: Gauss-Laguerre nodes of the orientation average ĉ(μ).
ORIENTATION_NODES = 32

#: The seed lecture's example pigment (Guillén et al. 2020): a TiO2-coated mica.
PRESETS: dict[str, dict[str, Any]] = {
    "guillen-2020": dict(density=0.02, coating="TiO2", coating_thickness_nm=90.0, normal_deviation=0.05,
                         roughness=0.02, substrate_index=1.56, substrate_thickness_nm=560.4,
                         substrate_deviation_nm=179.3, albedo=0.6),
}


def mean_projection(mu: ArrayLike, alpha: float) -> NDArray[np.float64]:
    """E_m[|d·m|] for directions of cosine ``mu`` and Beckmann(α) normals m, ``(...) -> (...)``."""
    mu = np.clip(np.asarray(mu, dtype=np.float64), 0.0, 1.0)
    t, w = np.polynomial.laguerre.laggauss(ORIENTATION_NODES)
    tan_m = alpha * np.sqrt(t)
    cos_m, sin_m = 1.0 / np.sqrt(1.0 + tan_m**2), tan_m / np.sqrt(1.0 + tan_m**2)
    a = np.sqrt(1.0 - mu * mu)[..., None] * sin_m
    b = mu[..., None] * cos_m
    with np.errstate(invalid="ignore", divide="ignore"):
        inner = (2.0 / math.pi) * (b * np.arcsin(np.clip(b / a, -1.0, 1.0)) + np.sqrt(np.maximum(a * a - b * b, 0.0)))
    return np.sum(np.where(b >= a, b, inner) * w, axis=-1)


def wavelengths_from(wavelengths_nm: ArrayLike | None, bands: int | None) -> NDArray[np.float64]:
    """The channels' wavelengths: ``wavelengths_nm`` as given, ``bands = 31`` (400-700 nm every 10 nm),
    ``bands = 3`` or neither (RGB primaries)."""
    if bands is not None:
        if wavelengths_nm is not None:
            raise ParameterError("give either wavelengths_nm or bands, not both")
        if bands not in (3, 31) or isinstance(bands, bool):
            raise ParameterError(f"bands must be 3 (RGB primaries) or 31 (400-700 nm every 10 nm); got {bands!r}")
        return np.array(RGB_WAVELENGTHS_NM if bands == 3 else BANDS_31)
    return channel_array("wavelengths_nm", RGB_WAVELENGTHS_NM if wavelengths_nm is None else wavelengths_nm,
                         *WAVELENGTH_RANGE_NM)


@dataclass(frozen=True, eq=False)
class Layer:
    """Validated parameters of a pearlescent layer and its platelet tables.

    Parameters
    ----------
    density : float
        Platelet volume fraction in [0, 0.5].
    coating : {"TiO2"} or float
        Coating index: dispersive rutile (DeVore 1951) or a constant in [1, 5].
    coating_k : float
        Extinction coefficient k of the coating in [0, 5] (Fe2O3 absorbs: k ~ 0.1-1 in the blue).
    coating_thickness_nm : float
        Each face's coating thickness in nm, [0, 1000] (0: bare substrate platelets).
    normal_deviation : float
        Beckmann width of the platelets' orientation about the normal, [1e-4, 1].
    roughness : float
        Beckmann width of each platelet's facets about its own normal, [0, 1].
    substrate_index : float
        Substrate index in [1, 4] (mica: 1.56).
    substrate_thickness_nm, substrate_deviation_nm : float
        Mean in [1, 1e5] and standard deviation in [0, 1e5] of the substrate thickness, nm.
    albedo : float or array_like
        The diffuse base's albedo per channel (or one value), in [0, 1].
    binder_index : float
        Binder index relative to the outside, [1, 3].
    binder_absorption : float or array_like
        Binder absorption optical depth at normal incidence (σ_a H) per channel, [0, 700].
    thickness_um : float
        Binder thickness H in µm, [0.01, 1e4].
    top_roughness : float
        GGX α of the binder's top interface, [1e-7, 1] (1e-7: smooth).
    wavelengths_nm : array_like
        The channels' wavelengths in nm, in [300, 2500].

    Raises
    ------
    ParameterError
        Naming the parameter and its range.
    """

    density: float = 0.02
    coating: str | float = "TiO2"
    coating_k: float = 0.0
    coating_thickness_nm: float = 90.0
    normal_deviation: float = 0.05
    roughness: float = 0.02
    substrate_index: float = 1.56
    substrate_thickness_nm: float = 560.4
    substrate_deviation_nm: float = 179.3
    albedo: ArrayLike = 0.6
    binder_index: float = 1.5
    binder_absorption: ArrayLike = 0.0
    thickness_um: float = 40.0
    top_roughness: float = 0.01
    wavelengths_nm: ArrayLike = RGB_WAVELENGTHS_NM
    tables: dict[str, NDArray] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name, (lo, hi) in RANGES.items():
            object.__setattr__(self, name, scalar_param(name, getattr(self, name), lo, hi))
        if isinstance(self.coating, str):
            if self.coating != "TiO2":
                raise ParameterError(f"coating must be \"TiO2\" or a constant index in {list(COATING_INDEX_RANGE)}; got {self.coating!r}")
        else:
            object.__setattr__(self, "coating", scalar_param("coating", self.coating, *COATING_INDEX_RANGE))
        waves = channel_array("wavelengths_nm", self.wavelengths_nm, *WAVELENGTH_RANGE_NM)
        albedo = channel_array("albedo", self.albedo, 0.0, 1.0)
        tau = channel_array("binder_absorption", self.binder_absorption, 0.0, 700.0)
        channels = common_channels([("wavelengths_nm", waves), ("albedo", albedo), ("binder_absorption", tau)])
        if waves.size != channels:
            raise ParameterError(f"wavelengths_nm must give one wavelength per channel ({channels}); got {waves.tolist()}")
        object.__setattr__(self, "wavelengths_nm", tuple(float(w) for w in waves))
        object.__setattr__(self, "albedo", broadcast_channels(albedo, channels))
        object.__setattr__(self, "binder_absorption", broadcast_channels(tau, channels))
        object.__setattr__(self, "tables", self._tables())

    @classmethod
    def from_preset(cls, name: str, **overrides: Any) -> "Layer":
        """The named preset (:data:`PRESETS`) with ``overrides``."""
        if name not in PRESETS:
            raise ParameterError(f"unknown pearlescent preset {name!r}; known: {', '.join(sorted(PRESETS))}")
        return cls(**{**PRESETS[name], **overrides})

    @property
    def channels(self) -> int:
        return len(self.wavelengths_nm)

    def coating_index(self) -> NDArray[np.complex128]:
        """The coating's n + ik per channel, (C,)."""
        n = tio2_index(self.wavelengths_nm) if self.coating == "TiO2" else np.full(self.channels, float(self.coating))
        return n + 1j * self.coating_k

    @property
    def platelet_nm(self) -> float:
        """Mean platelet thickness t_p = 2 d_coat + d̄_sub in nm."""
        return 2.0 * self.coating_thickness_nm + self.substrate_thickness_nm

    @property
    def optical_depth(self) -> float:
        """Vertical platelet optical depth τ_p = density · H / t_p (dimensionless)."""
        return self.density * self.thickness_um * 1e3 / self.platelet_nm

    @property
    def facet_alpha(self) -> float:
        """Beckmann width of the reflecting facets' normals about the surface normal,
        sqrt(normal_deviation² + roughness²): slopes add, so their variances do (exact for
        small slopes)."""
        return math.hypot(self.normal_deviation, self.roughness)

    def _tables(self) -> dict[str, NDArray]:
        """mu (M,), reflectance and transmittance of a platelet (M, C), and ĉ(mu) (M,)."""
        mu = np.linspace(0.0, 1.0, TABLE_NODES)
        r, t = platelet_rt(mu, self.wavelengths_nm, self.binder_index, self.coating_index(), self.coating_thickness_nm,
                           self.substrate_index, self.substrate_thickness_nm, self.substrate_deviation_nm)
        proj = mean_projection(mu, self.normal_deviation)
        c_hat = proj / np.maximum(mu, 1e-12)
        return {"mu": mu, "R": np.ascontiguousarray(r), "T": np.ascontiguousarray(t), "projection": proj, "c_hat": c_hat}


#: The keyword parameters of :class:`Layer` (the spec keys of ``model = "pearlescent"``).
LAYER_KEYS: tuple[str, ...] = tuple(f.name for f in fields(Layer) if f.init and f.name != "wavelengths_nm")


def layer_from_mapping(values: Mapping[str, Any]) -> Layer:
    """A :class:`Layer` from keyword values, with ``preset`` and ``bands`` resolved."""
    values = dict(values)
    name = values.pop("preset", None)
    waves = wavelengths_from(values.pop("wavelengths_nm", None), values.pop("bands", None))
    if name is not None:
        return Layer.from_preset(name, wavelengths_nm=waves, **values)
    return Layer(wavelengths_nm=waves, **values)


__all__ = ["Layer", "LAYER_KEYS", "PRESETS", "RANGES", "BANDS_31", "mean_projection", "wavelengths_from", "layer_from_mapping"]
