"""Grid axes and the parameterizations that map direction pairs to grid coordinates.

A :class:`Parameterization` is a named tuple of :class:`Axis` objects plus a map from
direction pairs ``(wi, wo)`` to *physical* coordinates (angles in radians) and back.  Each
axis then maps its physical coordinate to a *grid coordinate* through its warp; nodes and
interpolation live in grid coordinates, so a warped axis interpolates in warped space.

Parameterizations
-----------------
``spherical4``
    (θi, φi, θo, φo): incident and outgoing spherical angles; φ axes periodic over 2π.
``halfdiff3``
    (θh, θd, φd) of Rusinkiewicz (1998, Sec. 3) for isotropic materials; θh has the
    square-root warp u = sqrt(θh / (π/2)) and φd is folded into [0, π) by reciprocity
    (swapping wi and wo sends φd to φd + π).  With 90 x 90 x 180 cells this is the MERL
    layout (Matusik et al. 2003): bin i of an axis covers grid coordinates
    [lo + i·step, lo + (i+1)·step) and its node sits at the cell centre.
``halfdiff3u``
    The same (θh, θd, φd) for isotropic materials that are *not* reciprocal, unfolded: φd
    over [0, 2π).  The default for measured data, whose f(wi, wo) and f(wo, wi) differ by
    more than their noise (4-74 % on the RGL-EPFL files): folding φd would average the two.
``halfdiff4``
    (θh, φh, θd, φd) for anisotropic materials, θh warped as above, φh and φd periodic over 2π.

:func:`layout_for` picks the half/difference layout a BRDF's declared symmetries allow
(``is_reciprocal``, ``is_isotropic``): a table folds only what its sample declares.

References
----------
S. Rusinkiewicz, "A New Change of Variables for Efficient BRDF Representation", EGWR 1998.
W. Matusik, H. Pfister, M. Brand, L. McMillan, "A Data-Driven Reflectance Model",
SIGGRAPH 2003 (the MERL table layout).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.geometry import cartesian_to_spherical, from_half_diff, spherical_to_cartesian, to_half_diff
from sim.numerics import SERIAL_BELOW_ROWS
from tables._param_kernels import halfdiff3_coords, halfdiff3_coords_serial
from tables.errors import GridError

HALF_PI = 0.5 * math.pi
TWO_PI = 2.0 * math.pi

#: Warps by name: (physical -> grid, grid -> physical).  ``sqrt``: u = sqrt(θ / (π/2)).
WARPS: dict[str, tuple[Callable[[NDArray], NDArray], Callable[[NDArray], NDArray]]] = {
    "identity": (lambda x: x, lambda u: u),
    "sqrt": (lambda x: np.sqrt(np.maximum(x, 0.0) / HALF_PI), lambda u: np.square(u) * HALF_PI),
}


@dataclass(frozen=True, eq=False)
class Axis:
    """One grid axis.

    Parameters
    ----------
    name : str
        Physical quantity, e.g. ``"theta_h"``.
    nodes : array_like, shape (n,)
        Strictly increasing node positions in grid coordinates (after the warp).
    period : float
        Period in grid coordinates for a periodic axis (nodes must span less than it), or 0
        for a clamped axis (queries outside [nodes[0], nodes[-1]] take the edge value).
    warp : str
        Key of :data:`WARPS`; grid coordinate = warp(physical).
    units : str
        Units of the physical coordinate (``"rad"``).
    """

    name: str
    nodes: NDArray[np.float64]
    period: float = 0.0
    warp: str = "identity"
    units: str = "rad"
    uniform: bool = field(init=False)

    def __post_init__(self) -> None:
        nodes = np.ascontiguousarray(np.asarray(self.nodes, dtype=np.float64))
        if nodes.ndim != 1 or nodes.size == 0:
            raise GridError(f"axis {self.name!r}: nodes must be a non-empty 1-D array; got shape {nodes.shape}")
        if not np.all(np.isfinite(nodes)) or np.any(np.diff(nodes) <= 0.0):
            raise GridError(f"axis {self.name!r}: nodes must be finite and strictly increasing")
        if self.warp not in WARPS:
            raise GridError(f"axis {self.name!r}: unknown warp {self.warp!r}; allowed {sorted(WARPS)}")
        period = float(self.period)
        if not (math.isfinite(period) and period >= 0.0):
            raise GridError(f"axis {self.name!r}: period must be finite and >= 0; got {self.period!r}")
        if period > 0.0 and nodes[-1] - nodes[0] >= period:
            raise GridError(f"axis {self.name!r}: nodes span {nodes[-1] - nodes[0]:g} >= period {period:g}")
        steps = np.diff(nodes)
        uniform = nodes.size < 3 or bool(np.all(np.abs(steps - steps.mean()) <= 1e-12 * abs(steps.mean())))
        object.__setattr__(self, "nodes", nodes)
        object.__setattr__(self, "period", period)
        object.__setattr__(self, "uniform", uniform)

    @property
    def size(self) -> int:
        """Number of nodes n."""
        return int(self.nodes.size)

    def to_grid(self, x: ArrayLike) -> NDArray[np.float64]:
        """Physical coordinate (radians) to grid coordinate, any shape."""
        return WARPS[self.warp][0](np.asarray(x, dtype=np.float64))

    def to_physical(self, u: ArrayLike) -> NDArray[np.float64]:
        """Grid coordinate to physical coordinate (radians), any shape."""
        return WARPS[self.warp][1](np.asarray(u, dtype=np.float64))

    def describe(self) -> dict:
        """Plain-dict description (what the HDF5 store writes as attributes)."""
        return {"name": self.name, "period": self.period, "warp": self.warp, "units": self.units}


def cell_axis(name: str, n: int, lo: float, hi: float, periodic: bool = False, warp: str = "identity") -> Axis:
    """Axis of ``n`` equal cells over grid coordinates [lo, hi) with nodes at cell centres.

    Bin i covers [lo + i·s, lo + (i+1)·s), s = (hi - lo)/n, so ``floor((u - lo)/s)`` is the
    bin of grid coordinate u (the MERL indexing rule); a periodic axis has period hi - lo.
    """
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
        raise GridError(f"axis {name!r}: cell count must be an integer >= 1; got {n!r}")
    step = (hi - lo) / n
    nodes = lo + (np.arange(n) + 0.5) * step
    return Axis(name, nodes, period=(hi - lo) if periodic else 0.0, warp=warp)


class Parameterization:
    """Base class: a name, axes, and the direction <-> physical-coordinate maps.

    Subclasses set :attr:`kind` and :attr:`axis_names` and implement :meth:`_physical`
    (``wi, wo (M,3) -> tuple of D arrays (M,)``) and :meth:`_directions` (the inverse).
    """

    kind: str = ""
    axis_names: tuple[str, ...] = ()
    #: Whether every table on this parameterization is exactly reciprocal / isotropic.
    reciprocal: bool = False
    isotropic: bool = False

    def __init__(self, axes: Sequence[Axis]) -> None:
        axes = tuple(axes)
        names = tuple(a.name for a in axes)
        if names != self.axis_names:
            raise GridError(f"{self.kind}: axes must be named {self.axis_names}; got {names}")
        self.axes = axes

    def __repr__(self) -> str:
        sizes = "x".join(str(a.size) for a in self.axes)
        return f"{type(self).__name__}({sizes})"

    @property
    def shape(self) -> tuple[int, ...]:
        """Grid shape (n_0, ..., n_{D-1})."""
        return tuple(a.size for a in self.axes)

    @property
    def ndim(self) -> int:
        """Number of axes D."""
        return len(self.axes)

    def coords(self, wi: NDArray, wo: NDArray) -> NDArray[np.float64]:
        """Grid coordinates of direction pairs: ``(M, 3), (M, 3) -> (M, D)``."""
        # + 0.0 turns -0.0 into +0.0, so that atan2 gives φ = 0 (not π) on the z axis
        phys = self._physical(np.asarray(wi, dtype=np.float64) + 0.0, np.asarray(wo, dtype=np.float64) + 0.0)
        out = np.empty((np.shape(phys[0])[0], self.ndim), dtype=np.float64)
        for d, (axis, x) in enumerate(zip(self.axes, phys)):
            out[:, d] = axis.to_grid(x)
        return out

    def directions(self, coords: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Direction pairs at grid coordinates: ``(..., D) -> (..., 3), (..., 3)``."""
        coords = np.asarray(coords, dtype=np.float64)
        if coords.shape[-1:] != (self.ndim,):
            raise GridError(f"{self.kind}: coordinates must have shape (..., {self.ndim}); got {coords.shape}")
        phys = [a.to_physical(coords[..., d]) for d, a in enumerate(self.axes)]
        return self._directions(*phys)

    def node_coords(self) -> NDArray[np.float64]:
        """Grid coordinates of every node, shape ``shape + (D,)`` (C order)."""
        mesh = np.meshgrid(*[a.nodes for a in self.axes], indexing="ij")
        return np.stack(mesh, axis=-1)

    def describe(self) -> dict:
        """Plain-dict description of the parameterization (stored as HDF5 attributes)."""
        return {"kind": self.kind, "axes": [a.describe() for a in self.axes]}

    def _physical(self, wi: NDArray, wo: NDArray) -> tuple[NDArray, ...]:
        raise NotImplementedError

    def _directions(self, *phys: NDArray) -> tuple[NDArray, NDArray]:
        raise NotImplementedError


