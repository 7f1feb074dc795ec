"""The invariants of a refined table's cell tree, checked before any kernel walks it.

:func:`size_problem` bounds a table's size before anything is allocated (roots, int64 node
keys); :func:`array_problem` checks the arrays' shapes and ranges; :func:`tree_problem` the
tree itself (roots a grid, children after, inside and pointing back to their cell, corners
in place).  A table that passes all three cannot send
:func:`tables.refined._kernels.refined_eval` out of its arrays or round a cycle.  Each
returns "" when nothing is wrong, else a sentence naming what is.
"""

from __future__ import annotations

import itertools
import math
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

Index = NDArray[np.int64]
#: Node status: not read yet, read, filled (a blind pose).
PENDING, MEASURED, FILLED = 0, 1, 2
#: Deepest refinement a table may have (2^12 finest cells per base cell and axis).
MAX_LEVEL = 12
#: Most root cells a table may have (the base grid: 64^3 or 16^4).
MAX_ROOTS = 1 << 18


def corner_bits(d: int) -> Index:
    """The 2^d corner offsets in {0, 1}^d, axis 0 slowest (the kernel's bit order), (2^d, d)."""
    return np.asarray(list(itertools.product((0, 1), repeat=d)), dtype=np.int64).reshape(-1, d)


def size_problem(d: int, base: Sequence[int], max_level: int) -> str:
    """What makes a lattice of ``base`` roots halved ``max_level`` times too big ("" if nothing):
    more than :data:`MAX_ROOTS` roots, or node keys (one int64 per node) that would overflow."""
    if len(base) != d or any(not isinstance(b, (int, np.integer)) or b < 1 for b in base):
        return f"base must be {d} integers >= 1; got {tuple(base)!r}"
    if not isinstance(max_level, (int, np.integer)) or not 0 <= max_level <= MAX_LEVEL:
        return f"max_level must be an integer in [0, {MAX_LEVEL}]; got {max_level!r}"
    if math.prod(int(b) for b in base) > MAX_ROOTS:
        return f"base {tuple(base)} has {math.prod(int(b) for b in base):,} root cells; at most {MAX_ROOTS:,}"
    if math.prod((int(b) << int(max_level)) + 1 for b in base) >= 1 << 62:
        return f"base {tuple(base)} halved {max_level} times gives more lattice nodes than int64 keys hold"
    return ""


def root_origins(base: Sequence[int], max_level: int) -> Index:
    """Low corners (lattice units) of the base grid's cells in C order, (prod(base), d)."""
    grid = np.asarray(list(itertools.product(*[range(int(b)) for b in base])), dtype=np.int64)
    return grid.reshape(-1, len(base)) << int(max_level)


def array_problem(t: Any) -> str:
    """What is wrong with the shapes and ranges of a table's arrays ("" if nothing)."""
    d, n, m = t.layout.ndim, len(t.lattice), len(t.origin)
    problem = size_problem(d, t.base, t.max_level)
    if problem:
        return problem
    shapes = {"lattice": (t.lattice.shape, (n, d)), "status": (t.status.shape, (n,)),
              "origin": (t.origin.shape, (m, d)), "level": (t.level.shape, (m, d)),
              "child": (t.child.shape, (m,)), "split": (t.split.shape, (m,)), "parent": (t.parent.shape, (m,)),
              "corners": (t.corners.shape, (m, 1 << d))}
    for key, (got, want) in shapes.items():
        if got != want:
            return f"{key} must have shape {want}; got {got}"
    rows = t.values.shape[0] if t.values.ndim == 2 else -1
    if rows not in (0, n) or (n and rows != n and t.values.shape[1]):
        return f"values must be (N = {n}, C); got {t.values.shape}"
    if m and (t.corners.min() < 0 or t.corners.max() >= n or t.child.max() >= m or t.child.min() < -1
              or t.parent.max() >= m or t.level.max() > t.max_level or t.level.min() < 0 or t.split.min() < 0
              or t.split.max() >= 1 << d or np.any((t.child >= 0) != (t.split > 0))):
        return "a cell refers to a node, child, parent, level or split out of range"
    if np.any(t.status > FILLED):
        return "node status must be 0 (pending), 1 (measured) or 2 (filled)"
    if rows == n and np.any(~np.isfinite(t.values[t.status != PENDING])):
        return "a measured or filled node value is not finite"
    return ""


def tree_problem(t: Any) -> str:
    """What is inconsistent in the cell tree of ``t`` ("" if nothing): the roots a grid, each
    split cell's children after it, inside it and pointing back, every corner at its place.

    A tree that passes cannot send :func:`tables.refined._kernels.refined_eval` out of its
    arrays or round a cycle (children always have larger ids than their parent).
    """
    d, m = t.layout.ndim, len(t.origin)
    if m == 0 and len(t.lattice) == 0:
        return ""  # a table being built (RefinedTable.empty adds its roots next); eval refuses it
    roots = math.prod(t.base)  # bounded by size_problem, which _check runs first
    ext = np.asarray(t.base, dtype=np.int64) << t.max_level
    if m < roots:
        return f"{m} cells cannot hold the {roots} roots of base {t.base}"
    if np.any(t.parent[:roots] != -1):
        return f"a cell's parent is not the cell it was split from (the roots 0 … {roots - 1} have none)"
    if np.any(t.level[:roots]) or not np.array_equal(t.origin[:roots], root_origins(t.base, t.max_level)):
        return f"cells 0 … {roots - 1} must be the base grid's roots"
    axis_bits = (t.split[:, None] >> np.arange(d - 1, -1, -1)) & 1  # (M, d)
    n_child = np.where(t.child >= 0, 1 << axis_bits.sum(axis=1), 0)
    inner = np.flatnonzero(t.child >= 0)
    if np.any(t.child[inner] <= inner) or np.any(t.child[inner] + n_child[inner] > m):
        return f"a split cell's children must follow it within the {m} cells"
    j = np.arange(roots, m)
    p = t.parent[j]
    if np.any(p < 0) or np.any(p >= j) or np.any(t.child[p] < 0):
        return "a cell's parent is not the cell it was split from (an earlier, split cell)"
    r = j - t.child[p]
    if np.any(r < 0) or np.any(r >= n_child[p]) or not np.array_equal(np.bincount(p, minlength=m)[:m], n_child):
        return "a cell's parent is not the cell it was split from (its children are the cells naming it)"
    if np.any(t.level[j] != t.level[p] + axis_bits[p]):
        return "a child's levels must be its parent's plus one along the split axes"
    rank = np.cumsum(axis_bits[p][:, ::-1], axis=1)[:, ::-1] - 1  # the child-index bit of each split axis
    upper = axis_bits[p] * ((r[:, None] >> np.maximum(rank, 0)) & 1)
    if np.any(t.origin[j] != t.origin[p] + upper * t.sizes(t.level[j])):
        return "a child must lie in its parent's half along each split axis"
    where = t.corner_lattice(t.origin, t.level)
    where = np.where(t.layout.periodic, np.mod(where, ext), where)
    if len(t.lattice) and (np.any(t.lattice < 0) or np.any(t.lattice > ext - t.layout.periodic)):
        return "a node lies outside the lattice"
    if not np.array_equal(t.lattice[t.corners], where):
        return "a cell's corner nodes must sit at its corners"
    return ""


__all__ = ["PENDING", "MEASURED", "FILLED", "MAX_LEVEL", "MAX_ROOTS", "corner_bits", "root_origins", "size_problem",
           "array_problem", "tree_problem"]
