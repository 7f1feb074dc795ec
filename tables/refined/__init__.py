"""Locally refined tables: a BRDF on a tree of cells split where it needs it (``refine`` campaigns).

This room holds:

* :mod:`tables.refined.layout`: :class:`RefinedLayout`, the box of coordinates a tree covers
  (``iso3``, ``iso3u``, ``aniso4``), its poses and its hemisphere weight;
* :mod:`tables.refined.table`: :class:`RefinedTable`, the tree, its nodes and their status,
  splitting, readings and ``eval``;
* :mod:`tables.refined.checks`: the tree's invariants and size bounds, checked before any
  kernel walks a table (from a plan or from a file);
* :mod:`tables.refined.error`: the a posteriori estimate of its interpolation error and the
  choice of the cells to split next;
* :mod:`tables.refined.store`: ``/refined/<name>`` in HDF5, written and read with validation;
* :mod:`tables.refined.fill`: the rules that made the filled nodes, replayed when the
  measured values change (:mod:`tables.deconvolve`);
* :mod:`tables.refined._kernels`: the numba descent and multilinear interpolation.

It imports :mod:`tables` (errors, the HDF5 helpers) and numpy/numba only.
"""

from tables.refined.layout import LAYOUT_NAMES, RefinedLayout
from tables.refined.checks import FILLED, MAX_LEVEL, MEASURED, PENDING, tree_problem
from tables.refined.table import RefinedTable
from tables.refined.error import RefinedEstimate, estimate, marked
from tables.refined.store import load_refined, read_refined_group, write_refined_group

__all__ = ["LAYOUT_NAMES", "RefinedLayout", "RefinedTable", "tree_problem", "PENDING", "MEASURED", "FILLED",
           "MAX_LEVEL", "RefinedEstimate", "estimate", "marked", "load_refined", "read_refined_group",
           "write_refined_group"]
