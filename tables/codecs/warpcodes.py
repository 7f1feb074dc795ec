"""Warped-codes codec: a warped (RGL) table with its values as signed-log integer codes.

A :class:`tables.warped.WarpedTable` (Dupuy & Jakob 2018, Secs. 4-6; an RGL-EPFL file read
by :func:`tables.formats.rgl.read_rgl` is one) stores, per incident slice, values on a
unit square that the visible-NDF warp maps onto outgoing directions.  Its geometry is
fixed by the NDF D and the projected area σ: the visible-NDF density of each slice is
D(h) max(0, h·wi)/σ(wi) (Heitz 2014, Eq. 38), so it need not be stored; the database's
``vndf`` field (P·T·128² floats, 80 % of a file) is rebuilt from D and σ on load
(:func:`tables._warped_kernels.vndf_table`).

Stored (every number counted in :attr:`WarpedCodes.nbytes`, at its stored precision):

* ``theta_i``, ``phi_i`` (float32, rad); ``ndf`` and ``sigma`` (float16; one row when the
  rows are equal, as for isotropic data; ``rows`` says how many to repeat);
* ``codes`` (int16): per channel c the signed log y_c = sign(v) ln(1 + |v|/ε_c) of the
  stored value v (the format's f_r cos θo / (D/(4σ)), any sign: the files hold small
  negative values that the format's bilinear interpolation uses before it clamps), as
  q_c = round(y_c / step).  A reference channel k (G of RGB, the middle one otherwise)
  keeps q_k; every other channel stores q_c - q_k (an integer, lossless, decorrelating
  transform: the chroma ln(v_c/v_k) is smoother than either), then differences along the
  square's x axis (:func:`tables.codecs.residual.delta_codes`), shuffle and gzip;
* ``scalars`` (float32): step, then ε_c per channel (ε_c = ``eps_rel`` x mean |v_c|).

Error of a code: |Δy| <= step/2, i.e. a relative error <= step/2 in v where |v| >> ε_c (a
uniform rounding, RMS step/√12), an absolute one <= ε_c step/2 near 0.  The total against
the material is measured, not claimed (``bench/bench_representations.py``).

References
----------
J. Dupuy, W. Jakob, "An Adaptive Parameterization for Efficient Material Acquisition and
Rendering", ACM TOG 37(6), 2018.
E. Heitz, "Understanding the Masking-Shadowing Function in Microfacet-Based BRDFs", JCGT
3(2), 2014.
"""

from __future__ import annotations

import json
import math
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from tables import _warped_kernels as wk
from tables.codecs.base import EncodedTable, read_array, write_array
from tables.codecs.errors import CodecError, CodecFormatError
from tables.codecs.residual import delta_codes, undelta_codes
from tables.errors import GridError, TableError
from tables.warped import WarpedTable, WarpGrid

#: Largest |code|: int16 without -32768.
CODE_MAX = 32767


def reference_channel(channels: int) -> int:
    """The channel whose codes every other one is stored against: G of RGB, else the middle one."""
    return channels // 2


def signed_log(v: NDArray, eps: NDArray) -> NDArray[np.float64]:
    """y = sign(v) ln(1 + |v|/ε), ``eps`` broadcast against ``v``."""
    return np.sign(v) * np.log1p(np.abs(v) / eps)


def signed_exp(y: NDArray, eps: NDArray) -> NDArray[np.float64]:
    """Inverse of :func:`signed_log`: v = sign(y) ε (e^|y| - 1)."""
    return np.sign(y) * eps * np.expm1(np.abs(y))


def _rows(arr: NDArray) -> tuple[NDArray, int]:
    """(what to store, how many rows it stands for): one row when every row is equal."""
    if arr.shape[0] > 1 and np.all(arr == arr[:1]):
        return arr[:1], int(arr.shape[0])
    return arr, int(arr.shape[0])


def _channel_planes(q: NDArray, inverse: bool = False) -> NDArray:
    """q (P, T, C, sh, sw) <-> planes: the reference channel's codes, the others' minus it."""
    k = reference_channel(q.shape[2])
    out = q.astype(np.int32)
    sign = 1 if inverse else -1
    others = [c for c in range(q.shape[2]) if c != k]
    out[:, :, others] = out[:, :, others] + sign * out[:, :, k:k + 1]
    return out


def _int_attr(group: h5py.Group, key: str) -> int:
    """An integer attribute of a stored codes group (CodecFormatError when missing or not one)."""
    try:
        return int(group.attrs[key])
    except (KeyError, TypeError, ValueError):
        raise CodecFormatError(group.name, f"@{key} must be an integer; got {group.attrs.get(key)!r}") from None


