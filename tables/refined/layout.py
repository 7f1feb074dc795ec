"""The coordinates of a locally refined table: which axes, their ranges, poses and measure.

A :class:`RefinedLayout` is a box in the sample's own coordinates, with the symmetries the
sample declares already taken out:

* ``"iso3"``: (θi, θo, |φo − φi|) over [0, θmax]² × [0, π], for an isotropic sample with
  bilateral (mirror) symmetry;
* ``"iso3u"``: (θi, θo, φo − φi) over [0, θmax]² × [0, 2π) (periodic), isotropic only;
* ``"aniso4"``: (θi, φi, θo, φo) over [0, θmax] × [0, 2π) × [0, θmax] × [0, 2π).

None of them assumes reciprocity: θi and θo are separate axes, as measured data need.  The
pose of a point is its (θi, φi, θo, φo) with φi = 0 for the isotropic layouts.  The
measure is that of the project's error metric (:func:`tables.metrics.compare`'s
``cos_rel_rmse``): pairs uniform in solid angle on the two caps θ < 80°, squared errors
weighted by cos²θi, so the density in these coordinates is cos²θi sinθi sinθo (dθ dφ per
direction; φi integrated out in the isotropic layouts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tables.errors import TableError

Array = NDArray[np.float64]
TWO_PI = 2.0 * math.pi
#: Polar cap of the error metric (rad): the density is 0 beyond it.
METRIC_THETA_MAX = math.radians(80.0)
LAYOUT_NAMES = ("iso3", "iso3u", "aniso4")


@dataclass(frozen=True)
class RefinedLayout:
    """Axes of a refined table (module docstring): ``name`` and the largest polar angle (rad)."""

    name: str
    theta_max: float = math.radians(85.0)

    def __post_init__(self) -> None:
        if self.name not in LAYOUT_NAMES:
            raise TableError(f"refined layout must be one of {LAYOUT_NAMES}; got {self.name!r}")
        if not (isinstance(self.theta_max, (int, float)) and 0.0 < self.theta_max <= 0.5 * math.pi):
            raise TableError(f"theta_max must lie in (0, π/2] rad; got {self.theta_max!r}")

    @property
    def axes(self) -> tuple[str, ...]:
        """Axis names."""
        return {"iso3": ("theta_i", "theta_o", "phi_d"), "iso3u": ("theta_i", "theta_o", "phi_d"),
                "aniso4": ("theta_i", "phi_i", "theta_o", "phi_o")}[self.name]

    @property
    def ndim(self) -> int:
        """Number of axes d."""
        return len(self.axes)

    @property
    def lo(self) -> Array:
        """Lower bound of each axis (rad), (d,)."""
        return np.zeros(self.ndim)

    @property
    def hi(self) -> Array:
        """Upper bound of each axis (rad), (d,)."""
        t = self.theta_max
        return np.array({"iso3": (t, t, math.pi), "iso3u": (t, t, TWO_PI), "aniso4": (t, TWO_PI, t, TWO_PI)}[self.name])

    @property
    def periodic(self) -> NDArray[np.bool_]:
        """True for the axes that wrap (φ over [0, 2π)), (d,)."""
        return np.array({"iso3": (0, 0, 0), "iso3u": (0, 0, 1), "aniso4": (0, 1, 0, 1)}[self.name], dtype=bool)

    def coords(self, wi: ArrayLike, wo: ArrayLike) -> Array:
        """Coordinates (rad) of direction pairs, ``(..., 3) x 2 -> (..., d)``.

        Below-horizon directions give θ > π/2 (out of the box: the table clamps them).
        """
        wi, wo = np.asarray(wi, dtype=np.float64), np.asarray(wo, dtype=np.float64)
        ti = np.arccos(np.clip(wi[..., 2], -1.0, 1.0))
        to = np.arccos(np.clip(wo[..., 2], -1.0, 1.0))
        pi_ = np.mod(np.arctan2(wi[..., 1], wi[..., 0]), TWO_PI)
        po = np.mod(np.arctan2(wo[..., 1], wo[..., 0]), TWO_PI)
        if self.name == "aniso4":
            return np.stack([ti, pi_, to, po], axis=-1)
        pd = np.mod(po - pi_, TWO_PI)
        if self.name == "iso3":
            pd = np.where(pd > math.pi, TWO_PI - pd, pd)
        return np.stack([ti, to, pd], axis=-1)

    def poses(self, x: ArrayLike) -> Array:
        """Instrument poses (θi, φi, θo, φo) of coordinates ``x`` (N, d), rad."""
        x = np.asarray(x, dtype=np.float64).reshape(-1, self.ndim)
        if self.name == "aniso4":
            return np.mod(x, [np.inf, TWO_PI, np.inf, TWO_PI])
        return np.stack([x[:, 0], np.zeros(len(x)), x[:, 1], np.mod(x[:, 2], TWO_PI)], axis=-1)

    def density(self, x: ArrayLike) -> Array:
        """The metric's density at ``x`` (..., d): cos²θi sinθi sinθo on θ < 80°, else 0."""
        x = np.asarray(x, dtype=np.float64)
        ti, to = x[..., 0], x[..., 2 if self.name == "aniso4" else 1]
        inside = (ti < METRIC_THETA_MAX) & (to < METRIC_THETA_MAX)
        return np.where(inside, np.cos(ti) ** 2 * np.sin(ti) * np.sin(to), 0.0)

    def describe(self) -> dict:
        """JSON-able description (``name``, ``theta_max``)."""
        return {"name": self.name, "theta_max": float(self.theta_max)}


__all__ = ["RefinedLayout", "LAYOUT_NAMES", "METRIC_THETA_MAX"]
