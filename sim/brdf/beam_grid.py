"""A Monte Carlo ground truth tabulated from one beam per incidence (isotropic samples).

A ray-traced sample (:class:`sim.brdf.microsurface.Microsurface`) pays for a beam per
distinct incident direction; a table whose every node has its own wi (any half/difference
layout) would pay a beam per node: 1.46 M beams for the MERL layout.  An isotropic
sample's BRDF depends on (θi, θo, Δφ) only, so :class:`BeamGrid` traces ``n_theta_i``
beams at φi = 0, estimates each on a fixed grid of exit directions (θo every
``step_deg``, Δφ over [0, 2π)), folds Δφ and -Δφ together (the mirror symmetry of an
isotropic surface, which also halves the variance), and answers any (wi, wo) by trilinear
interpolation in (θi, θo, |Δφ|).  A MERL-layout table then costs ``n_theta_i`` beams.

Each grid node also carries its standard error (:meth:`BeamGrid.noise`, from the kernel
estimate's sum of squared terms, :func:`sim.microsurface.kernel_estimate`), so a table
built from it reports the noise of every cell.  The interpolation adds its own error
across θi and θo nodes; with nodes 1° apart it is below the 2° kernel's blur.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim.errors import ParameterError

#: Largest incidence the grid traces (deg): past it a beam's cost grows without bound as
#: rays skim the surface (sim/brdf/microsurface.py), and f_r is held at its last node.
THETA_I_MAX_DEG = 89.0
#: Largest exit angle the grid estimates (deg): the kernel estimate divides by cos θo, which
#: nearer the horizon turns its noise into values 100× too large; f_r is held past it.
THETA_O_MAX_DEG = 89.0


class BeamGrid:
    """f_r of an isotropic ray-traced sample on an (θi, θo, Δφ) grid of one beam per θi.

    Parameters
    ----------
    sample : Microsurface
        The ray-traced sample (anything with ``estimate(wi, wo) -> (f, stderr)``).
    n_theta_i : int
        Incidences traced, uniform in θi over [0°, :data:`THETA_I_MAX_DEG`], in [2, 1024].
    step_deg : float
        Spacing of the exit grid in θo and Δφ (deg), in [0.25, 10].

    Raises
    ------
    ParameterError
        ``n_theta_i`` or ``step_deg`` out of range.
    """

    def __init__(self, sample: Any, n_theta_i: int = 90, step_deg: float = 1.0) -> None:
        if isinstance(n_theta_i, bool) or not isinstance(n_theta_i, (int, np.integer)) or not 2 <= n_theta_i <= 1024:
            raise ParameterError(f"incidence_nodes must be an integer in [2, 1024]; got {n_theta_i!r}")
        if isinstance(step_deg, bool) or not isinstance(step_deg, (int, float)) or not 0.25 <= step_deg <= 10.0:
            raise ParameterError(f"step_deg must lie in [0.25, 10]; got {step_deg!r}")
        self.sample = sample
        self.theta_i = np.radians(np.linspace(0.0, THETA_I_MAX_DEG, int(n_theta_i)))
        n_o = int(round(THETA_O_MAX_DEG / step_deg))
        self.theta_o = np.radians(np.linspace(0.0, THETA_O_MAX_DEG, n_o + 1))
        self.phi = np.radians(np.linspace(0.0, 180.0, int(round(180.0 / step_deg)) + 1))
        self._values: NDArray | None = None
        self._noise: NDArray | None = None
        self._lock = threading.Lock()

    @property
    def beams(self) -> int:
        """Beams the grid traces (one per θi node)."""
        return int(self.theta_i.size)

    def _exit_directions(self) -> NDArray:
        """Exit directions (θo, Δφ over [0, 2π)) of the grid, shape (n_o, 2 n_phi - 2, 3)."""
        phi = np.concatenate([self.phi, 2.0 * math.pi - self.phi[-2:0:-1]])
        t, p = np.meshgrid(self.theta_o, phi, indexing="ij")
        return np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1)

    def incidence(self, k: int) -> tuple[NDArray, NDArray]:
        """The grid's slab of incidence node ``k``: values and standard errors, both
        (n_θo, n_Δφ, C), from one beam (Δφ and -Δφ folded).  Independent of every other
        slab, so a cluster can trace the beams one task each (:meth:`fill`)."""
        t = self.theta_i[int(k)]
        wo = self._exit_directions()
        n_phi, channels = self.phi.size, self.sample.channels
        f, err = self.sample.estimate(np.array([math.sin(t), 0.0, math.cos(t)]), wo.reshape(-1, 3))
        f, err = f.reshape(wo.shape[:2] + (channels,)), err.reshape(wo.shape[:2] + (channels,))
        mirror = np.concatenate([f[:, :1], f[:, -1:n_phi - 1:-1], f[:, n_phi - 1:n_phi]], axis=1)
        mirror_err = np.concatenate([err[:, :1], err[:, -1:n_phi - 1:-1], err[:, n_phi - 1:n_phi]], axis=1)
        noise = 0.5 * np.sqrt(err[:, :n_phi] ** 2 + mirror_err ** 2)
        noise[:, [0, n_phi - 1]] = err[:, [0, n_phi - 1]]  # Δφ = 0, π: their own mirror
        return 0.5 * (f[:, :n_phi] + mirror), noise

    def fill(self, slabs: list[tuple[NDArray, NDArray]]) -> None:
        """Take the slabs of every incidence node, in order (as :meth:`incidence` gives them).

        Raises
        ------
        ParameterError
            Not one slab per node, or slabs of the wrong shape.
        """
        shape = (self.theta_o.size, self.phi.size, self.sample.channels)
        if len(slabs) != self.theta_i.size or any(v.shape != shape or e.shape != shape for v, e in slabs):
            raise ParameterError(f"fill needs {self.theta_i.size} slabs of shape {shape}")
        with self._lock:
            self._values = np.stack([v for v, _ in slabs])
            self._noise = np.stack([e for _, e in slabs])

    @property
    def built(self) -> bool:
        """True once every beam is traced (by :meth:`build` or :meth:`fill`)."""
        return self._values is not None

    def build(self) -> None:
        """Trace every beam and estimate the grid (once; later calls return at once)."""
        if self._values is None:
            slabs = [self.incidence(k) for k in range(self.theta_i.size)]
            with self._lock:
                if self._values is None:
                    self._values = np.stack([v for v, _ in slabs])
                    self._noise = np.stack([e for _, e in slabs])

    def _lookup(self, grid: NDArray, wi: NDArray, wo: NDArray) -> NDArray:
        """Trilinear interpolation of ``grid`` at rows (M, 3) of (wi, wo), both above the horizon."""
        ti = np.arccos(np.clip(wi[:, 2], -1.0, 1.0))
        to = np.arccos(np.clip(wo[:, 2], -1.0, 1.0))
        dphi = np.abs(np.angle(np.exp(1j * (np.arctan2(wo[:, 1], wo[:, 0]) - np.arctan2(wi[:, 1], wi[:, 0])))))
        idx, frac = [], []
        for x, nodes in ((ti, self.theta_i), (to, self.theta_o), (dphi, self.phi)):
            u = np.clip((x - nodes[0]) / (nodes[1] - nodes[0]), 0.0, nodes.size - 1.0)
            j = np.minimum(u.astype(np.int64), nodes.size - 2)
            idx.append(j)
            frac.append((u - j)[:, None])
        out = np.zeros((wi.shape[0], grid.shape[-1]))
        for a in (0, 1):
            for b in (0, 1):
                for c in (0, 1):
                    w = ((frac[0] if a else 1 - frac[0]) * (frac[1] if b else 1 - frac[1])
                         * (frac[2] if c else 1 - frac[2]))
                    out += w * grid[idx[0] + a, idx[1] + b, idx[2] + c]
        return out

    def eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        """f_r (1/sr) at rows (M, 3) of (wi, wo) into ``out`` (M, C); 0 below the horizon."""
        self.build()
        out[...] = 0.0
        up = (wi[:, 2] > 0.0) & (wo[:, 2] > 0.0)
        if np.any(up):
            out[up] = self._lookup(self._values, wi[up], wo[up])

    def noise(self, wi: NDArray, wo: NDArray) -> NDArray[np.float64]:
        """Standard error (1/sr) of the estimate at rows (M, 3) of (wi, wo), shape (M, C)."""
        self.build()
        wi, wo = np.atleast_2d(wi).astype(np.float64), np.atleast_2d(wo).astype(np.float64)
        out = np.zeros((wi.shape[0], self._noise.shape[-1]))
        up = (wi[:, 2] > 0.0) & (wo[:, 2] > 0.0)
        if np.any(up):
            out[up] = self._lookup(self._noise, wi[up], wo[up])
        return out


__all__ = ["BeamGrid", "THETA_I_MAX_DEG", "THETA_O_MAX_DEG"]
