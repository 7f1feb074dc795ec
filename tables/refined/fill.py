"""How the filled nodes of a refined table follow from the others: the rules that made them, replayed.

A :data:`~tables.refined.checks.FILLED` node (a blind pose) got its value from other nodes
when :meth:`~tables.refined.RefinedTable.set_readings` marked it:

* a node of the base grid takes the mean of its known base-grid neighbours along the axes
  (repeated outward until every blind base node has a value);
* a node made by a split keeps the value the tree interpolated there when the split was
  made (:meth:`~tables.refined.RefinedTable.refine`: multilinear in the leaf that held it,
  before the new cells were linked).

When the other nodes change (a deconvolution corrects the measured values,
:mod:`tables.deconvolve`), :func:`refill` makes the filled nodes again by the same rules, so
they follow from the corrected values.  A table does not record its rounds of splits, so
:func:`split_rounds` recovers them from the cell ids: cells are appended round by round,
and a cell whose parent was made in the current round starts a new one.  Two consecutive
rounds of which the second splits none of the first's cells are read as one; the tree
"as it was" then differs only in the first round's splits, which matters to a node of the
second round only where it lies on a face one of those cells shares (a hanging face).
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tables.refined.checks import FILLED

Index = NDArray[np.int64]


def base_nodes(table: Any) -> NDArray[np.bool_]:
    """True for the nodes of the base grid (every coordinate a multiple of a root cell), (N,)."""
    return np.all(table.lattice % (1 << table.max_level) == 0, axis=1)


def split_rounds(table: Any) -> Index:
    """First cell id of each round of splits (module docstring), ascending, (R,); the roots
    are round 0."""
    starts, start = [0], 0
    for c in np.flatnonzero(table.parent >= 0).tolist():
        if table.parent[c] >= start:
            start = c
            starts.append(c)
    return np.asarray(starts, dtype=np.int64)


def fill_plan(table: Any) -> list[tuple[int, Index]]:
    """The filled split nodes of each round: ``[(first cell id of the round, node ids), ...]``,
    rounds ascending (a node belongs to the round of the first cell it is a corner of)."""
    todo = np.flatnonzero((table.status == FILLED) & ~base_nodes(table))
    if not todo.size:
        return []
    first_cell = np.full(len(table.lattice), len(table.origin), dtype=np.int64)
    np.minimum.at(first_cell, table.corners.reshape(-1), np.repeat(np.arange(len(table.origin)),
                                                                    table.corners.shape[1]))
    starts = split_rounds(table)
    rounds = np.searchsorted(starts, first_cell[todo], side="right") - 1
    return [(int(starts[r]), todo[rounds == r]) for r in np.unique(rounds)]


def refill(table: Any, plan: list[tuple[int, Index]] | None = None) -> None:
    """Make the filled nodes of ``table`` again from its other nodes (in place).

    Parameters
    ----------
    table : RefinedTable
        Its measured values as they are now; its filled values are replaced.
    plan : list, optional
        :func:`fill_plan` of the table (computed when not given; pass it when refilling the
        same tree many times).
    """
    blind_base = np.flatnonzero((table.status == FILLED) & base_nodes(table))
    if blind_base.size:
        table.values[blind_base] = np.nan
        table._fill_base(blind_base)
    for start, ids in fill_plan(table) if plan is None else plan:
        then = copy.copy(table)  # the tree before this round's splits were linked
        linked = (table.child >= 0) & (table.child < start)
        then.child = np.where(linked, table.child, -1)
        then.split = np.where(linked, table.split, 0)
        table.values[ids] = then.eval_coords(table.coords_of(ids))


__all__ = ["base_nodes", "split_rounds", "fill_plan", "refill"]
