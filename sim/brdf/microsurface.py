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

import numpy as np
from numpy.typing import NDArray

from sim.brdf.beams import BeamSample, checked_count
from sim.fresnel import Fresnel
from sim.geometry import rotate_about_normal
from sim.microsurface import gaussian_heightfield, trace_beam
#: Incidences closer to the horizon than this cosine (1e-7 rad) give 0: their rays would
#: descend less than a millionth of a cell per cell crossed and run out of
#: :data:`sim.microsurface.MAX_CELLS` before reaching the peaks (89.9999° is 1.7e-6).
GRAZING_COS = 1e-7
#: The heightfield's grid is turned by this angle (the golden angle, rad) against the
#: sample frame.  A ray along a grid axis would sweep one periodic row of cells forever
#: at grazing incidence; at an irrational angle its track covers the whole torus.  The
#: surface is isotropic, so the BRDF does not change.
GRID_TURN = math.pi * (3.0 - math.sqrt(5.0))


class Microsurface(BeamSample):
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

    conserves_energy = True
    min_cos = GRAZING_COS

    def __init__(self, rms_slope: float = 0.3, correlation: float = 3.0, size: int = 512, seed: int = 0,
                 fresnel: Fresnel | None = None, rays: int = 1 << 16, kernel_deg: float = 2.0,
                 incidence_nodes: int | None = None) -> None:
        seed = checked_count("seed", seed, 0)
        self._init_beams(rays, kernel_deg, incidence_nodes)
        self.heights = gaussian_heightfield(size, rms_slope, correlation, seed)
        self.rms_slope, self.correlation, self.seed = float(rms_slope), float(correlation), seed
        self.fresnel = fresnel if fresnel is not None else Fresnel.none()
        self.channels = self.fresnel.channels
        self._constants = self.fresnel.kernel_constants(self.channels)
        self._starts = np.random.default_rng([self.seed, 1]).uniform(0.0, float(size), (self.rays, 2))
        self.is_isotropic = self.grid is not None

    def __repr__(self) -> str:
        return (f"Microsurface(rms_slope={self.rms_slope:g}, correlation={self.correlation:g}, "
                f"size={self.heights.shape[0]}, seed={self.seed}, fresnel={self.fresnel.label}, "
                f"rays={self.rays}, kernel_deg={self.kernel_deg:g}"
                + (f", incidence_nodes={self.grid.beams})" if self.grid is not None else ")"))

    def _trace(self, wi: NDArray) -> tuple[NDArray, NDArray, int]:
        """The heightfield's beam from ``wi`` (the grid turned by :data:`GRID_TURN` and back)."""
        dirs, weights = np.empty((self.rays, 3)), np.empty((self.rays, self.channels))
        lost = int(trace_beam(self.heights, rotate_about_normal(wi, -GRID_TURN), self._starts, self.fresnel.kind,
                              self._constants, dirs, weights))
        return rotate_about_normal(dirs, GRID_TURN), weights, lost

    def _eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        self._traced_rows(wi, wo, out)
