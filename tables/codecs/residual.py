"""Residual codec: the factored model times a coarse, quantized table of what it misses.

    f(wi, wo) = max(0, (b(wi, wo) + ε) exp(r(wi, wo)) - ε)

``b`` is a :class:`~tables.codecs.factored.FactoredBRDF` (the lobe, on its own warped 1-D
axes: a few KB), and ``r`` the log-ratio ln((f + ε)/(b + ε)) of the sample to the base,
tabulated at the nodes of a coarse half/difference grid (the layout the sample's symmetries
allow, :func:`tables.param.layout_for`: measured data get the unfolded ``halfdiff3u``, φd
over 2π, no reciprocity) and interpolated linearly.  This is the two-stage scheme of
residual coding (a model, then a correction of what it misses, as in Bagher et al. 2016's
discussion of a tabulated correction and in two-layer image codecs): the base carries the
dynamic range and the lobe's sharpness, so the residual is smooth, small and survives a
coarse grid and 8-bit codes.

Storage (every byte counted in :attr:`ResidualBRDF.nbytes`): the base's datasets, the codes
round(r / step) as int8 (clipped to ±127; the number clipped is reported), delta-coded along
the last axis (φd) so that shuffle + gzip finds the runs, and ε and step as two float32.
Nodes whose directions are below the horizon (where f = 0 by convention) take the residual
of the last node above it along θd, so queries near the horizon do not interpolate towards 0.

Error: measured, not claimed (``bench/bench_representations.py``, against each material's
own eval).
"""

from __future__ import annotations

import math
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from sim.brdf.base import BRDF
from tables.codecs.base import EncodedTable, node_directions, read_array, table_like, write_array
from tables.codecs.errors import CodecError, CodecFormatError
from tables.codecs.factored import FactoredBRDF, factored_from_brdf
from tables.param import Parameterization, layout_for
from tables.precision import DEFAULT_DTYPE
from tables.table import Table

#: Largest |code|: int8 without -128, so that negation stays in range.
CODE_MAX = 127


def fill_below_horizon(r: NDArray, up: NDArray[np.bool_], axis: int = 1) -> NDArray:
    """``r`` (shape + (C,)) with each node where ``up`` is False set to the last ``up`` node
    before it along ``axis`` (θd of a half/difference grid); 0 where there is none."""
    idx = np.where(up, np.arange(up.shape[axis]).reshape([-1 if a == axis else 1 for a in range(up.ndim)]), -1)
    last = np.maximum.accumulate(idx, axis=axis)
    filled = np.take_along_axis(r, np.maximum(last, 0)[..., None], axis=axis)
    return np.where((last >= 0)[..., None], filled, 0.0)


def delta_codes(codes: NDArray[np.signedinteger]) -> NDArray[np.signedinteger]:
    """Differences along the last grid axis (axis -2; wrapping in the codes' integer dtype,
    int8 or int16; :func:`undelta_codes` inverts)."""
    return np.diff(codes.astype(np.int64), axis=-2, prepend=0).astype(codes.dtype)


def undelta_codes(deltas: NDArray[np.signedinteger]) -> NDArray[np.signedinteger]:
    """Inverse of :func:`delta_codes` (the cumulative sum, modulo 2 to the dtype's bits)."""
    return np.cumsum(deltas.astype(np.int64), axis=-2).astype(deltas.dtype)


class ResidualBRDF(EncodedTable):
    """A factored base times exp(a quantized log-ratio table) (see the module docstring).

    Parameters
    ----------
    base : FactoredBRDF
    param : Parameterization
        Grid of the residual table.
    codes : ndarray of int8, shape ``param.shape + (C,)``
        round(r / step), |code| <= 127.
    step, eps : float
        Code step (nats) and the offset ε (1/sr), both > 0.
    """

    codec = "residual"

    def __init__(self, base: FactoredBRDF, param: Parameterization, codes: NDArray, step: float, eps: float,
                 params: dict[str, Any] | None = None) -> None:
        codes = np.asarray(codes)
        if codes.dtype != np.int8 or codes.shape != param.shape + (base.channels,):
            raise CodecError(f"codes must be int8 of shape {param.shape + (base.channels,)}; got {codes.dtype} "
                             f"{codes.shape}")
        if not (math.isfinite(step) and step > 0.0 and math.isfinite(eps) and eps > 0.0):
            raise CodecError(f"step and eps must be finite and > 0; got {step!r}, {eps!r}")
        super().__init__(param, base.channels, "linear", params)
        self.is_reciprocal = bool(base.is_reciprocal and param.reciprocal)
        self.is_isotropic = bool(param.isotropic)
        self.base, self.codes = base, codes
        self.step, self.eps = float(np.float32(step)), float(np.float32(eps))  # what is stored
        self._log_ratio = Table(param, codes * self.step, np.ones(param.shape, dtype=bool), dtype=np.float32)

    # ------------------------------------------------------------------ storage
    def _write(self, group: h5py.Group) -> None:
        self.base.to_hdf5(group.create_group("base"))
        write_array(group, "codes", delta_codes(self.codes))
        group.create_dataset("scalars", data=np.array([self.step, self.eps], dtype=np.float32))

    def _read(self, group: h5py.Group) -> None:
        if "base" not in group:
            raise CodecFormatError(group.name, "missing group 'base'")
        base = FactoredBRDF.from_hdf5(group["base"])
        scalars = read_array(group, "scalars")
        if scalars.shape != (2,):
            raise CodecFormatError(group.name, f"scalars must hold (step, eps); got shape {scalars.shape}")
        deltas = read_array(group, "codes")
        if deltas.dtype != np.int8:
            raise CodecFormatError(group.name, f"codes must be int8; got {deltas.dtype}")
        try:
            ResidualBRDF.__init__(self, base, self.param, undelta_codes(deltas), float(scalars[0]),
                                  float(scalars[1]), self.params)
        except CodecError as exc:
            raise CodecFormatError(group.name, str(exc)) from None

    # ------------------------------------------------------------------ queries
    def _eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        b = self.base.eval(wi, wo)
        r = self._log_ratio.eval(wi, wo)
        out[:] = np.maximum((b + self.eps) * np.exp(r) - self.eps, 0.0)
        out[~((wi[:, 2] > 0.0) & (wo[:, 2] > 0.0))] = 0.0

    def decode(self, param: Parameterization | None = None, dtype: Any = DEFAULT_DTYPE) -> Table:
        """The representation tabulated at the nodes of ``param`` (default: the residual's grid)."""
        param = param if param is not None else self.param
        wi, wo = node_directions(param)
        values = self.eval(wi, wo).reshape(param.shape + (self.channels,))
        return table_like(param, values, None, "linear", "residual", dtype)


