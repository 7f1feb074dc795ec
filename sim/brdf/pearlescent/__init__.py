"""Pearlescent materials: coated platelets dispersed in a clear binder over a base.

After A. Guillén, J. Marco, D. Gutierrez, W. Jakob and A. Jarabo, "A General Framework
for Pearlescent Materials", ACM TOG 39(6), 2020 (SIGGRAPH Asia).

* :mod:`.stack`: the platelet's reflectance and transmittance (coating / substrate /
  coating thin-film stack, coherent in the films, averaged over the substrate thickness).
"""

from sim.brdf.pearlescent.stack import platelet_rt, stack_rt, tio2_index

__all__ = ["platelet_rt", "stack_rt", "tio2_index"]
