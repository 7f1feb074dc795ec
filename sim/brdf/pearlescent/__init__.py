"""Pearlescent materials: coated platelets dispersed in a clear binder over a base.

After A. Guillén, J. Marco, D. Gutierrez, W. Jakob and A. Jarabo, "A General Framework
for Pearlescent Materials", ACM TOG 39(6), 2020 (SIGGRAPH Asia).

* :mod:`.stack`: the platelet's reflectance and transmittance (coating / substrate /
  coating thin-film stack, coherent in the films, averaged over the substrate thickness).
* :mod:`.params`: the parameters (:class:`Layer`), their ranges, the seed's preset.
* :mod:`.fast`: :class:`Pearlescent`, the fast model that campaigns measure.
* :mod:`.monte_carlo`: :class:`PearlescentMC`, the ground truth: a random walk through the
  binder as a medium of oriented platelets, every interreflection, with its own noise.
"""

from sim.brdf.pearlescent.fast import Pearlescent
from sim.brdf.pearlescent.monte_carlo import PearlescentMC
from sim.brdf.pearlescent.params import PRESETS, Layer
from sim.brdf.pearlescent.stack import platelet_rt, stack_rt, tio2_index

__all__ = ["Layer", "PRESETS", "Pearlescent", "PearlescentMC", "platelet_rt", "stack_rt", "tio2_index"]
