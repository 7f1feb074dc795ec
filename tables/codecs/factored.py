"""Factored codec: a non-parametric microfacet model of tabulated 1-D factors.

Per channel c (Bagher, Snyder & Nowrouzezahrai 2016, "A Non-Parametric Factor Microfacet
Model for Isotropic BRDFs", ACM TOG 35(5), Eq. 1, with a detector-side masking table,
several lobes and an elliptical D):

    f_c(wi, wo) = ρd_c/π + Σ_l D_lc(θh') F_lc(θd) G_l(θi) G'_l(θo) / (4 cosθi cosθo),
    θh' = θh sqrt(cos²ψ + sin²ψ / s_l²)

with ψ the azimuth of wi about h from the plane of n and h and s_l a fitted stretch per
lobe (s = 1 is Bagher's isotropic D(θh); the RGL clear coats fit s ≈ 2: their lobes are
about twice as wide across that plane as in it).  Each factor is a table on nodes uniform
in u = (θ/(π/2))^p, linear in u; θh takes the square-root warp (p = 1/2, as Bagher et al.
2016 and the MERL layout) or a lobe-adapted p (``warp_h="auto"``: a quarter of the nodes
within two half-widths of the peak, so a sharp lobe gets its nodes).  G' is a table of
its own unless ``reciprocal``: measured data are not reciprocal, and with G' ≠ G the model
is not either.  Several lobes (``lobes=2``: a clear coat over a base) are fitted one after
the other.  Not built: the 2-D D(θh, φh) of anisotropic data.

Fitting (:mod:`._factored_fit`): weighted alternating non-negative least squares in a
relative-error (``eps``) or the cosine-weighted L2 (``eps=inf``) space with a smoothness
prior, then a joint Levenberg-Marquardt polish; from a :class:`tables.Table`
(:func:`encode_factored`), from any BRDF (:func:`factored_from_brdf`) or from scattered
readings (:func:`factored_from_readings`, :func:`readings_from_log` for a campaign's log).
The fit reports its residual by region in ``params["residual"]``.

Storage: every number is a dataset and counts in :attr:`FactoredBRDF.nbytes`, at the
precision stored: the factor tables normalized to a largest node of 1 per lobe (and
channel) in ``float16`` or ``float32``, ρd, the warp exponents and stretches in the same
precision, and one float32 amplitude per lobe and channel.  ``precision="auto"`` takes
float16 when it changes f by less than 0.1 % (cosine-weighted relative RMSE on the fit
samples).  ``eval`` evaluates exactly what is stored (one numba kernel, no grid lookup).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, replace
from typing import Any

import h5py
import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.brdf.base import BRDF, as_directions
from sim.errors import DirectionError
from tables.codecs._factored_fit import KINDS, FitData, FitOptions, Factors, model_values
from tables.codecs._factored_polish import fit_factors
from tables.codecs._factored_kernels import angles_of, factored_rows, fit_samples
from tables.codecs.base import EncodedTable, node_directions, read_array, table_like, write_array
from tables.codecs.errors import CodecError, CodecFormatError
from tables.h5tables import read_param, write_param
from tables.metrics import THETA_MAX, cosine_weighted_rel_rmse
from tables.param import Parameterization
from tables.precision import DEFAULT_DTYPE
from tables.table import Table

PRECISIONS = {"float16": np.float16, "float32": np.float32}
#: ``precision="auto"`` keeps float16 when it moves f by less than this (cos-weighted rel. RMSE).
FLOAT16_TOLERANCE = 1e-3
#: Largest reading accepted (1/sr): squares of the fit's weighted sums stay finite.
F_LIMIT = 1e100


def _quantized(factors: Factors, dtype: type) -> tuple[dict[str, NDArray], Factors]:
    """The stored arrays of ``factors`` at ``dtype`` and the factors they decode to.

    Each table row (lobe, channel) is divided by its largest node; the product of the
    maxima per lobe and channel is the float32 ``amplitude`` (L, C), folded into D on decode.
    """
    lobes, channels = factors.lobes, factors.rho_d.size
    kinds = KINDS[:3] if factors.reciprocal else KINDS
    amplitude = np.ones((lobes, channels))
    stored = {}
    for kind, tab in zip(kinds, factors.tables):
        top = tab.max(axis=2, keepdims=True)
        top = np.where(top > 0.0, top, 1.0)
        stored[kind] = (tab / top).astype(dtype)
        amplitude *= np.broadcast_to(top[:, :, 0], (lobes, channels))
    stored["amplitude"] = amplitude.astype(np.float32)
    if not np.all(np.isfinite(stored["amplitude"])) or not np.all(np.isfinite(factors.rho_d.astype(dtype))):
        raise CodecError(f"a lobe amplitude or ρd is beyond {np.dtype(dtype).name} / float32 range: "
                         f"{amplitude.max():.3g}, {factors.rho_d.max():.3g}")
    stored["rho_d"] = factors.rho_d.astype(dtype)
    stored["warp"] = factors.warp.astype(dtype)
    return stored, _decoded(stored, factors.reciprocal)


def _decoded(stored: dict[str, NDArray], reciprocal: bool) -> Factors:
    """Factors (float64, amplitude folded into a per-channel D) from the stored arrays."""
    amp = np.asarray(stored["amplitude"], dtype=np.float64)
    d = np.asarray(stored["D"], dtype=np.float64)
    d = np.broadcast_to(d, (amp.shape[0], amp.shape[1], d.shape[2])) * amp[:, :, None]
    tables = [np.ascontiguousarray(d)] + [np.asarray(stored[k], dtype=np.float64) for k in KINDS[1:3]]
    tables.append(tables[2] if reciprocal else np.asarray(stored["Gp"], dtype=np.float64))
    return Factors(np.asarray(stored["rho_d"], dtype=np.float64), tables,
                   np.asarray(stored["warp"], dtype=np.float64), reciprocal)


class FactoredBRDF(EncodedTable):
    """The factored model as a BRDF that stores itself (the :class:`EncodedTable` contract).

    Parameters
    ----------
    factors : Factors
        Fitted tables (see :mod:`._factored_fit`).
    precision : {"float16", "float32"}
        Storage precision of the tables; ``eval`` uses the stored (rounded) values.
    param : Parameterization, optional
        The grid of the table it was encoded from (what :meth:`decode` fills by default);
        None when fitted from a BRDF or from readings.
    params : dict, optional
        Fit settings and report (JSON-serializable; stored as an attribute).
    """

    codec = "factored"

    def __init__(self, factors: Factors, precision: str = "float32", param: Parameterization | None = None,
                 params: dict[str, Any] | None = None) -> None:
        if precision not in PRECISIONS:
            raise CodecError(f"precision must be one of {sorted(PRECISIONS)}; got {precision!r}")
        self.param, self.channels, self.method = param, int(factors.rho_d.size), "-"
        self.params = {**(params or {}), "precision": precision}
        self.encode_seconds = float("nan")
        self._decoded: Table | None = None
        self._nbytes: int | None = None
        self._stored, self.factors = _quantized(factors, PRECISIONS[precision])
        self.is_reciprocal = factors.reciprocal

    def __repr__(self) -> str:
        return (f"FactoredBRDF(lobes={self.factors.lobes}, nodes={[t.shape[2] for t in self.factors.tables]}, "
                f"{self.params['precision']}, nbytes={self.nbytes})")

    @property
    def residual(self) -> dict[str, float]:
        """The fit's cosine-weighted relative RMS residual by region (on its own samples)."""
        return dict(self.params.get("residual", {}))

    # ------------------------------------------------------------------ storage
    def to_hdf5(self, group: h5py.Group) -> None:
        """Write into an (empty) HDF5 group; :func:`tables.codecs.load` reads it back."""
        group.attrs["codec"] = self.codec
        group.attrs["codec_params"] = json.dumps(self.params)
        group.attrs["channels"] = self.channels
        group.attrs["method"] = self.method
        group.attrs["reciprocal"] = bool(self.factors.reciprocal)
        if self.param is not None:
            write_param(group, self.param)
        for name, arr in self._stored.items():
            write_array(group, name, arr)

    @classmethod
    def from_hdf5(cls, group: h5py.Group) -> "FactoredBRDF":
        """Rebuild from a group written by :meth:`to_hdf5` (validated: shapes, finite, >= 0)."""
        if group.attrs.get("codec") != cls.codec:
            raise CodecFormatError(group.name, f"codec is {group.attrs.get('codec')!r}, expected {cls.codec!r}")
        reciprocal = bool(group.attrs.get("reciprocal", False))
        names = ["amplitude", "rho_d", "warp", *KINDS[: 3 if reciprocal else 4]]
        stored = {name: read_array(group, name) for name in names}
        _check_stored(group.name, stored, int(group.attrs.get("channels", -1)))
        params = json.loads(group.attrs["codec_params"])
        precision = str(params.get("precision", "float32"))
        if precision not in PRECISIONS:
            raise CodecFormatError(group.name, f"unknown precision {precision!r}")
        param = read_param(group) if "axes" in group else None
        return cls(_decoded(stored, reciprocal), precision, param, params)

    # ------------------------------------------------------------------ queries
    def _eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        fac = self.factors
        factored_rows(wi, wo, fac.rho_d, fac.tables[0], fac.tables[1], fac.tables[2], fac.tables[3], fac.warp, out)

    def decode(self, param: Parameterization | None = None, dtype: Any = DEFAULT_DTYPE) -> Table:
        """The model tabulated at the nodes of ``param`` (default: the grid it was encoded from),
        stored as ``dtype`` (float32 unless float64 is asked for)."""
        param = param if param is not None else self.param
        if param is None:
            raise CodecError("fitted from a BRDF or readings: decode needs a parameterization")
        wi, wo = node_directions(param)
        values = self.eval(wi, wo).reshape(param.shape + (self.channels,))
        return table_like(param, values, None, "linear", "factored", dtype)


