"""Samples estimated from traced beams of rays: what the Monte Carlo ground truths share.

A :class:`BeamSample` traces one beam of rays per incident direction (its subclass's
:meth:`BeamSample._trace`: a heightfield for :class:`sim.brdf.microsurface.Microsurface`,
a platelet medium for :class:`sim.brdf.pearlescent.PearlescentMC`), keeps the last
:data:`CACHED_BEAMS` beams, and estimates f_r at any exit direction from where the rays
left with the von Mises-Fisher kernel of :func:`sim.microsurface.kernel_estimate`, with
its standard error (the sum of squared terms).  With ``incidence_nodes`` it answers every
query from a grid of one beam per θi instead (:class:`sim.brdf.beam_grid.BeamGrid`).
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.brdf.base import BRDF, as_directions, eval_pairs, scalar_param
from sim.brdf.beam_grid import BeamGrid
from sim.errors import ParameterError
from sim.microsurface import bin_directions, kernel_estimate

#: Incidences whose traced beams are kept (each holds rays x (4 + channels) numbers).
CACHED_BEAMS = 8


class Beam(NamedTuple):
    """One traced beam: exit directions (M, 3) and throughputs (M, C), sorted into the
    grid of :func:`sim.microsurface.bin_directions` (``starts``, ``grid``), and the number
    of lost rays."""

    dirs: NDArray
    weights: NDArray
    starts: NDArray
    grid: int
    lost: int


def checked_count(name: str, value: Any, lo: int, hi: int | None = None) -> int:
    """``value`` as an int in [lo, hi] (hi None: unbounded), else a ParameterError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo or (hi is not None and value > hi):
        kind = (f"an integer in [{lo}, {hi}]" if hi is not None
                else "a non-negative integer" if lo == 0 else f"an integer >= {lo}")
        raise ParameterError(f"{name} must be {kind}; got {value!r}")
    return int(value)


class BeamSample(BRDF):
    """The beam cache, the kernel estimate and its noise of a ray-traced sample.

    Subclasses call :meth:`_init_beams` and define :meth:`_trace`.  ``min_cos``: incidences
    at or below this cosine give 0 (their beams would not end).
    """

    is_reciprocal = False
    min_cos = 0.0

    def _init_beams(self, rays: int, kernel_deg: float, incidence_nodes: int | None) -> None:
        """Validate and keep ``rays`` ([256, 2**24]) and ``kernel_deg`` ([0.1, 30] deg); set up the
        cache and, with ``incidence_nodes``, the beam grid."""
        self.rays = checked_count("rays", rays, 256, 1 << 24)
        self.kernel_deg = scalar_param("kernel_deg", kernel_deg, 0.1, 30.0)
        self.kappa = 1.0 / math.radians(self.kernel_deg) ** 2
        self._beams: OrderedDict[bytes, Beam] = OrderedDict()
        self._lock = threading.Lock()
        self.grid = None if incidence_nodes is None else BeamGrid(self, incidence_nodes)

    def _trace(self, wi: NDArray) -> tuple[NDArray, NDArray, int]:
        """Exit directions (rays, 3), weights (rays, C) and lost rays of the beam from ``wi``."""
        raise NotImplementedError

    def beam(self, wi: NDArray) -> Beam:
        """The traced beam from the unit direction ``wi`` (3,), cached (:data:`CACHED_BEAMS`)."""
        key = np.ascontiguousarray(wi, dtype=np.float64).tobytes()
        with self._lock:
            if key in self._beams:
                self._beams.move_to_end(key)
                return self._beams[key]
        dirs, weights, lost = self._trace(np.frombuffer(key))
        beam = Beam(*bin_directions(dirs, weights, self.kappa), int(lost))
        with self._lock:
            self._beams[key] = beam
            while len(self._beams) > CACHED_BEAMS:
                self._beams.popitem(last=False)
        return beam

    def estimate(self, wi: NDArray, wo: NDArray) -> tuple[NDArray, NDArray]:
        """The traced part of f_r (1/sr) and its standard error, both (M, C), at exit
        directions ``wo`` (M, 3) from the beam of the one incidence ``wi`` (3,) (above
        ``min_cos``; the interface :class:`sim.brdf.beam_grid.BeamGrid` reads)."""
        b = self.beam(wi)
        values, squares = np.empty((wo.shape[0], self.channels)), np.empty((wo.shape[0], self.channels))
        kernel_estimate(b.dirs, b.weights, b.starts, b.grid, self.rays, np.ascontiguousarray(wo, dtype=np.float64),
                        self.kappa, values, squares)
        return values, np.sqrt(squares)

    def _traced_rows(self, wi: NDArray, wo: NDArray, out: NDArray, noise: bool = False) -> None:
        """The traced estimate (or its standard error) at rows (M, 3) into ``out`` (M, C):
        from the grid, or one beam per distinct incidence."""
        if self.grid is not None:
            if noise:
                out[...] = self.grid.noise(wi, wo)
            else:
                self.grid.eval_rows(wi, wo, out)
            return
        out[...] = 0.0
        up = (wi[:, 2] > self.min_cos) & (wo[:, 2] > 0.0)
        if not np.any(up):
            return
        incidences, which = np.unique(wi[up], axis=0, return_inverse=True)
        which = which.reshape(-1)
        by_incidence = np.flatnonzero(up)[np.argsort(which, kind="stable")]
        groups = np.split(by_incidence, np.cumsum(np.bincount(which, minlength=len(incidences)))[:-1])
        for incidence, mine in zip(incidences, groups):
            out[mine] = self.estimate(incidence, wo[mine])[1 if noise else 0]

    def traced(self, wi: ArrayLike, wo: ArrayLike) -> NDArray[np.float64]:
        """The part of f_r the beams estimate (1/sr), ``(..., 3), (..., 3) -> (..., C)``:
        all of :meth:`eval` unless a subclass adds a closed-form part."""
        return eval_pairs(self._traced_rows, as_directions(wi, "wi"), as_directions(wo, "wo"), self.channels)

    def noise(self, wi: ArrayLike, wo: ArrayLike) -> NDArray[np.float64]:
        """Standard error of :meth:`eval` (1/sr), ``(..., 3), (..., 3) -> (..., C)``: the
        kernel estimate's spread over the rays."""
        return eval_pairs(lambda a, b, out: self._traced_rows(a, b, out, noise=True),
                          as_directions(wi, "wi"), as_directions(wo, "wo"), self.channels)

    def lost_fraction(self, wi: ArrayLike) -> float:
        """The fraction of the beam from ``wi`` (3,) that was lost."""
        return self.beam(np.asarray(wi, dtype=np.float64)).lost / self.rays


__all__ = ["BeamSample", "Beam", "CACHED_BEAMS", "checked_count"]
