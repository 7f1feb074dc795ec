"""Physics layer of the simulated gonio-reflectometer.

`sim` imports nothing else of this project.  It holds the geometry helpers
(:mod:`sim.geometry`), Fresnel terms (:mod:`sim.fresnel`), the analytic BRDF library
(:mod:`sim.brdf`), BRDF properties such as directional albedo (:mod:`sim.properties`) and
the virtual instrument (:mod:`sim.instrument`).
"""

from sim.errors import DirectionError, ParameterError, SimError, SpecError

__all__ = ["SimError", "ParameterError", "DirectionError", "SpecError"]