def _check_stored(where: str, stored: dict[str, NDArray], channels: int) -> None:
    """Shapes agree, every value finite and >= 0 (a hostile or corrupt group is refused)."""
    amp = stored["amplitude"]
    if amp.ndim != 2 or amp.shape[1] != channels or amp.shape[0] < 1:
        raise CodecFormatError(where, f"amplitude must be (lobes, {channels}); got {amp.shape}")
    lobes = amp.shape[0]
    expect = {"rho_d": (channels,), "warp": (lobes, 5)}
    for name, arr in stored.items():
        if name in expect and arr.shape != expect[name]:
            raise CodecFormatError(where, f"{name} must have shape {expect[name]}; got {arr.shape}")
        if name in KINDS and (arr.ndim != 3 or arr.shape[0] != lobes or arr.shape[1] not in (1, channels)
                              or arr.shape[2] < 2):
            raise CodecFormatError(where, f"{name} must be ({lobes}, 1 or {channels}, n >= 2); got {arr.shape}")
        values = np.asarray(arr, dtype=np.float64)
        if not np.all(np.isfinite(values)) or np.any(values < 0.0):
            raise CodecFormatError(where, f"{name} holds a negative or non-finite value")
    if np.any(np.asarray(stored["warp"], dtype=np.float64) <= 0.0):
        raise CodecFormatError(where, "warp exponents must be > 0")


