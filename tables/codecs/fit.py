"""Analytic-fit codecs: a few model parameters fitted to the table by ``least_squares``.

Models (C channels; the parameter vector ``x`` is in the optimizer's transformed space):

``ggx``            kd/π + GGX microfacet, height-correlated Smith, Schlick F(f0)
                   (Walter et al. 2007 Eq. 33; Heitz 2014 Eq. 99):   x = [kd(C), f0(C), ln α]
``cook-torrance``  kd/π + Blinn D, V-groove G, Schlick F (Cook & Torrance 1982 Eq. 2-5):
                   x = [kd(C), f0(C), ln e]
``lafortune``      one generalized cosine lobe, (Cxy, Cz) = (-cos ψ, sin ψ) (Lafortune et al.
                   1997 Eq. 3, as in :class:`sim.brdf.Lafortune`): x = [ρd(C), ρs(C), ψ, ln n]

Metric (Ngan, Durand & Matusik 2005, Sec. 4, restricted to θi, θo < 80°): with
c = cosθi cosθo at each used node, residuals are either ``"log"``:
r = ln(ε + c f̂) - ln(ε + c f) (ε = 1e-3, the mapping of Nielsen et al. 2015), or
``"cosine"``: r = c (f̂ - f) / rms(c f).

Robustness on stiff cases (near-specular lobes, 1e6 dynamic range):

* the log metric weighs a 1e4-high peak and the diffuse floor alike, so neither dominates;
* the lobe width (ln α, ln e, ln n) is fitted on a log scale, which makes the cost well
  scaled from α = 1e-4 to 2 and exponents from 1 to 1e7; every parameter has bounds
  (trust-region reflective, ``x_scale="jac"``);
* the used nodes always include the brightest 10 % (the peak is never subsampled away);
* multi-start: the width is started from a moment estimate (the half-maximum half-width
  of the excess over the diffuse floor, tanθ½ ≈ 0.64 α for GGX) and from 4x either side;
  kd from the floor and f0 (or ρs) from the peak height; the lowest cost wins.

The covariance of the parameters, (JᵀJ)⁻¹ s² with s² = 2 cost/(m - p), propagates the data
noise into :attr:`FitTable.std` (the delta method for the log-scaled ones).

References
----------
A. Ngan, F. Durand, W. Matusik, "Experimental Analysis of BRDF Models", EGSR 2005.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import h5py
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from sim.brdf import Lafortune, cook_torrance
from sim.brdf.base import BRDF
from sim.brdf.microfacet import Distribution, Microfacet
from sim.fresnel import Fresnel
from tables.codecs.base import EncodedTable, dense_values, node_directions, read_array, table_like, write_array
from tables.codecs.errors import CodecError, FitError
from tables.codecs.threads import single_threaded
from tables.precision import DEFAULT_DTYPE
from tables.table import Table

EPS = 1e-3
THETA_MAX = math.radians(80.0)
#: tanθ½ / α at the half maximum of the GGX D: (1 + t²/α²)² = 2 -> t = α sqrt(√2 - 1).
GGX_HALF_WIDTH = math.sqrt(math.sqrt(2.0) - 1.0)


@dataclass(frozen=True)
class Model:
    """One fittable model: how to build it, its parameter names, bounds and a start."""

    name: str
    width: str  #: name of the log-scaled width parameter
    width_bounds: tuple[float, float]  #: natural bounds of the width parameter
    build: Callable[[NDArray, int], BRDF]  #: x -> the specular (or full) BRDF
    diffuse: bool  #: True when kd/π is added outside ``build``

    def names(self, c: int) -> list[str]:
        lin = ("kd", "f0") if self.diffuse else ("rho_d", "rho_s")
        names = [f"{lin[0]}[{j}]" for j in range(c)] + [f"{lin[1]}[{j}]" for j in range(c)]
        return names + (["psi"] if self.name == "lafortune" else []) + [self.width]

    def bounds(self, c: int) -> tuple[NDArray, NDArray]:
        hi_spec = 1e3 if self.name == "lafortune" else 1.0
        lo = [0.0] * c + [0.0] * c + ([0.05] if self.name == "lafortune" else [])
        hi = [1.0] * c + [hi_spec] * c + ([0.5 * math.pi - 0.05] if self.name == "lafortune" else [])
        lw, hw = self.width_bounds
        return np.array(lo + [math.log(lw)]), np.array(hi + [math.log(hw)])

    def natural(self, x: NDArray) -> NDArray[np.float64]:
        """Parameters in natural units (width exponentiated)."""
        out = np.array(x, dtype=np.float64)
        out[-1] = math.exp(x[-1])
        return out


def _ggx(x, c):
    a = math.exp(x[-1])
    return Microfacet(Distribution("ggx", a, a, "smith-correlated"), Fresnel.schlick_f0(x[c:2 * c]))


def _cook(x, c):
    return cook_torrance(math.exp(x[-1]), Fresnel.schlick_f0(x[c:2 * c]))


def _lafortune(x, c):
    psi = float(x[2 * c])
    lobe = {"cxy": -math.cos(psi), "cz": math.sin(psi), "n": math.exp(x[-1]), "rho_s": list(x[c:2 * c])}
    return Lafortune(list(x[:c]), [lobe])


MODELS = {
    "ggx": Model("ggx", "alpha", (1e-4, 2.0), _ggx, True),
    "cook-torrance": Model("cook-torrance", "exponent", (1.0, 1e7), _cook, True),
    "lafortune": Model("lafortune", "n", (1.0, 1e7), _lafortune, False),
}


class FitTable(EncodedTable):
    """Fitted analytic parameters; ``eval`` evaluates the model itself (no grid involved)."""

    codec = "fit"

    def _write(self, group: h5py.Group) -> None:
        write_array(group, "x", self._x)

    def _read(self, group: h5py.Group) -> None:
        self._setup(np.asarray(read_array(group, "x"), dtype=np.float64))

    def _setup(self, x: NDArray) -> None:
        self._x = np.asarray(x, dtype=np.float64)
        self.model = MODELS[str(self.params["model"])]
        self._brdf = self.model.build(self._x, self.channels)
        self._kd_over_pi = self._x[: self.channels] / math.pi if self.model.diffuse else None
        self.conserves_energy = False

    @property
    def parameters(self) -> dict[str, float]:
        """Fitted parameters in natural units, by name."""
        return dict(zip(self.model.names(self.channels), self.model.natural(self._x).tolist()))

    @property
    def std(self) -> dict[str, float]:
        """One-sigma uncertainty of each parameter (natural units), propagated from the residuals."""
        return dict(zip(self.model.names(self.channels), self.params.get("std", [])))

    def _eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        self._brdf._eval_rows(wi, wo, out)
        if self._kd_over_pi is not None:
            up = (wi[:, 2] > 0.0) & (wo[:, 2] > 0.0)
            out[up] += self._kd_over_pi

    def decode(self, dtype: Any = DEFAULT_DTYPE) -> Table:
        wi, wo = node_directions(self.param)
        values = self.eval(wi, wo).reshape(self.param.shape + (self.channels,))
        return table_like(self.param, values, None, self.method, f"fit-{self.model.name}", dtype)


@dataclass
class _Data:
    wi: NDArray
    wo: NDArray
    f: NDArray  #: (m, C) target values
    cos: NDArray  #: (m, 1) cosθi cosθo
    theta_h: NDArray  #: (m,)


def _fit_data(table: Table, max_cells: int, seed: int) -> _Data:
    """Valid nodes with θi, θo < 80° (at most ``max_cells``: the brightest 10 % plus a random rest)."""
    values, mask = dense_values(table)
    wi, wo = node_directions(table.param)
    cos_lim = math.cos(THETA_MAX)
    use = mask.reshape(-1) & (wi[:, 2] > cos_lim) & (wo[:, 2] > cos_lim)
    idx = np.nonzero(use)[0]
    if idx.size < 8:
        raise FitError(f"only {idx.size} valid nodes with θ < 80°; need at least 8")
    f = values.reshape(-1, table.channels)[idx]
    if idx.size > max_cells:
        order = np.argsort(-f.mean(axis=1))
        top = order[: max_cells // 10]
        rest = np.random.default_rng(seed).choice(order[max_cells // 10:], max_cells - top.size, replace=False)
        pick = np.sort(np.concatenate([top, rest]))
        idx, f = idx[pick], f[pick]
    h = wi[idx] + wo[idx]
    theta_h = np.arctan2(np.hypot(h[:, 0], h[:, 1]), h[:, 2])
    return _Data(wi[idx], wo[idx], f, (wi[idx, 2] * wo[idx, 2])[:, None], theta_h)


def _starts(model: Model, data: _Data, c: int) -> list[NDArray]:
    """Initial vectors from moments: floor -> kd, half-max width -> α, peak -> f0 (or ρs)."""
    floor = np.clip(np.percentile(data.f, 10, axis=0) * math.pi, 0.0, 1.0)
    excess = data.f.mean(axis=1) - floor.mean() / math.pi
    peak = max(float(excess.max()), 1e-12)
    half = data.theta_h[excess >= 0.5 * peak]
    alpha0 = float(np.clip(math.tan(min(float(np.percentile(half, 90)), 1.4)) / GGX_HALF_WIDTH, 1e-3, 1.0))
    peak_c = np.maximum(data.f.max(axis=0) - floor / math.pi, 0.0)
    lo, hi = model.bounds(c)
    starts = []
    for scale in (1.0, 0.25, 4.0):
        a = float(np.clip(alpha0 * scale, 1e-4, 1.5))
        if model.name == "ggx":
            spec, extra, width = 4.0 * math.pi * a * a * peak_c, [], math.log(a)
        else:
            n = max(2.0 / (a * a) - 2.0, 1.0)
            spec = 4.0 * math.pi * a * a * peak_c if model.diffuse else 2.0 * math.pi * peak_c / (n + 2.0)
            extra, width = ([0.25 * math.pi] if model.name == "lafortune" else []), math.log(n)
        x = np.concatenate([floor, spec, extra, [width]])
        starts.append(np.clip(x, lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo)))
    return starts


def _residual_fn(model: Model, data: _Data, c: int, metric: str):
    if metric == "log":
        target = np.log(EPS + data.cos * data.f)
    else:
        norm = float(np.sqrt(np.mean((data.cos * data.f) ** 2))) or 1.0

    fhat = np.empty_like(data.f)

    def residuals(x: NDArray) -> NDArray:
        # The row kernel directly: the directions were validated once, when the table was built.
        model.build(x, c)._eval_rows(data.wi, data.wo, fhat)
        if model.diffuse:
            fhat[:] += x[:c] / math.pi
        if metric == "log":
            return (np.log(EPS + data.cos * fhat) - target).reshape(-1)
        return (data.cos * (fhat - data.f)).reshape(-1) / norm

    return residuals


def _solve(fun, x0: NDArray, bounds, loss: str, max_nfev: int):
    try:
        return least_squares(fun, x0, bounds=bounds, x_scale="jac", loss=loss, ftol=1e-10, xtol=1e-10, tr_solver="lsmr",
                             gtol=1e-10, max_nfev=max_nfev)
    except ValueError as exc:
        raise CodecError(f"least_squares rejected the problem: {exc}") from None


def _std(res, model: Model) -> list[float]:
    m, p = res.jac.shape
    s2 = 2.0 * res.cost / max(m - p, 1)
    try:
        cov = np.linalg.inv(res.jac.T @ res.jac) * s2
    except np.linalg.LinAlgError:
        return [math.nan] * p
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    std[-1] *= math.exp(res.x[-1])  # delta method for the log-scaled width
    return std.tolist()


def encode_fit(table: Table, model: str = "ggx", metric: str = "log", max_cells: int = 6000,
               loss: str = "linear", seed: int = 0) -> FitTable:
    """Fit ``model`` to ``table`` (see module docstring) and return the encoded parameters.

    Raises
    ------
    CodecError
        Unknown model, metric or loss.
    FitError
        Too few usable nodes, or no start converged.
    """
    if model not in MODELS:
        raise CodecError(f"unknown model {model!r}; allowed {sorted(MODELS)}")
    if metric not in ("log", "cosine"):
        raise CodecError(f"metric must be 'log' or 'cosine'; got {metric!r}")
    spec, c = MODELS[model], table.channels
    data = _fit_data(table, max_cells, seed)
    fun = _residual_fn(spec, data, c, metric)
    bounds = spec.bounds(c)
    with single_threaded():
        # Stage 1: a short run from every start; stage 2: the best one run to convergence.
        runs = [_solve(fun, x0, bounds, loss, 15 * x0.size) for x0 in _starts(spec, data, c)]
        runs = [r for r in runs if np.isfinite(r.cost)]
        best = min(runs, key=lambda r: r.cost) if runs else None
        if best is not None and best.status == 0:  # stopped by max_nfev: continue it
            best = _solve(fun, best.x, bounds, loss, 80 * best.x.size)
    if best is None:
        raise FitError(f"no start of the {model} fit converged")
    params = {"model": model, "metric": metric, "loss": loss, "cost": float(best.cost),
              "rms_residual": float(np.sqrt(2.0 * best.cost / best.fun.size)), "std": _std(best, spec)}
    enc = FitTable(table.param, c, table.method, params)
    enc._setup(best.x)
    return enc