class Spherical4(Parameterization):
    """(θi, φi, θo, φo) in radians; θ clamped to [0, π/2], φ periodic over 2π."""

    kind = "spherical4"
    axis_names = ("theta_i", "phi_i", "theta_o", "phi_o")

    def _physical(self, wi, wo):
        ti, pi_ = cartesian_to_spherical(wi)
        to, po = cartesian_to_spherical(wo)
        return ti, pi_, to, po

    def _directions(self, ti, pi_, to, po):
        return spherical_to_cartesian(ti, pi_), spherical_to_cartesian(to, po)


class _IsotropicHalfDiff(Parameterization):
    """(θh, θd, φd) of an isotropic material; :meth:`coords` is one fused kernel for the
    standard warps (θh square-root, θd and φd none), bit-identical to the generic path."""

    axis_names = ("theta_h", "theta_d", "phi_d")
    isotropic = True

    def coords(self, wi: NDArray, wo: NDArray) -> NDArray[np.float64]:
        if tuple(a.warp for a in self.axes) != ("sqrt", "identity", "identity"):
            return super().coords(wi, wo)
        wi = np.ascontiguousarray(wi, dtype=np.float64).reshape(-1, 3)
        wo = np.ascontiguousarray(wo, dtype=np.float64).reshape(-1, 3)
        out = np.empty((wi.shape[0], 3))
        serial = wi.shape[0] < SERIAL_BELOW_ROWS or numba.get_num_threads() == 1
        (halfdiff3_coords_serial if serial else halfdiff3_coords)(wi, wo, bool(self.reciprocal), out)
        return out

    def _physical(self, wi, wo):
        th, _, td, pd = to_half_diff(wi, wo, azimuth_h=False)
        return th, td, np.mod(pd, math.pi if self.reciprocal else TWO_PI)

    def _directions(self, th, td, pd):
        return from_half_diff(th, np.zeros_like(th), td, pd)