def residual_from_brdf(brdf: BRDF, shape: tuple[int, int, int] = (24, 24, 24), step: float = 1.0 / 32.0,
                       eps_rel: float = 1e-2, base: FactoredBRDF | None = None, samples: int = 1 << 15,
                       seed: int = 0, **factored: Any) -> ResidualBRDF:
    """Fit the base to ``brdf`` (unless given) and tabulate the log-ratio on ``layout_for(brdf, *shape)``.

    Parameters
    ----------
    brdf : BRDF
        The sample (a model, a measured material or a table).
    shape : (n_theta_h, n_theta_d, n_phi_d)
        Residual grid, as :func:`tables.param.layout_for` takes it (φd cells over [0, π)).
    step : float
        Code step in nats (1/32: a 3 % step, 0.9 % RMS rounding).
    eps_rel : float
        ε as a fraction of the mean of f over the residual grid's nodes above the horizon.
    base, samples, seed, **factored
        A fitted base, or the options of :func:`tables.codecs.factored.factored_from_brdf`.
    """
    if not (isinstance(step, float) and 1e-4 <= step <= 1.0):
        raise CodecError(f"step must be a float in [1e-4, 1] nats; got {step!r}")
    if not (isinstance(eps_rel, float) and 1e-6 <= eps_rel <= 1.0):
        raise CodecError(f"eps_rel must be a float in [1e-6, 1]; got {eps_rel!r}")
    if len(shape) != 3 or not all(isinstance(n, (int, np.integer)) and 2 <= n <= 256 for n in shape):
        raise CodecError(f"shape must be 3 integers in [2, 256]; got {shape!r}")
    if base is None:
        base = factored_from_brdf(brdf, samples=samples, seed=seed, **factored)
    param = layout_for(brdf, *shape)
    if param.ndim != 3:
        raise CodecError(f"the residual codec takes isotropic samples (a 3-axis layout); {brdf!r:.60} gives "
                         f"{param.kind}")
    wi, wo = node_directions(param)
    f = np.maximum(brdf.eval(wi, wo), 0.0).reshape(param.shape + (-1,))
    b = np.maximum(base.eval(wi, wo), 0.0).reshape(f.shape)
    up = ((wi[:, 2] > 0.0) & (wo[:, 2] > 0.0)).reshape(param.shape)
    if not up.any() or not np.any(f[up] > 0.0):
        raise CodecError("the sample is 0 at every node of the residual grid")
    eps = eps_rel * float(np.mean(f[up]))
    r = fill_below_horizon(np.log((f + eps) / (b + eps)), up)
    raw = np.round(r / step)
    codes = np.clip(raw, -CODE_MAX, CODE_MAX).astype(np.int8)
    params = {"shape": [int(n) for n in shape], "step": step, "eps_rel": eps_rel,
              "clipped": int(np.sum(np.abs(raw) > CODE_MAX))}
    return ResidualBRDF(base, param, codes, step, eps, params)


def encode_residual(table: Table, **kw: Any) -> ResidualBRDF:
    """The codec entry point: :func:`residual_from_brdf` of a :class:`tables.Table`."""
    if not isinstance(table, Table):
        raise CodecError(f"codecs encode a tables.Table; got {type(table).__name__}")
    return residual_from_brdf(table, **kw)


__all__ = ["ResidualBRDF", "residual_from_brdf", "encode_residual", "fill_below_horizon", "delta_codes",
           "undelta_codes", "CODE_MAX"]