# ---------------------------------------------------------------------- fitting
#: Regions of :func:`region_residuals`: name -> predicate on the angles (M, 4) in radians.
REGIONS = {
    "specular (θh < 10°)": lambda a: a[:, 0] < math.radians(10.0),
    "glossy (10° ≤ θh < 30°)": lambda a: (a[:, 0] >= math.radians(10.0)) & (a[:, 0] < math.radians(30.0)),
    "off-specular (θh ≥ 30°)": lambda a: a[:, 0] >= math.radians(30.0),
    "grazing (θi or θo ≥ 70°)": lambda a: np.maximum(a[:, 2], a[:, 3]) >= math.radians(70.0),
}


def region_residuals(data: FitData, fac: Factors) -> dict[str, float]:
    """Cosine-weighted relative RMS residual of the fit per region (and ``all``).

    Each is ‖(f̂ - f) cosθi‖ / ‖f cosθi‖ under the samples' weights (the metric of
    :func:`tables.metrics.cosine_weighted_rel_rmse`), restricted to the region.
    """
    r = model_values(data, fac) - data.f
    out = {}
    for name, pick in {"all": lambda a: np.ones(a.shape[0], bool), **REGIONS}.items():
        sel = pick(data.angles)
        den = float(np.sum(data.w[sel, None] * data.f[sel] ** 2))
        out[name] = math.sqrt(float(np.sum(data.w[sel, None] * r[sel] ** 2)) / den) if den > 0 else 0.0
    return out


