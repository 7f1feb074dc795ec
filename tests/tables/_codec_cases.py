"""Shared sample tables for the codec tests (not a test module: no ``test_`` prefix)."""

from __future__ import annotations

import functools
import pathlib

import numpy as np
import pytest

from sim.brdf import Distribution, Lambertian, Microfacet, Mix
from sim.fresnel import Fresnel
from tables import Table, halfdiff3
from tables.codecs.base import node_directions

ROOT = pathlib.Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "data"
RGL_DIR = DATA / "measured" / "rgl"
RGL_NAMES = ("cc_ibiza_sunset_rgb", "paper_white_rgb")
#: The coarse grid of the tests (30 x 30 x 45 x 3 = 121,500 values).
GRID = (30, 30, 45)


def tabulate(brdf, shape=GRID, method: str = "linear") -> Table:
    """``brdf`` evaluated at the nodes of a halfdiff3 grid."""
    param = halfdiff3(*shape)
    wi, wo = node_directions(param)
    return Table(param, brdf.eval(wi, wo).reshape(param.shape + (brdf.channels,)), method=method)


def ggx_gold(alpha: float = 0.1) -> Microfacet:
    return Microfacet(Distribution("ggx", alpha, alpha), Fresnel.metal("Au"))


def diffuse_ggx_mix() -> Mix:
    spec = Microfacet(Distribution("ggx", 0.2, 0.2), Fresnel.dielectric_eta(1.5), [1.0, 1.0, 1.0])
    return Mix([(0.6, Lambertian([0.7, 0.4, 0.2])), (0.4, spec)])


@functools.lru_cache(maxsize=None)
def rgl_table(name: str) -> Table:
    """A real RGL material resampled at the grid nodes (skips the test when the data is absent)."""
    path = RGL_DIR / f"{name}.bsdf"
    if not path.exists():
        pytest.skip(f"RGL data not found: {path} (expected ROOT.parent/shared/data)")
    from tables.formats.rgl import read_rgl

    return tabulate(read_rgl(path))


@functools.lru_cache(maxsize=None)
def analytic_table(name: str) -> Table:
    return tabulate({"ggx": ggx_gold, "mix": diffuse_ggx_mix}[name]())


def case_table(case: str) -> Table:
    """A table by test-case name: ``ggx``, ``mix`` or ``rgl:<name>``."""
    if case.startswith("rgl:"):
        return rgl_table(case[4:])
    return analytic_table(case)


CASES = ("ggx", "mix") + tuple(f"rgl:{n}" for n in RGL_NAMES)


def valid_values(table: Table) -> np.ndarray:
    return np.asarray(table.values)[table.mask]
