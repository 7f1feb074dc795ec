"""Warped tables: the adaptive parameterization of Dupuy & Jakob (2018) as a first-class table.

A :class:`WarpGrid` holds the geometry of the parameterization: a grid of incident
directions (θi, φi), a tabulated NDF D on unit coordinates u = (sqrt(θh/(π/2)), (φh+π)/(2π))
of the half vector, its projected area σ(w) = ∫ D(h) max(0, h·w) dωh (Sec. 4) and, per
incident slice, the visible-NDF density D_wi(h) = D(h) max(0, h·wi)/σ(wi) over u (Sec. 5).
The unit square is mapped through the visible NDF's marginal/conditional CDFs to a half
vector h and then to wo = 2 (wi·h) h - wi, so the nodes of a regular grid on the square
crowd into the specular lobe.

A :class:`WarpedTable` adds the values at those nodes, stored as the RGL format stores them
(Sec. 6): the quantity f_r cos θo, divided (``jacobian`` set) by the density D(h)/(4 σ(wi))
of the warp.  Its :meth:`~WarpedTable.eval` inverts the warp, interpolates bilinearly on the
square and linearly across incident slices, exactly as :mod:`tables.formats.rgl` evaluates
the database's files (it is the same kernel; :class:`tables.formats.rgl.RGLMaterial` is a
WarpedTable read from a file).

References
----------
J. Dupuy, W. Jakob, "An Adaptive Parameterization for Efficient Material Acquisition and
Rendering", ACM TOG 37(6), 2018 (Secs. 4-6).
E. Heitz, "Understanding the Masking-Shadowing Function in Microfacet-Based BRDFs", JCGT 3(2),
2014 (the visible normal distribution, Eq. 38; σ(w) = cos θ / G1(w), Eq. 7 and Sec. 5).
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.brdf.base import BRDF
from sim.brdf.microfacet import Distribution
from tables import _warped_kernels as wk
from tables._warped_kernels import GRAZING, NDF_TOLERANCE, check_ndf, model_ndf, recover_ndf
from tables.errors import GridError, TableError
from tables.formats._rgl_kernels import build_cdfs, rgl_eval_rows

__all__ = ["WarpGrid", "WarpedTable", "luminance", "check_ndf", "model_ndf", "recover_ndf", "NDF_TOLERANCE",
           "GRAZING", "REC709_Y"]

#: Rec. 709 luminance weights of linear RGB (what the database's ``luminance`` holds: measured
#: on the 8 shipped files, luminance = this · rgb within 2e-5 relative).
REC709_Y = (0.2126, 0.7152, 0.0722)


def _angles(name: str, values: ArrayLike, lo: float, hi: float) -> NDArray[np.float64]:
    a = np.atleast_1d(np.asarray(values, dtype=np.float64))
    if a.ndim != 1 or a.size == 0 or not np.all(np.isfinite(a)) or np.any(np.diff(a) <= 0.0):
        raise GridError(f"{name} must be a non-empty, finite, strictly increasing 1-D array; got {a!r}")
    if a[0] < lo - 1e-6 or a[-1] > hi + 1e-6:
        raise GridError(f"{name} must lie in [{lo:g}, {hi:g}] rad; got [{a[0]:g}, {a[-1]:g}]")
    return a


def _grid2(name: str, arr: ArrayLike) -> NDArray[np.float64]:
    a = np.asarray(arr, dtype=np.float64)
    if a.ndim != 2 or min(a.shape) < 2:
        raise GridError(f"{name} must be a 2-D grid with >= 2 nodes per axis; got shape {a.shape}")
    if not np.all(np.isfinite(a)) or np.any(a < 0.0):
        raise GridError(f"{name} must be finite and non-negative")
    return np.ascontiguousarray(a)


class WarpGrid:
    """Geometry of the adaptive parameterization: incident grid, D, σ, VNDF warp, square size.

    Parameters
    ----------
    theta_i : array_like, shape (T,)
        Incident polar angles of the slices, radians in [0, π/2], increasing.
    phi_i : array_like, shape (P,)
        Incident azimuths, radians in [-π, π]; one node (or two) means isotropic.
    ndf : array_like, shape (H, W)
        D in 1/sr on the unit coordinates of h.
    sigma : array_like, shape (H', W')
        σ(w), dimensionless, on the unit coordinates of w.
    vndf : array_like, shape (P, T, Hv, Wv)
        Visible-NDF density per slice on the unit coordinates of h (any positive scale:
        the warp normalizes each slice).
    resolution : (int, int)
        Nodes (height, width) of the unit square that carries the values.
    """

    def __init__(self, theta_i: ArrayLike, phi_i: ArrayLike, ndf: ArrayLike, sigma: ArrayLike,
                 vndf: ArrayLike, resolution: tuple[int, int]) -> None:
        self.theta_i = _angles("theta_i", theta_i, 0.0, 0.5 * math.pi)
        self.phi_i = _angles("phi_i", phi_i, -math.pi, math.pi)
        self.ndf, self.sigma = _grid2("ndf", ndf), _grid2("sigma", sigma)
        v = np.asarray(vndf, dtype=np.float64)
        lead = (self.phi_i.size, self.theta_i.size)
        if v.ndim != 4 or v.shape[:2] != lead or min(v.shape[2:]) < 2:
            raise GridError(f"vndf must have shape {lead} + (Hv, Wv) with Hv, Wv >= 2; got {v.shape}")
        if not np.all(np.isfinite(v)) or np.any(v < 0.0):
            raise GridError("vndf must be finite and non-negative")
        sh, sw = (int(r) for r in resolution)
        if min(sh, sw) < 2:
            raise GridError(f"resolution must be >= 2 nodes per axis; got {resolution}")
        self.vndf, self.resolution = np.ascontiguousarray(v), (sh, sw)
        self.isotropic = self.phi_i.size <= 2
        span = self.phi_i[-1] - self.phi_i[0]
        self.reduction = 0 if self.isotropic else int(round(2.0 * math.pi / span))
        vh, vw = v.shape[2:]
        raw = self.vndf.reshape(-1, vh * vw)
        self._density, self._cond = np.empty_like(raw), np.empty_like(raw)
        self._marg = np.empty((raw.shape[0], vh))
        build_cdfs(raw, vh, vw, self._density, self._marg, self._cond)

    @classmethod
    def from_ndf(cls, ndf: ArrayLike, theta_i: ArrayLike | None = None, phi_i: ArrayLike = (0.0,),
                 resolution: int = 32, vndf_resolution: int = 128,
                 sigma_shape: tuple[int, int] | None = None) -> "WarpGrid":
        """Build the warp of a tabulated NDF (validated by :func:`check_ndf`).

        Parameters
        ----------
        ndf : array_like, shape (H, W)
            D in 1/sr on the unit coordinates of h (isotropic: rows equal, H = 2 suffices).
        theta_i : array_like, optional
            Incident polar angles; default 8 nodes uniform over [0, π/2] (the database's count).
        phi_i : array_like
            Incident azimuths (default one: isotropic).
        resolution : int
            n of the n x n unit square (the database: 32 or 64).
        vndf_resolution : int
            Nodes per axis of the tabulated VNDF (the database: 128).
        sigma_shape : (int, int), optional
            Grid of σ (default the NDF's shape, as in the database).
        """
        theta = np.linspace(0.0, 0.5 * math.pi, 8) if theta_i is None else theta_i
        phi = _angles("phi_i", phi_i, -math.pi, math.pi)
        theta = _angles("theta_i", theta, 0.0, 0.5 * math.pi)
        d = check_ndf(ndf, isotropic=phi.size <= 2)
        sigma = wk.sigma_table(d, tuple(sigma_shape or d.shape))
        vndf = wk.vndf_table(d, sigma, np.minimum(theta, GRAZING), phi, phi.size <= 2,
                             (int(vndf_resolution), int(vndf_resolution)))
        return cls(theta, phi, d, sigma, vndf, (int(resolution), int(resolution)))

    @property
    def slices(self) -> tuple[int, int]:
        """(P, T): incident azimuths x polar angles."""
        return self.phi_i.size, self.theta_i.size

    def nodes(self) -> tuple[NDArray, NDArray, NDArray]:
        """Directions of every node and the warp's density there.

        Returns
        -------
        wi, wo : ndarray, shape (P, T, sh, sw, 3)
            Incident and outgoing unit directions (wo may point below the horizon).
        factor : ndarray, shape (P, T, sh, sw)
            D(h)/(4 σ(wi)) in 1/sr, as the format evaluates it from the tabulated grids.
        """
        shape = self.slices + self.resolution
        m = math.prod(shape)
        wi, wo, factor = np.empty((m, 3)), np.empty((m, 3)), np.empty(m)
        vh, vw = self.vndf.shape[2:]
        wk.node_rows(np.minimum(self.theta_i, GRAZING), self.phi_i, self.isotropic, self.ndf.reshape(1, -1),
                     *self.ndf.shape, self.sigma.reshape(1, -1), *self.sigma.shape, self._density, self._marg,
                     self._cond, vh, vw, *self.resolution, wi, wo, factor)
        return wi.reshape(shape + (3,)), wo.reshape(shape + (3,)), factor.reshape(shape)

    def eval_stored(self, wi: NDArray, wo: NDArray, jacobian: bool, spectra: NDArray, out: NDArray) -> None:
        """f_r at rows (M, 3) of (wi, wo) from stored values ``spectra`` (C, P·T, sh·sw) into out (M, C)."""
        rgl_eval_rows(wi, wo, self.isotropic, self.reduction, jacobian, self.phi_i, self.theta_i,
                      self.ndf.reshape(1, -1), *self.ndf.shape, self.sigma.reshape(1, -1), *self.sigma.shape,
                      self._density, self._marg, self._cond, *self.vndf.shape[2:], spectra, *self.resolution, out)


def luminance(values: NDArray, wavelengths_nm: Sequence[float] | None) -> NDArray[np.float64]:
    """Luminance of stored values (P, T, C, sh, sw) -> (P, T, sh, sw).

    RGB (C = 3, no wavelengths): Rec. 709 Y = 0.2126 R + 0.7152 G + 0.0722 B.  Spectral: the
    mean weighted by the CIE 1931 ȳ(λ) at the channels' wavelengths (λ in nm), taken from the
    piecewise-Gaussian multi-lobe fit of Wyman, Sloan & Shirley 2013 ("Simple Analytic
    Approximations to the CIE XYZ Color Matching Functions", JCGT 2(2)); the weights are
    normalized to sum 1, so a flat spectrum keeps its value.  One channel: the value itself.
    """
    c = values.shape[2]
    if wavelengths_nm is not None and c > 1:
        lam = np.asarray(wavelengths_nm, dtype=np.float64)

        def lobe(mu: float, s1: float, s2: float) -> NDArray:
            return np.exp(-0.5 * np.square((lam - mu) / np.where(lam < mu, s1, s2)))

        w = 0.821 * lobe(568.8, 46.9, 40.5) + 0.286 * lobe(530.9, 16.3, 31.1)
        w = w / w.sum() if w.sum() > 0 else np.full(c, 1.0 / c)
    elif c == 3:
        w = np.asarray(REC709_Y)
    else:
        w = np.full(c, 1.0 / c)
    return np.einsum("ptcyx,c->ptyx", values, w)


def _ndf_for(brdf: BRDF, ndf: ArrayLike | str | None, shape: tuple[int, int]) -> NDArray[np.float64]:
    """The NDF nodes from_brdf builds on: given, the model's D, or recovered by retro-reflection."""
    dist = getattr(brdf, "distribution", None)
    if ndf is None:
        ndf = "model" if isinstance(dist, Distribution) else "retro"
    if isinstance(ndf, str):
        if ndf == "retro":
            return recover_ndf(brdf, shape)
        if ndf == "model" and isinstance(dist, Distribution):
            return model_ndf(dist, shape)
        raise TableError(f"ndf={ndf!r}: allowed 'model' (microfacet models only), 'retro' or an array")
    return np.asarray(ndf, dtype=np.float64)


class WarpedTable(BRDF):
    """A BRDF tabulated on the VNDF-warped adaptive parameterization (Dupuy & Jakob 2018).

    Parameters
    ----------
    grid : WarpGrid
        The parameterization.
    values : array_like, shape (P, T, C, sh, sw)
        Stored values at the unit-square nodes: f_r cos θo, divided by D(h)/(4 σ(wi)) when
        ``jacobian`` (dimensionless then; 1/sr otherwise).  Must be finite.  Copied: the
        attribute ``values`` is a view of the array :meth:`eval` reads.
    jacobian : bool
        Whether values are divided by the warp's density (the database's files: yes).
    luminance : array_like, shape (P, T, sh, sw), optional
        The format's luminance of the values (default computed by :func:`luminance`).
    valid : array_like of bool, shape (P, T, sh, sw), optional
        Nodes that were measured (default all).
    filled : array_like of bool, shape (P, T, sh, sw), optional
        Nodes not measured (a blind pose) whose values were filled from their neighbours
        (default none); a node neither valid nor filled lies below the horizon and stores 0.
    wavelengths_nm : sequence of float, optional
        Wavelength of each channel (spectral tables).
    description : str
    provenance : mapping, optional

    Notes
    -----
    :meth:`eval` returns f_r in 1/sr without the cosine (it divides the format's f_r cos θo
    by cos θo), 0 below the horizon, never NaN; measured data are never assumed reciprocal.
    """

    is_reciprocal = False

    def __init__(self, grid: WarpGrid, values: ArrayLike, *, jacobian: bool = True,
                 luminance: ArrayLike | None = None, valid: ArrayLike | None = None,
                 filled: ArrayLike | None = None, wavelengths_nm: Sequence[float] | None = None,
                 description: str = "", provenance: Mapping[str, Any] | None = None) -> None:
        if not isinstance(grid, WarpGrid):
            raise GridError(f"grid must be a WarpGrid; got {type(grid).__name__}")
        v = np.asarray(values, dtype=np.float64)
        lead = grid.slices
        if v.ndim != 5 or v.shape[:2] != lead or v.shape[3:] != grid.resolution or v.shape[2] < 1:
            raise GridError(f"values must have shape {lead} + (C,) + {grid.resolution}; got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise GridError(f"values must be finite; {int(np.sum(~np.isfinite(v)))} are not")
        self.grid, self.jacobian, self.channels = grid, bool(jacobian), int(v.shape[2])
        # one copy, (C, P·T, sh·sw) as the kernel reads it; ``values`` is a view of it
        self._spectra = np.array(np.moveaxis(v, 2, 0), order="C").reshape(self.channels, lead[0] * lead[1], -1)
        self.values = np.moveaxis(self._spectra.reshape((self.channels,) + lead + grid.resolution), 0, 2)
        self.wavelengths_nm = None if wavelengths_nm is None else tuple(float(w) for w in wavelengths_nm)
        if self.wavelengths_nm is not None and len(self.wavelengths_nm) != self.channels:
            raise GridError(f"{len(self.wavelengths_nm)} wavelengths for {self.channels} channels")
        node_shape = lead + grid.resolution
        self.luminance = self._node_array("luminance", luminance, node_shape, np.float64)
        self.valid = self._node_array("valid", valid, node_shape, bool)
        self.filled = self._node_array("filled", np.zeros(node_shape, bool) if filled is None else filled,
                                       node_shape, bool)
        if np.any(self.valid & self.filled):
            raise GridError(f"{int(np.sum(self.valid & self.filled))} nodes are marked both measured and filled")
        self.description, self.provenance = str(description), dict(provenance or {})

    def _node_array(self, name: str, arr: ArrayLike | None, shape: tuple[int, ...], dtype: type) -> NDArray:
        if arr is None:
            return luminance(self.values, self.wavelengths_nm) if dtype is np.float64 else np.ones(shape, bool)
        a = np.asarray(arr)
        if a.shape != shape:
            raise GridError(f"{name} must have shape {shape}; got {a.shape}")
        return np.ascontiguousarray(a.astype(dtype))

    @classmethod
    def from_readings(cls, grid: WarpGrid, f_r: ArrayLike, *, jacobian: bool = True, **kw: Any) -> "WarpedTable":
        """A table from f_r (1/sr) measured at the nodes of ``grid`` (directions of :meth:`WarpGrid.nodes`).

        Parameters
        ----------
        f_r : array_like, shape (P, T, sh, sw, C)
            Readings at the nodes; nodes whose wo is below the horizon store 0 and are invalid.
        jacobian : bool
            Store f_r cos θo / (D(h)/(4 σ(wi))) (True, the database's choice) or f_r cos θo.
        """
        _, wo, factor = grid.nodes()
        f = np.asarray(f_r, dtype=np.float64)
        if f.shape[:-1] != factor.shape:
            raise GridError(f"readings must have shape {factor.shape} + (C,); got {f.shape}")
        up = wo[..., 2] > 0.0
        if np.any(up & (factor <= 0.0)) and jacobian:
            raise TableError("the warp's density D/(4σ) is 0 at a node above the horizon")
        scale = np.where(up, wo[..., 2] / np.where(factor > 0.0, factor, 1.0) if jacobian else wo[..., 2], 0.0)
        stored = np.moveaxis(np.where(up[..., None], f, 0.0) * scale[..., None], -1, 2)
        kw.setdefault("valid", up & np.all(np.isfinite(f), axis=-1))
        return cls(grid, stored, jacobian=jacobian, **kw)

    @classmethod
    def from_brdf(cls, brdf: BRDF, ndf: ArrayLike | str | None = None, *, theta_i: ArrayLike | None = None,
                  phi_i: ArrayLike = (0.0,), resolution: int = 32, ndf_shape: tuple[int, int] = (2, 128),
                  vndf_resolution: int = 128, **kw: Any) -> "WarpedTable":
        """Tabulate any BRDF (a model or a table) on its own adaptive parameterization.

        Parameters
        ----------
        brdf : BRDF
        ndf : {None, "model", "retro"} or array_like (n_phi_h, n_theta_h)
            The NDF the warp follows: the model's D for a microfacet model ("model", the
            default for them), recovered from retro-reflection (:func:`recover_ndf`, the
            default otherwise), or a given table (validated by :func:`check_ndf`).
        theta_i, phi_i, resolution, vndf_resolution
            As :meth:`WarpGrid.from_ndf`.
        ndf_shape : (int, int)
            Grid of the model's or the recovered NDF (the database: (2, 128)).
        **kw
            Passed to the constructor (``description``, ``provenance``...).
        """
        d = _ndf_for(brdf, ndf, tuple(ndf_shape))
        grid = WarpGrid.from_ndf(d, theta_i, phi_i, resolution, vndf_resolution)
        wi, wo, _ = grid.nodes()
        f = brdf.eval(wi, wo)
        kw.setdefault("wavelengths_nm", getattr(brdf, "wavelengths_nm", None))
        kw.setdefault("provenance", {"source": repr(brdf)})
        return cls.from_readings(grid, f, **kw)

    def __repr__(self) -> str:
        p, t = self.grid.slices
        sh, sw = self.grid.resolution
        return f"WarpedTable({p}x{t} slices, {sh}x{sw} nodes, channels={self.channels}, {self.description!r})"

    @property
    def isotropic(self) -> bool:
        """True when the incident grid has one (or two) azimuths (the format's rule)."""
        return self.grid.isotropic

    @property
    def is_isotropic(self) -> bool:
        """Declared isotropy: as the grid (or the file) says.  Reciprocity is never declared."""
        return self.grid.isotropic

    @property
    def nbytes(self) -> int:
        """Bytes of the arrays as stored (float32, the format's type): D, σ, VNDF, luminance, values, valid."""
        g = self.grid
        floats = g.ndf.size + g.sigma.size + g.vndf.size + self.luminance.size + self.values.size
        return 4 * (floats + g.theta_i.size + g.phi_i.size) + (self.valid.size + 7) // 8

    def _eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        self.grid.eval_stored(wi, wo, self.jacobian, self._spectra, out)