def fit_options(**kw: Any) -> FitOptions:
    """Validated :class:`FitOptions`; ``nodes`` may be one int for every factor.

    Raises
    ------
    CodecError
        An unknown option, or a value out of range (the message names it).
    """
    allowed = set(FitOptions.__dataclass_fields__)
    unknown = sorted(set(kw) - allowed)
    if unknown:
        raise CodecError(f"unknown factored option(s) {unknown}; allowed {sorted(allowed)}")
    if "nodes" in kw and isinstance(kw["nodes"], (int, np.integer)):
        kw["nodes"] = (int(kw["nodes"]),) * 4
    opts = replace(FitOptions(), **{k: (tuple(v) if isinstance(v, list) else v) for k, v in kw.items()})
    _check_int("lobes", opts.lobes, 1, 4)
    _check_int("iterations", opts.iterations, 1, 1000)
    _check_int("polish", opts.polish, 0, 1000)
    if not isinstance(opts.stretch, (bool, np.bool_)):
        raise CodecError(f"stretch must be True or False; got {opts.stretch!r}")
    if len(opts.nodes) != 4:
        raise CodecError(f"nodes must be one int or 4 (D, F, G, G'); got {opts.nodes!r}")
    for kind, n in zip(KINDS, opts.nodes):
        _check_int(f"nodes[{kind}]", n, 2, 1024)
    if len(opts.per_channel) != 4 or not all(isinstance(b, (bool, np.bool_)) for b in opts.per_channel):
        raise CodecError(f"per_channel must be 4 booleans (D, F, G, G'); got {opts.per_channel!r}")
    if opts.reciprocal and (opts.nodes[2] != opts.nodes[3] or opts.per_channel[2] != opts.per_channel[3]):
        raise CodecError("reciprocal needs the same nodes and per_channel for G and G'")
    if opts.warp_h != "auto" and not (isinstance(opts.warp_h, (int, float)) and 0.1 <= opts.warp_h <= 1.0):
        raise CodecError(f"warp_h must be 'auto' or a number in [0.1, 1]; got {opts.warp_h!r}")
    for name, lo in (("eps", 0.0), ("smooth", 0.0), ("tol", 0.0)):
        v = getattr(opts, name)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not (v > lo or (name != "eps" and v == lo)):
            raise CodecError(f"{name} must be a number > {lo:g}; got {v!r}")
    return opts


def _check_int(name: str, v: Any, lo: int, hi: int) -> None:
    if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or not lo <= v <= hi:
        raise CodecError(f"{name} must be an integer in [{lo}, {hi}]; got {v!r}")