class HalfDiff3(_IsotropicHalfDiff):
    """Isotropic Rusinkiewicz (θh, θd, φd) with φd folded into [0, π) (the MERL layout)."""

    kind = "halfdiff3"
    reciprocal = True


class HalfDiff3Unfolded(_IsotropicHalfDiff):
    """Isotropic Rusinkiewicz (θh, θd, φd) with φd over [0, 2π): no reciprocity assumed."""

    kind = "halfdiff3u"


class HalfDiff4(Parameterization):
    """Anisotropic Rusinkiewicz (θh, φh, θd, φd); φh and φd periodic over 2π."""

    kind = "halfdiff4"
    axis_names = ("theta_h", "phi_h", "theta_d", "phi_d")

    def _physical(self, wi, wo):
        return to_half_diff(wi, wo)

    def _directions(self, th, ph, td, pd):
        return from_half_diff(th, ph, td, pd)


KINDS: dict[str, type[Parameterization]] = {c.kind: c for c in (Spherical4, HalfDiff3, HalfDiff3Unfolded, HalfDiff4)}


def spherical4(n_theta_i: int = 45, n_phi_i: int = 90, n_theta_o: int = 45, n_phi_o: int = 90) -> Spherical4:
    """Cell-centred spherical grid: θ over [0, π/2] (clamped), φ over [0, 2π) (periodic)."""
    return Spherical4([
        cell_axis("theta_i", n_theta_i, 0.0, HALF_PI), cell_axis("phi_i", n_phi_i, 0.0, TWO_PI, True),
        cell_axis("theta_o", n_theta_o, 0.0, HALF_PI), cell_axis("phi_o", n_phi_o, 0.0, TWO_PI, True),
    ])


