"""Scattered BRDF samples: measured (wi, wo, value, uncertainty) rows not on any grid.

The Cornell ASTM reader and the campaign log both produce :class:`ScatteredSamples`;
:func:`tables.gridding.grid` turns them into a :class:`tables.Table`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.brdf.base import as_directions
from sim.geometry import spherical_to_cartesian
from tables.errors import GridError


@dataclass(frozen=True, eq=False)
class ScatteredSamples:
    """N scattered BRDF samples with C channels.

    Attributes
    ----------
    wi, wo : ndarray, shape (N, 3)
        Unit directions toward the light and the detector (local frame).
    values : ndarray, shape (N, C)
        f_r in 1/sr (no cosine).
    uncertainty : ndarray, shape (N, C) or None
        One-sigma uncertainty of each value, 1/sr; None means equal weights.
    wavelengths_nm : tuple of float or None
    metadata : dict
        Header keys of the source file and anything else worth keeping.
    """

    wi: NDArray[np.float64]
    wo: NDArray[np.float64]
    values: NDArray[np.float64]
    uncertainty: NDArray[np.float64] | None = None
    wavelengths_nm: tuple[float, ...] | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        wi = as_directions(self.wi, "wi").reshape(-1, 3)
        wo = as_directions(self.wo, "wo").reshape(-1, 3)
        vals = np.asarray(self.values, dtype=np.float64)
        vals = vals[:, None] if vals.ndim == 1 else vals
        if not (wi.shape[0] == wo.shape[0] == vals.shape[0]) or vals.ndim != 2:
            raise GridError(f"wi {wi.shape}, wo {wo.shape} and values {vals.shape} must share N rows")
        if not np.all(np.isfinite(vals)):
            raise GridError("sample values must be finite")
        unc = self.uncertainty
        if unc is not None:
            unc = np.broadcast_to(np.asarray(unc, dtype=np.float64), vals.shape).copy()
            if not np.all(np.isfinite(unc) & (unc > 0)):
                raise GridError("uncertainties must be finite and > 0")
        for name, value in (("wi", wi), ("wo", wo), ("values", vals), ("uncertainty", unc)):
            object.__setattr__(self, name, value)

    @property
    def count(self) -> int:
        """Number of samples N."""
        return int(self.values.shape[0])

    @property
    def channels(self) -> int:
        """Number of channels C."""
        return int(self.values.shape[1])

    @classmethod
    def from_angles(cls, theta_i: ArrayLike, phi_i: ArrayLike, theta_o: ArrayLike, phi_o: ArrayLike,
                    values: ArrayLike, uncertainty: ArrayLike | None = None, **kw) -> "ScatteredSamples":
        """Build from spherical angles in radians, each shape (N,)."""
        return cls(spherical_to_cartesian(theta_i, phi_i), spherical_to_cartesian(theta_o, phi_o),
                   values, uncertainty, **kw)
