"""The analytic BRDF library.

Every model is a small object with ``eval(wi, wo)`` (f_r in 1/sr, no cosine factor, shape
``broadcast(wi.shape[:-1], wo.shape[:-1]) + (channels,)``), ``channels`` and ``is_delta``.
Build models from a sample spec with :func:`from_spec`, or a measured-material preset with
:func:`preset`.
"""

from sim.brdf.base import BRDF
from sim.brdf.lambertian import Lambertian
from sim.brdf.microfacet import Distribution, Microfacet, cook_torrance
from sim.brdf.specular import Mirror, SmoothGlass

__all__ = ["BRDF", "Lambertian", "Distribution", "Microfacet", "cook_torrance", "Mirror", "SmoothGlass"]
