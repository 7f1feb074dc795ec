"""The analytic BRDF library.

Every model is a small object with ``eval(wi, wo)`` (f_r in 1/sr, no cosine factor, shape
``broadcast(wi.shape[:-1], wo.shape[:-1]) + (channels,)``), ``channels``, ``is_delta``,
``is_reciprocal`` and ``conserves_energy``.  Build models from a sample spec with
:func:`from_spec`, or a measured-material preset (Ngan et al. 2005 Lafortune fits to MERL)
with :func:`preset`.
"""

from sim.brdf.ashikhmin import AshikhminShirley
from sim.brdf.base import BRDF
from sim.brdf.lafortune import Lafortune, preset, preset_names
from sim.brdf.lambertian import Lambertian
from sim.brdf.layered import Layered
from sim.brdf.microfacet import Distribution, Microfacet, cook_torrance
from sim.brdf.microsurface import Microsurface
from sim.brdf.mix import Mix
from sim.brdf.pearlescent import Pearlescent, PearlescentMC
from sim.brdf.phong import BlinnPhong, Phong
from sim.brdf.spec import fresnel_from_spec, from_spec, model_names
from sim.brdf.specular import Mirror, SmoothGlass
from sim.brdf.thin_film import ThinFilm

__all__ = [
    "BRDF", "Lambertian", "Mirror", "SmoothGlass", "Phong", "BlinnPhong", "Distribution", "Microfacet",
    "cook_torrance", "AshikhminShirley", "Lafortune", "Mix", "Layered", "ThinFilm", "Microsurface", "Pearlescent",
    "PearlescentMC", "preset", "preset_names", "from_spec",
    "fresnel_from_spec", "model_names",
]
