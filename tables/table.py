"""The tabulated BRDF: a parameterization, values, a validity mask and metadata.

:class:`Table` is a :class:`sim.brdf.BRDF`, so ``table.eval(wi, wo)`` follows the DESIGN
conventions (f_r in 1/sr without the cosine, shape ``broadcast(wi, wo) + (C,)``, zero below
the horizon, never NaN) and any table can be the sample of the virtual instrument.

Values may live in memory (an ndarray ``grid_shape + (C,)``) or in an HDF5 dataset read
lazily slab by slab along axis 0 (:class:`tables.lazy.LazyGrid`), as float32 or float64
(:mod:`tables.precision`: tables we build default to float32, tables read from a file keep
its precision); queries always compute and return float64.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.brdf.base import BRDF, as_directions
from tables.errors import GridError
from tables.interpolate import (
    METHODS, interpolate_cubic, interpolate_flat, nearest_valid_index, pack_axes,
)
from tables.param import Parameterization
from tables.precision import DEFAULT_DTYPE, kept_dtype, value_dtype
from tables.support import nearest_nodes


def _as_values(values: Any, shape: tuple[int, ...], dtype: Any = None) -> Any:
    """Validate values (ndarray or lazy grid) against the grid shape, stored as ``dtype``.

    ``dtype=None`` keeps float32 and float64 input as it is (a table read from a file keeps
    the file's precision) and stores anything else (lists, integers, float16) as float64;
    otherwise ``dtype`` must be float32 or float64 (:func:`tables.precision.value_dtype`).
    """
    want = None if dtype is None else value_dtype(dtype)
    if hasattr(values, "read_slabs"):
        if tuple(values.shape[:-1]) != shape:
            raise GridError(f"values shape {values.shape} does not match grid shape {shape} + (C,)")
        return values if want is None or values.dtype == want else values.with_dtype(want)
    arr = np.asarray(values)
    with np.errstate(over="ignore"):  # beyond float32's range -> inf, refused by the constructor
        arr = arr.astype(kept_dtype(arr.dtype) if want is None else want, copy=False)
    if arr.shape == shape:
        arr = arr[..., None]
    if arr.shape[:-1] != shape or arr.shape[-1] < 1:
        raise GridError(f"values shape {arr.shape} does not match grid shape {shape} + (C,)")
    return np.ascontiguousarray(arr)


class Table(BRDF):
    """A tabulated BRDF.

    Parameters
    ----------
    param : Parameterization
        Axes and the direction map (:func:`tables.param.halfdiff3`, ...).
    values : array_like, shape ``param.shape + (C,)``
        f_r in ``units`` (default 1/sr) at the nodes.  Non-finite values must be masked.
    mask : array_like of bool, shape ``param.shape``, optional
        True where the cell is valid (measured, not blind); default all valid.
    method : {"nearest", "linear", "cubic"}
        Interpolation used by :meth:`eval` (see :mod:`tables.interpolate` for the rules).
    wavelengths_nm : sequence of float, optional
        Wavelength of each channel.
    units : str
        Units of the values (``"1/sr"``).
    provenance : mapping, optional
        Free-form description (source file, campaign spec, software version, seed...).
    uncertainty : array_like, shape like ``values``, optional
        One-sigma uncertainty of each value (same units).
    name : str
        Name of the table (its dataset group in a store).
    dtype : {None, float32, float64}
        Storage precision of ``values`` and ``uncertainty`` (:mod:`tables.precision`).
        None keeps float32 and float64 input as given (so a table read from a file keeps
        the file's precision) and stores other input as float64.  The builders
        (:meth:`from_brdf`, :func:`tables.gridding.grid`, codec decodes) default to float32.
        Queries compute and return float64 whatever the storage.

    Raises
    ------
    GridError
        Shapes that do not match the grid, non-finite valid values (also a float64 value
        beyond float32's range stored as float32); :class:`tables.errors.PrecisionError`
        for a ``dtype`` other than float32 or float64.
    """

    def __init__(self, param: Parameterization, values: ArrayLike, mask: ArrayLike | None = None, *,
                 method: str = "linear", wavelengths_nm=None, units: str = "1/sr",
                 provenance: Mapping[str, Any] | None = None, uncertainty: ArrayLike | None = None,
                 name: str = "table", dtype: Any = None) -> None:
        if not isinstance(param, Parameterization):
            raise GridError(f"param must be a Parameterization; got {type(param).__name__}")
        if method not in METHODS:
            raise GridError(f"unknown interpolation method {method!r}; allowed {METHODS}")
        self.param = param
        self.values = _as_values(values, param.shape, dtype)
        self.channels = int(self.values.shape[-1])
        self.mask = self._check_mask(mask)
        if isinstance(self.values, np.ndarray) and not np.all(np.isfinite(self.values[self.mask])):
            hint = " (float32 holds at most 3.4e38: pass dtype=np.float64)" if self.dtype == np.float32 else ""
            raise GridError(f"values must be finite in every valid cell (mask the others){hint}")
        self.uncertainty = None if uncertainty is None else _as_values(uncertainty, param.shape, self.dtype)
        self.method = method
        self.wavelengths_nm = None if wavelengths_nm is None else tuple(float(w) for w in wavelengths_nm)
        if self.wavelengths_nm is not None and len(self.wavelengths_nm) != self.channels:
            raise GridError(f"{len(self.wavelengths_nm)} wavelengths for {self.channels} channels")
        self.units = units
        self.provenance = dict(provenance or {})
        self.name = name
        self.is_reciprocal = param.reciprocal
        self.is_isotropic = param.isotropic
        self._grid = pack_axes(param.axes)
        self._fallback: NDArray[np.int64] | None = None

    @property
    def dtype(self) -> np.dtype:
        """Storage precision of :attr:`values` (float32 or float64)."""
        return np.dtype(self.values.dtype)

    @classmethod
    def from_brdf(cls, brdf: BRDF, param: Parameterization, *, assume: tuple[str, ...] = (),
                  dtype: Any = DEFAULT_DTYPE, **kw: Any) -> "Table":
        """Tabulate any BRDF at the nodes of ``param`` (cells whose node is below the horizon
        are masked), stored as ``dtype`` (float32 by default, float64 on request; the model
        is evaluated in float64 and rounded once).  Other keyword arguments go to the
        constructor.

        A layout that folds by reciprocity or isotropy takes only a sample that declares it
        (``brdf.is_reciprocal``, ``brdf.is_isotropic``), or one named in ``assume``
        (``("reciprocal",)``, ``("isotropic",)``) by a caller who accepts the fold's error;
        :func:`tables.param.layout_for` picks the layout a sample allows.

        Raises
        ------
        GridError
            The layout folds a symmetry the sample does not declare.
        PrecisionError
            ``dtype`` is not float32 or float64.
        """
        dtype = value_dtype(dtype)
        check_folds(brdf, param, assume)
        values, mask = node_values(brdf, *param.directions(param.node_coords()))
        kw.setdefault("wavelengths_nm", getattr(brdf, "wavelengths_nm", None))
        kw.setdefault("provenance", {"source": repr(brdf)})
        return cls(param, values, mask, dtype=dtype, **kw)

    def _check_mask(self, mask) -> NDArray[np.bool_]:
        shape = self.param.shape
        if mask is None:
            return np.ones(shape, dtype=bool)
        m = np.asarray(mask)
        if m.shape != shape or m.dtype.kind not in "bui":
            raise GridError(f"mask must be a boolean array of shape {shape}; got {m.dtype} {m.shape}")
        return np.ascontiguousarray(m.astype(bool))

    def __repr__(self) -> str:
        return (f"Table({self.name!r}, {self.param!r}, channels={self.channels}, "
                f"valid={int(self.mask.sum())}/{self.mask.size}, method={self.method!r})")

    @property
    def axes(self):
        """The axes of the parameterization."""
        return self.param.axes

    @property
    def is_lazy(self) -> bool:
        """True when values are read from a file on demand."""
        return not isinstance(self.values, np.ndarray)

    def to_dask(self) -> Any:
        """The values ``grid + (C,)`` as a ``dask.array`` (storage precision): one block per
        storage chunk for a table read lazily (:meth:`tables.lazy.LazyGrid.to_dask`), one per
        axis-0 slab otherwise.  For whole-table work on tables larger than memory
        (:mod:`tables.outofcore`)."""
        if self.is_lazy:
            return self.values.to_dask()
        import dask.array as da

        return da.from_array(self.values, chunks=(1,) + self.values.shape[1:])

    def with_method(self, method: str) -> "Table":
        """A table sharing this one's data but interpolating with ``method``."""
        t = Table.__new__(Table)
        t.__dict__.update(self.__dict__)
        if method not in METHODS:
            raise GridError(f"unknown interpolation method {method!r}; allowed {METHODS}")
        t.method = method
        return t

    # ------------------------------------------------------------------ queries
    def lookup(self, coords: ArrayLike, method: str | None = None) -> NDArray[np.float64]:
        """Interpolate at grid coordinates ``(..., D) -> (..., C)`` (no-support -> nearest valid).

        The result is float64 whatever the storage precision :attr:`dtype`."""
        q = np.asarray(coords, dtype=np.float64)
        if q.ndim == 0 or q.shape[-1] != self.param.ndim:
            raise GridError(f"coordinates must have shape (..., {self.param.ndim}); got {q.shape}")
        rows = np.ascontiguousarray(q.reshape(-1, self.param.ndim))
        out = np.empty((rows.shape[0], self.channels))
        self._lookup_rows(rows, method or self.method, out)
        return out.reshape(q.shape[:-1] + (self.channels,))

    def _lookup_rows(self, rows: NDArray, method: str, out: NDArray) -> None:
        if self.is_lazy:
            self._lookup_lazy(rows, method, out)
        else:
            self._lookup_dense(self.values, self.mask, self._grid, rows, method, out)
        bad = ~np.isfinite(out[:, 0])
        if np.any(bad):
            out[bad] = self._nearest_valid_values(rows[bad])
        if method == "cubic":
            np.maximum(out, 0.0, out=out)  # splines may overshoot below 0; f_r >= 0

    def _lookup_dense(self, values, mask, grid, rows, method, out) -> None:
        flat = values.reshape(-1, self.channels)
        fmask = None if mask.all() else mask.reshape(-1)
        if method == "cubic":
            out[:] = interpolate_cubic(self.param.axes, values, rows, fmask)
        else:
            interpolate_flat(grid, flat, fmask, rows, method, out)

    def _lookup_lazy(self, rows, method, out) -> None:
        """Interpolate from the slabs each group of queries falls between
        (:meth:`tables.lazy.LazyGrid.slab_groups`), one group at a time."""
        if method == "cubic":
            raise GridError("cubic interpolation needs the whole table in memory; open it with "
                            "tables.open(path, lazy=False) or query it with method='linear'")
        rest = tuple(self.param.axes[1:])
        for sel, sub_axis, sub_rows, idx, vals in self.values.slab_groups(self.param.axes[0], rows):
            sub_out = np.empty((sel.size, self.channels))
            self._lookup_dense(vals, self.mask[idx], pack_axes((sub_axis,) + rest), sub_rows, method, sub_out)
            out[sel] = sub_out

    def nearest_valid_cells(self) -> NDArray[np.int64]:
        """For every cell (flat index), the flat index of the nearest valid one (computed once)."""
        if self._fallback is None:
            self._fallback = nearest_valid_index(self.mask)
        return self._fallback

    def _nearest_valid_values(self, rows: NDArray) -> NDArray[np.float64]:
        """Value of the valid cell nearest (index space) to the nearest node of each row."""
        node = nearest_nodes(self.param.axes, rows) @ np.asarray(self._grid.stride, dtype=np.int64)
        cells = self.nearest_valid_cells()[node]
        if self.is_lazy:
            return self.values.read_cells(cells)
        return self.values.reshape(-1, self.channels)[cells]

    def _eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        up = (wi[:, 2] > 0.0) & (wo[:, 2] > 0.0)
        if up.all() and out.flags.c_contiguous:  # the common case: no masked copies
            self._lookup_rows(self.param.coords(wi, wo), self.method, out)
            return
        out[:] = 0.0
        if not np.any(up):
            return
        coords = self.param.coords(wi[up], wo[up])
        res = np.empty((coords.shape[0], self.channels))
        self._lookup_rows(coords, self.method, res)
        out[up] = res

    # ------------------------------------------------------------------ derived quantities
    def albedo(self, wi: ArrayLike, n_theta: int = 48, n_phi: int = 96) -> NDArray[np.float64]:
        """Directional albedo ρ(wi) = ∫ f_r(wi, wo) cos θo dωo (Nicodemus 1977, Eq. 11).

        Gauss-Legendre in μ = cos θo (``n_theta`` points) times the trapezoid rule in φo
        (``n_phi`` points, exact for periodic integrands to their bandwidth).

        Parameters
        ----------
        wi : array_like, shape (..., 3)

        Returns
        -------
        ndarray, shape (..., C), dimensionless
        """
        return directional_albedo(self, wi, n_theta, n_phi)

    def slice(self, method: str | None = None, **fixed: float) -> NDArray[np.float64]:
        """Values on the nodes of the free axes with the named axes fixed (grid coordinates).

        Example: ``halfdiff3`` ``table.slice(phi_d=math.pi/2)`` is a θh x θd image
        ``(n_theta_h, n_theta_d, C)`` interpolated along φd.

        Returns
        -------
        ndarray, shape ``(n_free_0, ..., n_free_k, C)``
        """
        names = [a.name for a in self.param.axes]
        unknown = set(fixed) - set(names)
        if unknown:
            raise GridError(f"unknown axis {sorted(unknown)}; axes are {names}")
        free = [a for a in self.param.axes if a.name not in fixed]
        mesh = np.meshgrid(*[a.nodes for a in free], indexing="ij") if free else []
        shape = tuple(a.size for a in free)
        coords = np.empty(shape + (len(names),))
        k = 0
        for d, name in enumerate(names):
            if name in fixed:
                coords[..., d] = float(fixed[name])
            else:
                coords[..., d] = mesh[k]
                k += 1
        return self.lookup(coords, method)

    def hemisphere(self, wi: ArrayLike, size: int = 64) -> NDArray[np.float64]:
        """f_r over the outgoing hemisphere for one wi, as a projected-disk image.

        Pixel (row, col) ↦ wo with (x, y) = ((col + ½)/size·2 - 1, 1 - (row + ½)/size·2),
        z = sqrt(1 - x² - y²); pixels outside the unit disk are 0.  Shape (size, size, C).
        """
        return hemisphere_image(self, wi, size)


def node_values(brdf: BRDF, wi: NDArray, wo: NDArray) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """A table's values at nodes of directions ``wi``, ``wo`` (..., 3), and their mask.

    Returns
    -------
    values : ndarray, shape (..., C)
        ``brdf.eval`` (float64, 1/sr), 0 where the node is below the horizon.
    mask : ndarray of bool, shape (...)
        True where both directions are above the horizon.
    """
    mask = (wi[..., 2] > 0.0) & (wo[..., 2] > 0.0)
    return np.where(mask[..., None], brdf.eval(wi, wo), 0.0), mask


def check_folds(brdf: object, param: Parameterization, assume: tuple[str, ...] = ()) -> None:
    """Refuse a layout that folds a symmetry (reciprocity, isotropy) ``brdf`` does not declare.

    Raises
    ------
    GridError
        ``param`` folds by a symmetry that is neither declared (``brdf.is_reciprocal``,
        ``brdf.is_isotropic``) nor named in ``assume``.
    """
    for name, folds in (("reciprocal", param.reciprocal), ("isotropic", param.isotropic)):
        if folds and not getattr(brdf, f"is_{name}", False) and name not in assume:
            raise GridError(f"{param.kind} folds by {name} symmetry, which {brdf!r:.80} does not declare "
                            f"(measured data never declare reciprocity); use tables.layout_for(brdf) "
                            f"or pass assume=({name!r},)")


def directional_albedo(brdf: BRDF, wi: ArrayLike, n_theta: int = 48, n_phi: int = 96) -> NDArray[np.float64]:
    """Directional albedo of any BRDF by Gauss-Legendre x trapezoid quadrature; see :meth:`Table.albedo`."""
    wi = as_directions(wi, "wi")
    x, w = np.polynomial.legendre.leggauss(n_theta)
    mu = 0.5 * (x + 1.0)
    w_mu = 0.5 * w
    phi = (np.arange(n_phi) + 0.5) * (2.0 * math.pi / n_phi)
    sin_t = np.sqrt(1.0 - mu * mu)
    wo = np.stack(np.broadcast_arrays(sin_t[:, None] * np.cos(phi), sin_t[:, None] * np.sin(phi),
                                      mu[:, None]), axis=-1)  # (n_theta, n_phi, 3)
    lead = wi.shape[:-1]
    shape = lead + wo.shape
    f = brdf.eval(np.broadcast_to(wi.reshape(lead + (1, 1, 3)), shape), np.broadcast_to(wo, shape))
    weights = (w_mu * mu)[:, None] * (2.0 * math.pi / n_phi)
    return np.einsum("...tpc,tp->...c", f, weights)


def hemisphere_image(brdf: BRDF, wi: ArrayLike, size: int = 64) -> NDArray[np.float64]:
    """f_r(wi, wo) over the projected outgoing hemisphere; see :meth:`Table.hemisphere`."""
    wi = as_directions(wi, "wi")
    if wi.shape != (3,):
        raise GridError(f"hemisphere needs a single wi of shape (3,); got {wi.shape}")
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    x, y = np.meshgrid(c, -c)
    r2 = x * x + y * y
    inside = r2 < 1.0
    wo = np.stack([x[inside], y[inside], np.sqrt(1.0 - r2[inside])], axis=-1)
    wo /= np.linalg.norm(wo, axis=-1, keepdims=True)
    img = np.zeros((size, size, brdf.channels))
    img[inside] = brdf.eval(np.broadcast_to(wi, wo.shape), wo)
    return img