def halfdiff3(n_theta_h: int = 90, n_theta_d: int = 90, n_phi_d: int = 180) -> HalfDiff3:
    """Cell-centred isotropic half/diff grid; the defaults are the MERL layout.

    θh: ``n_theta_h`` cells over u = sqrt(θh/(π/2)) ∈ [0, 1); θd: cells over [0, π/2);
    φd: cells over [0, π), periodic.
    """
    return HalfDiff3([
        cell_axis("theta_h", n_theta_h, 0.0, 1.0, warp="sqrt"),
        cell_axis("theta_d", n_theta_d, 0.0, HALF_PI),
        cell_axis("phi_d", n_phi_d, 0.0, math.pi, True),
    ])


def halfdiff3u(n_theta_h: int = 90, n_theta_d: int = 90, n_phi_d: int = 360) -> HalfDiff3Unfolded:
    """Cell-centred isotropic half/diff grid without the reciprocity fold (φd over [0, 2π)).

    Axes as :func:`halfdiff3` except φd: ``n_phi_d`` cells over [0, 2π), periodic.  At the
    same φd resolution it has twice the cells of the MERL layout.
    """
    return HalfDiff3Unfolded([
        cell_axis("theta_h", n_theta_h, 0.0, 1.0, warp="sqrt"),
        cell_axis("theta_d", n_theta_d, 0.0, HALF_PI),
        cell_axis("phi_d", n_phi_d, 0.0, TWO_PI, True),
    ])


def layout_for(brdf: object, n_theta_h: int = 90, n_theta_d: int = 90, n_phi_d: int = 180,
               n_phi_h: int = 360) -> Parameterization:
    """The half/difference layout that folds only what ``brdf`` declares.

    ``n_phi_d`` is the φd cell count over [0, π); the unfolded layouts get twice as many
    over [0, 2π), so the φd resolution is the same whichever is chosen.

    Returns
    -------
    Parameterization
        :func:`halfdiff3` for declared isotropic and reciprocal samples (the MERL layout),
        :func:`halfdiff3u` for isotropic ones that do not declare reciprocity (measured
        data), :func:`halfdiff4` for the rest.
    """
    if getattr(brdf, "is_isotropic", False):
        if getattr(brdf, "is_reciprocal", False):
            return halfdiff3(n_theta_h, n_theta_d, n_phi_d)
        return halfdiff3u(n_theta_h, n_theta_d, 2 * n_phi_d)
    return halfdiff4(n_theta_h, n_phi_h, n_theta_d, 2 * n_phi_d)


def halfdiff4(n_theta_h: int = 90, n_phi_h: int = 360, n_theta_d: int = 90, n_phi_d: int = 360) -> HalfDiff4:
    """Cell-centred anisotropic half/diff grid (θh warped; φh, φd periodic over 2π)."""
    return HalfDiff4([
        cell_axis("theta_h", n_theta_h, 0.0, 1.0, warp="sqrt"),
        cell_axis("phi_h", n_phi_h, 0.0, TWO_PI, True),
        cell_axis("theta_d", n_theta_d, 0.0, HALF_PI),
        cell_axis("phi_d", n_phi_d, 0.0, TWO_PI, True),
    ])


def from_description(kind: str, axes: Sequence[tuple[dict, ArrayLike]]) -> Parameterization:
    """Rebuild a parameterization from :meth:`Parameterization.describe` output plus nodes.

    Raises
    ------
    GridError
        Unknown kind, or axes that do not fit it.
    """
    if kind not in KINDS:
        raise GridError(f"unknown parameterization {kind!r}; allowed {sorted(KINDS)}")
    built = [Axis(d["name"], nodes, float(d.get("period", 0.0)), str(d.get("warp", "identity")),
                  str(d.get("units", "rad"))) for d, nodes in axes]
    return KINDS[kind](built)