def _readings(wi: ArrayLike, wo: ArrayLike, f: ArrayLike) -> tuple[NDArray, NDArray, NDArray]:
    """Validated readings: rows (M, 3), (M, 3), (M, C); CodecError naming the bad one."""
    try:
        wi_a, wo_a = as_directions(wi, "wi").reshape(-1, 3), as_directions(wo, "wo").reshape(-1, 3)
    except DirectionError as exc:
        raise CodecError(f"readings: {exc}") from None
    f_a = np.asarray(f, dtype=np.float64)
    f_a = f_a.reshape(-1, 1) if f_a.ndim == 1 else f_a.reshape(-1, f_a.shape[-1])
    if not (wi_a.shape[0] == wo_a.shape[0] == f_a.shape[0]):
        raise CodecError(f"readings: wi, wo and f hold {wi_a.shape[0]}, {wo_a.shape[0]} and {f_a.shape[0]} rows")
    bad = np.nonzero(~np.isfinite(f_a).all(axis=1) | (f_a < 0.0).any(axis=1) | (f_a > F_LIMIT).any(axis=1))[0]
    if bad.size:
        raise CodecError(f"readings: f[{int(bad[0])}] = {f_a[bad[0]].tolist()} is negative, non-finite or "
                         f"above {F_LIMIT:g} 1/sr ({bad.size} such rows)")
    return wi_a, wo_a, f_a


def _precision(fac: Factors, requested: str, data: FitData) -> str:
    if requested != "auto":
        return requested
    ref = model_values(data, _quantized(fac, np.float32)[1])
    low = model_values(data, _quantized(fac, np.float16)[1])
    err = cosine_weighted_rel_rmse(ref * np.sqrt(data.w)[:, None], low * np.sqrt(data.w)[:, None], np.ones(len(ref)))
    return "float16" if err < FLOAT16_TOLERANCE else "float32"


def factored_from_readings(wi: ArrayLike, wo: ArrayLike, f: ArrayLike, weight: ArrayLike | None = None,
                           precision: str = "auto", theta_max: float = THETA_MAX,
                           param: Parameterization | None = None, **options: Any) -> FactoredBRDF:
    """Fit the factored model to scattered readings f(wi, wo) (1/sr, rows (M, C)).

    Parameters
    ----------
    wi, wo : array_like (..., 3)
        Unit directions of each reading; pairs with θi or θo >= ``theta_max`` are not used.
    f : array_like (..., C) or (M,)
        f_r of each reading, >= 0 and finite.
    weight : array_like (M,), optional
        Importance weight of each reading (default 1: the readings are the measure); the
        fit weighs a reading by weight · cos²θi, the measure of the cosine-weighted metric.
    precision : {"auto", "float16", "float32"}
    **options
        :class:`FitOptions` fields: ``lobes``, ``nodes``, ``per_channel``, ``reciprocal``,
        ``warp_h``, ``eps``, ``smooth``, ``iterations``, ``tol``.

    Raises
    ------
    CodecError
        Bad readings or options (the message names them).
    FitError
        Fewer than 64 usable readings, or the fit failed (diverged, a factor went negative
        or non-finite, singular normal equations).
    """
    from tables.codecs.errors import FitError

    opts = fit_options(**options)
    if precision not in ("auto", *PRECISIONS):
        raise CodecError(f"precision must be 'auto', 'float16' or 'float32'; got {precision!r}")
    wi_a, wo_a, f_a = _readings(wi, wo, f)
    w = np.ones(f_a.shape[0]) if weight is None else np.asarray(weight, dtype=np.float64).reshape(-1)
    if w.shape[0] != f_a.shape[0] or not np.all(np.isfinite(w)) or np.any(w < 0.0):
        raise CodecError(f"weight must be {f_a.shape[0]} finite values >= 0")
    cos_max = math.cos(theta_max)
    use = (wi_a[:, 2] > cos_max) & (wo_a[:, 2] > cos_max) & (w > 0.0)
    if int(use.sum()) < 64:
        raise FitError(f"only {int(use.sum())} readings with θi, θo < {math.degrees(theta_max):.0f}°; need 64")
    data = FitData(angles_of(wi_a[use], wo_a[use]), f_a[use], w[use] * wi_a[use, 2] ** 2)
    fac, history = fit_factors(data, opts)
    chosen = _precision(fac, precision, data)
    params = {**asdict(opts), "readings": int(use.sum()), "sweeps": len(history), "cost": history[-1],
              "residual": region_residuals(data, _quantized(fac, PRECISIONS[chosen])[1])}
    return FactoredBRDF(fac, chosen, param, params)


