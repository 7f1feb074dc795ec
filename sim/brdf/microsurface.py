"""Monte Carlo ground truth: the BRDF of an explicit heightfield, multiple scattering included.

:class:`Microsurface` generates a periodic Gaussian heightfield (:mod:`sim.microsurface`),
traces a beam of rays from each incidence it is asked about, and estimates f_r at the
requested exit directions from where the rays left, with a von Mises-Fisher kernel of
angular width ``kernel_deg``.  The estimate is deterministic (fixed seeds, the same ray
starts for every incidence), so nearby incidences see the same surface points and the
result varies smoothly.  Its error is statistical, about 1/sqrt(rays in the kernel), plus
the kernel's blur of lobes narrower than it; it conserves energy exactly (the kernel
integrates to 1 over the sphere and each ray carries at most its share of the flux).

The physical BRDF is reciprocal; the estimate is so within its noise only, so
``is_reciprocal`` is False (``tests/sim/test_sim_microsurface.py`` measures the gap).
Incidences within 1e-7 rad of the horizon (:data:`GRAZING_COS`) return 0, and grazing
beams cost more: at 89.9999° a ray crosses some 1e4-1e5 cells before it finds a peak.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sim.brdf.base import BRDF, scalar_param
from sim.brdf.beam_grid import BeamGrid
from sim.fresnel import Fresnel
from sim.geometry import rotate_about_normal
from sim.microsurface import bin_directions, gaussian_heightfield, kernel_estimate, trace_beam
from sim.errors import ParameterError

#: Incidences whose traced beams are kept (each holds rays x (4 + channels) numbers).
CACHED_BEAMS = 8
#: Incidences closer to the horizon than this cosine (1e-7 rad) give 0: their rays would
#: descend less than a millionth of a cell per cell crossed and run out of
#: :data:`sim.microsurface.MAX_CELLS` before reaching the peaks (89.9999° is 1.7e-6).
GRAZING_COS = 1e-7
#: The heightfield's grid is turned by this angle (the golden angle, rad) against the
#: sample frame.  A ray along a grid axis would sweep one periodic row of cells forever
#: at grazing incidence; at an irrational angle its track covers the whole torus.  The
#: surface is isotropic, so the BRDF does not change.
GRID_TURN = math.pi * (3.0 - math.sqrt(5.0))


class Beam(NamedTuple):
    """One traced beam: exit directions (M, 3) and throughputs (M, C), sorted into the
    grid of :func:`sim.microsurface.bin_directions` (``starts``, ``grid``), and the number
    of lost rays."""

    dirs: NDArray
    weights: NDArray
    starts: NDArray
    grid: int
    lost: int


class Microsurface(BRDF):
    """The BRDF of a rough reflecting heightfield, by ray tracing (multiple scattering).

    Parameters
    ----------
    rms_slope : float
        RMS facet slope per axis σ in [0, 10] (Beckmann α = √2 σ); 0 is a flat mirror.
    correlation : float
        Correlation length of the heights in cells, in [1, size / 4] (default 3: the
        triangulated surface follows a smooth one, and a 512-cell field holds some 30,000
        independent patches, whose slope statistics set the estimate's bias floor).
    size : int
        Cells per side of the periodic heightfield, in [8, 4096] (default 512).
    seed : int
        Seed of the heights (the ray starts use the next stream).
    fresnel : Fresnel, optional
        Reflectance of every facet at its local incidence angle; default F = 1.
    rays : int
        Rays traced per incidence, in [256, 2**24].
    kernel_deg : float
        Angular width (1/sqrt(κ)) of the estimate's kernel in degrees, in [0.1, 30].
    incidence_nodes : int, optional
        Treat the surface as isotropic and answer every query from a grid of this many
        beams in θi (:class:`sim.brdf.beam_grid.BeamGrid`, 1° exit grid): a table whose
        nodes all have their own wi then costs this many beams, not one per node.  The
        sample then declares ``is_isotropic``.  Default None: one beam per distinct wi.

    Raises
    ------
    ParameterError
        A parameter out of range, naming it and the range.
    """

    is_reciprocal = False
    conserves_energy = True

    def __init__(self, rms_slope: float = 0.3, correlation: float = 3.0, size: int = 512, seed: int = 0,
                 fresnel: Fresnel | None = None, rays: int = 1 << 16, kernel_deg: float = 2.0,
                 incidence_nodes: int | None = None) -> None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ParameterError(f"seed must be a non-negative integer; got {seed!r}")
        if isinstance(rays, bool) or not isinstance(rays, (int, np.integer)) or not 256 <= rays <= 1 << 24:
            raise ParameterError(f"rays must be an integer in [256, {1 << 24}]; got {rays!r}")
        self.heights = gaussian_heightfield(size, rms_slope, correlation, seed)
        self.rms_slope, self.correlation, self.seed, self.rays = float(rms_slope), float(correlation), int(seed), int(rays)
        self.kernel_deg = scalar_param("kernel_deg", kernel_deg, 0.1, 30.0)
        self.kappa = 1.0 / math.radians(self.kernel_deg) ** 2
        self.fresnel = fresnel if fresnel is not None else Fresnel.none()
        self.channels = self.fresnel.channels
        self._constants = self.fresnel.kernel_constants(self.channels)
        self._starts = np.random.default_rng([self.seed, 1]).uniform(0.0, float(size), (self.rays, 2))
        self._beams: OrderedDict[bytes, Beam] = OrderedDict()
        self._lock = threading.Lock()
        self.grid = None if incidence_nodes is None else BeamGrid(self, incidence_nodes)
        self.is_isotropic = self.grid is not None

    def __repr__(self) -> str:
        return (f"Microsurface(rms_slope={self.rms_slope:g}, correlation={self.correlation:g}, "
                f"size={self.heights.shape[0]}, seed={self.seed}, fresnel={self.fresnel.label}, "
                f"rays={self.rays}, kernel_deg={self.kernel_deg:g}"
                + (f", incidence_nodes={self.grid.beams})" if self.grid is not None else ")"))

    def beam(self, wi: NDArray) -> "Beam":
        """The traced beam from the unit direction ``wi`` (3,), cached (:data:`CACHED_BEAMS`)."""
        key = np.ascontiguousarray(wi, dtype=np.float64).tobytes()
        with self._lock:
            if key in self._beams:
                self._beams.move_to_end(key)
                return self._beams[key]
        dirs, weights = np.empty((self.rays, 3)), np.empty((self.rays, self.channels))
        in_grid = rotate_about_normal(np.frombuffer(key), -GRID_TURN)
        lost = int(trace_beam(self.heights, in_grid, self._starts, self.fresnel.kind, self._constants, dirs, weights))
        dirs = rotate_about_normal(dirs, GRID_TURN)  # back to the sample frame
        beam = Beam(*bin_directions(dirs, weights, self.kappa), lost)
        with self._lock:
            self._beams[key] = beam
            while len(self._beams) > CACHED_BEAMS:
                self._beams.popitem(last=False)
        return beam

    def _eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        if self.grid is not None:
            self.grid.eval_rows(wi, wo, out)
            return
        out[...] = 0.0
        up = (wi[:, 2] > GRAZING_COS) & (wo[:, 2] > 0.0)
        if not np.any(up):
            return
        incidences, which = np.unique(wi[up], axis=0, return_inverse=True)
        which = which.reshape(-1)
        by_incidence = np.flatnonzero(up)[np.argsort(which, kind="stable")]
        groups = np.split(by_incidence, np.cumsum(np.bincount(which, minlength=len(incidences)))[:-1])
        for incidence, mine in zip(incidences, groups):  # one beam per distinct incidence
            out[mine] = self.estimate(incidence, wo[mine])[0]

    def estimate(self, wi: NDArray, wo: NDArray) -> tuple[NDArray, NDArray]:
        """f_r (1/sr) and its standard error, both (M, C), at exit directions ``wo`` (M, 3)
        from the beam of the one incidence ``wi`` (3,) (above :data:`GRAZING_COS`)."""
        b = self.beam(wi)
        values, squares = np.empty((wo.shape[0], self.channels)), np.empty((wo.shape[0], self.channels))
        kernel_estimate(b.dirs, b.weights, b.starts, b.grid, self.rays, np.ascontiguousarray(wo, dtype=np.float64),
                        self.kappa, values, squares)
        return values, np.sqrt(squares)