class WarpedCodes(EncodedTable):
    """A warped table whose values are integer codes (see the module docstring); a BRDF.

    Parameters
    ----------
    grid_arrays : dict
        ``theta_i``, ``phi_i``, ``ndf``, ``sigma`` as stored (float32 / float16),
        ``ndf_rows``, ``sigma_rows`` (ints) and ``vndf_shape`` (Hv, Wv) of the rebuilt VNDF
        (the source's: the database's 128 x 128).
    codes : ndarray of int, shape (P, T, C, sh, sw)
        round(y / step) per channel (not yet channel- or delta-transformed).
    step : float
        Code step in signed-log units (> 0).
    eps : ndarray (C,)
        ε_c of the signed log, 1 like the values (> 0).
    jacobian : bool
        Whether the values are divided by the warp's density (the database: yes).
    """

    codec = "warped-codes"

    def __init__(self, grid_arrays: dict[str, Any], codes: NDArray, step: float, eps: NDArray,
                 jacobian: bool = True, params: dict[str, Any] | None = None) -> None:
        eps32 = np.asarray(eps, dtype=np.float32)
        if not (math.isfinite(step) and step > 0.0) or eps32.ndim != 1 or not np.all(eps32 > 0.0) \
                or not np.all(np.isfinite(eps32)):
            raise CodecError(f"step and every ε must be finite and > 0; got {step!r}, {eps32.tolist()}")
        codes = np.asarray(codes)
        if codes.ndim != 5 or codes.shape[2] != eps32.size or np.any(np.abs(codes) > CODE_MAX):
            raise CodecError(f"codes must be (P, T, {eps32.size}, sh, sw) with |code| <= {CODE_MAX}; "
                             f"got {codes.shape}")
        self.param, self.channels, self.method = None, int(eps32.size), "warped"
        self.params = dict(params or {})
        self.encode_seconds = float("nan")
        self._decoded, self._nbytes = None, None
        self.grid_arrays, self.codes, self.jacobian = grid_arrays, codes.astype(np.int16), bool(jacobian)
        self.step, self.eps = float(np.float32(step)), eps32.astype(np.float64)  # what is stored
        self.table = WarpedTable(self._grid(codes.shape[3:]), self.values(), jacobian=self.jacobian)
        self.is_reciprocal, self.is_isotropic = False, self.table.is_isotropic

    def _grid(self, resolution: tuple[int, int]) -> WarpGrid:
        """The warp rebuilt from the stored θi, φi, D and σ (its VNDF from D and σ)."""
        a = self.grid_arrays
        theta, phi = (np.asarray(a[k], dtype=np.float64) for k in ("theta_i", "phi_i"))
        ndf = np.repeat(np.asarray(a["ndf"], dtype=np.float64), a["ndf_rows"] // a["ndf"].shape[0], axis=0)
        sigma = np.repeat(np.asarray(a["sigma"], dtype=np.float64), a["sigma_rows"] // a["sigma"].shape[0], axis=0)
        try:
            vndf = wk.vndf_table(ndf, sigma, np.minimum(theta, wk.GRAZING), phi, phi.size <= 2,
                                 tuple(int(n) for n in a["vndf_shape"]))
            return WarpGrid(theta, phi, ndf, sigma, vndf, tuple(int(n) for n in resolution))
        except (GridError, ValueError, ZeroDivisionError) as exc:
            raise CodecError(f"the stored warp does not rebuild: {exc}") from None

    def values(self) -> NDArray[np.float64]:
        """The decoded stored values (P, T, C, sh, sw) (the WarpedTable's ``values``)."""
        return signed_exp(self.codes * self.step, self.eps[None, None, :, None, None])

    def __repr__(self) -> str:
        return f"WarpedCodes({self.table!r}, step={self.step:g}, nbytes={self.nbytes})"

    # ------------------------------------------------------------------ storage
    def to_hdf5(self, group: h5py.Group) -> None:
        """Write into an (empty) HDF5 group; :func:`tables.codecs.load` reads it back."""
        group.attrs.update({"codec": self.codec, "codec_params": json.dumps(self.params), "channels": self.channels,
                            "method": self.method, "jacobian": self.jacobian,
                            "ndf_rows": self.grid_arrays["ndf_rows"], "sigma_rows": self.grid_arrays["sigma_rows"],
                            "vndf_shape": np.asarray(self.grid_arrays["vndf_shape"], dtype=np.int64)})
        for name in ("theta_i", "phi_i", "ndf", "sigma"):
            write_array(group, name, self.grid_arrays[name])
        planes = np.moveaxis(_channel_planes(self.codes), 2, -1)  # (P, T, sh, sw, C): delta along sw
        deltas = delta_codes(planes.astype(np.int16))
        # one chunk: gzip sees the whole array (HDF5's automatic chunks would halve the ratio)
        group.create_dataset("codes", data=deltas, shuffle=True, compression="gzip", compression_opts=9,
                             chunks=deltas.shape)
        write_array(group, "scalars", np.concatenate([[self.step], self.eps]).astype(np.float32))

    @classmethod
    def from_hdf5(cls, group: h5py.Group) -> "WarpedCodes":
        """Rebuild from a group written by :meth:`to_hdf5` (validated: dtypes, shapes, finite)."""
        if group.attrs.get("codec") != cls.codec:
            raise CodecFormatError(group.name, f"codec is {group.attrs.get('codec')!r}, expected {cls.codec!r}")
        arrays: dict[str, Any] = {k: read_array(group, k) for k in ("theta_i", "phi_i", "ndf", "sigma")}
        for k in ("ndf", "sigma"):
            rows = _int_attr(group, f"{k}_rows")
            if arrays[k].ndim != 2 or min(arrays[k].shape) < 1 or rows < 1 or rows % arrays[k].shape[0]:
                raise CodecFormatError(group.name, f"{k} {arrays[k].shape} does not expand to {rows} rows")
            arrays[f"{k}_rows"] = rows
        try:
            vshape = tuple(int(n) for n in np.atleast_1d(group.attrs.get("vndf_shape", ())))
            params = json.loads(group.attrs["codec_params"])
        except (KeyError, TypeError, ValueError) as exc:
            raise CodecFormatError(group.name, f"vndf_shape or codec_params unreadable: {exc}") from None
        if len(vshape) != 2 or not all(2 <= n <= 1024 for n in vshape):
            raise CodecFormatError(group.name, f"vndf_shape must be 2 sizes in [2, 1024]; got {vshape}")
        arrays["vndf_shape"] = vshape
        deltas, scalars = read_array(group, "codes"), read_array(group, "scalars")
        if deltas.dtype != np.int16 or deltas.ndim != 5 or scalars.shape != (deltas.shape[-1] + 1,):
            raise CodecFormatError(group.name, f"codes must be int16 (P, T, sh, sw, C) and scalars (1 + C,); got "
                                   f"{deltas.dtype} {deltas.shape}, {scalars.shape}")
        planes = undelta_codes(deltas)
        codes = _channel_planes(np.moveaxis(planes, -1, 2), inverse=True)
        try:
            return cls(arrays, codes, float(scalars[0]), scalars[1:], bool(group.attrs.get("jacobian", True)), params)
        except (CodecError, TableError) as exc:  # TableError: the grid (GridError) or the table refused it
            raise CodecFormatError(group.name, str(exc)) from None

    # ------------------------------------------------------------------ queries
    def _eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        self.table._eval_rows(wi, wo, out)

    def decode(self, *args: Any, **kw: Any) -> WarpedTable:
        """The decoded :class:`WarpedTable` (the warp rebuilt, values from the codes)."""
        return self.table


def encode_warped(table: WarpedTable, step: float = 1.0 / 16.0, eps_rel: float = 1e-3) -> WarpedCodes:
    """Code the values of a warped table (an RGL file, or :meth:`WarpedTable.from_brdf`).

    Parameters
    ----------
    table : WarpedTable
    step : float
        Code step in signed-log units, in [1e-4, 1] (1/16: a relative step of 6.4 %,
        1.8 % RMS rounding where |v| >> ε).
    eps_rel : float
        ε_c as a fraction of the channel's mean |v|, in [1e-6, 1].

    Raises
    ------
    CodecError
        Not a WarpedTable, a parameter out of range, a channel that is 0 everywhere, or codes
        that do not fit int16 (a step too small for the values' range).
    """
    if not isinstance(table, WarpedTable):
        raise CodecError(f"the warped-codes codec encodes a WarpedTable; got {type(table).__name__}")
    if not (isinstance(step, float) and 1e-4 <= step <= 1.0):
        raise CodecError(f"step must be a float in [1e-4, 1]; got {step!r}")
    if not (isinstance(eps_rel, float) and 1e-6 <= eps_rel <= 1.0):
        raise CodecError(f"eps_rel must be a float in [1e-6, 1]; got {eps_rel!r}")
    g, v = table.grid, table.values
    scale = np.abs(v).mean(axis=(0, 1, 3, 4))
    if not np.all(scale > 0.0):
        raise CodecError(f"channel(s) {np.nonzero(scale <= 0.0)[0].tolist()} are 0 at every node")
    eps = (eps_rel * scale).astype(np.float32).astype(np.float64)
    raw = np.round(signed_log(v, eps[None, None, :, None, None]) / step)
    if np.any(np.abs(raw) > CODE_MAX // 2):  # channel differences must fit too
        raise CodecError(f"codes reach {np.abs(raw).max():.0f}: step {step:g} is too small for int16")
    (ndf, ndf_rows), (sigma, sigma_rows) = _rows(g.ndf), _rows(g.sigma)
    arrays = {"theta_i": g.theta_i.astype(np.float32), "phi_i": g.phi_i.astype(np.float32),
              "ndf": ndf.astype(np.float16), "sigma": sigma.astype(np.float16),
              "ndf_rows": ndf_rows, "sigma_rows": sigma_rows, "vndf_shape": tuple(g.vndf.shape[2:])}
    if not (np.all(np.isfinite(arrays["ndf"])) and np.all(np.isfinite(arrays["sigma"]))):
        raise CodecError("the NDF or σ is beyond float16 range")
    return WarpedCodes(arrays, raw.astype(np.int16), step, eps, table.jacobian,
                       {"step": step, "eps_rel": eps_rel, "resolution": list(g.resolution)})


__all__ = ["WarpedCodes", "encode_warped", "signed_log", "signed_exp", "reference_channel", "CODE_MAX"]