#: Seed offset of the validation pairs that pick among restarts (no fit draws them).
VALIDATION_SEED = 9973


def factored_from_brdf(brdf: BRDF, samples: int = 1 << 16, seed: int = 0, restarts: int = 1,
                       **kw: Any) -> FactoredBRDF:
    """Fit the factored model to any BRDF, sampled at :func:`fit_samples` (``samples`` pairs).

    With ``restarts`` = K > 1, K fits on K independent sample sets (seeds ``seed`` .. ``seed``
    + K - 1): the alternating fit ends in a different optimum on each (on the RGL clear coats
    the same settings give 7-21 %), and the one kept is the one closest to ``brdf`` on
    validation pairs drawn apart from every fit (:func:`fit_samples` at ``seed`` +
    :data:`VALIDATION_SEED`; the cosine-weighted relative RMSE, importance-weighted), i.e.
    chosen by its error against the sample itself.  ``params["validation"]`` lists the K errors.
    """
    _check_int("samples", samples, 128, 1 << 24)
    _check_int("restarts", restarts, 1, 64)
    fits = []
    for k in range(restarts):
        wi, wo, weight = fit_samples(samples, seed + k)
        fits.append(factored_from_readings(wi, wo, brdf.eval(wi, wo), weight, **kw))
    if restarts == 1:
        return fits[0]
    wi, wo, weight = fit_samples(samples, seed + VALIDATION_SEED)
    f, cos_w = brdf.eval(wi, wo), wi[:, 2] * np.sqrt(weight)
    errors = [cosine_weighted_rel_rmse(f, enc.eval(wi, wo), cos_w) for enc in fits]
    best = fits[int(np.argmin(errors))]
    best.params.update({"restarts": restarts, "validation": [float(e) for e in errors]})
    return best


def encode_factored(table: Table, samples: int = 1 << 16, seed: int = 0, **kw: Any) -> FactoredBRDF:
    """The codec entry point: fit a :class:`tables.Table` (sampled through its own ``eval``)."""
    if not isinstance(table, Table):
        raise CodecError(f"codecs encode a tables.Table; got {type(table).__name__}")
    return factored_from_brdf(table, samples, seed, param=table.param, **kw)


def readings_from_log(rows: NDArray, pose: str = "actual", skip_flags: int = 1 | 2 | 4 | 8) -> tuple[NDArray, ...]:
    """(wi, wo, f) of a campaign log (:meth:`tables.store.CampaignStore.readings`).

    Readings with any of ``skip_flags`` set (default: saturated, blind, dark, calibration;
    :mod:`tables.store` ``FLAG_*``) are dropped; ``pose`` is ``"actual"`` or ``"commanded"``.
    """
    from sim.geometry import spherical_to_cartesian

    if pose not in ("actual", "commanded"):
        raise CodecError(f"pose must be 'actual' or 'commanded'; got {pose!r}")
    keep = (rows["flags"] & skip_flags) == 0
    p = rows[pose][keep]
    return spherical_to_cartesian(p[:, 0], p[:, 1]), spherical_to_cartesian(p[:, 2], p[:, 3]), rows["value"][keep]
