"""How well a table's measured cells support a query.

A table answers everywhere: a query far from any measured cell gets a value interpolated
from the nearest valid cells (an in-plane table answers off the plane too).  A user must
be able to tell such an answer from a measured one.  :func:`support` gives, per query,

* ``distance_deg``: the angular distance to the nearest measured node, the larger of
  ∠(wi, wi_node) and ∠(wo, wo_node) in degrees (the node found in index space: the
  measured cell nearest, in cells, to the query's nearest node; scipy's exact Euclidean
  distance transform);
* ``measured``: True when every node the table's interpolation blends for the query is a
  measured one (the 2^D corners for ``linear``, the nearest node for ``nearest``; for
  ``cubic`` the linear corners are tested);
* ``node_wi``, ``node_wo``: that nearest measured node's directions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.brdf.base import as_directions
from tables.interpolate import locate_axis


@dataclass(frozen=True)
class Support:
    """Per-query support of a table (shapes ``(...)`` of the queries; directions ``(..., 3)``)."""

    distance_deg: NDArray[np.float64]
    measured: NDArray[np.bool_]
    node_wi: NDArray[np.float64]
    node_wo: NDArray[np.float64]


def nearest_nodes(axes: tuple, rows: NDArray) -> NDArray[np.int64]:
    """Per-axis index of the node nearest to each row of grid coordinates ``(M, D) -> (M, D)``.

    NaN goes to the first node and ±inf to the edges; a periodic axis wraps.
    """
    out = np.empty(rows.shape, dtype=np.int64)
    for d, a in enumerate(axes):
        x = np.nan_to_num(rows[:, d], nan=a.nodes[0], posinf=a.nodes[-1], neginf=a.nodes[0])
        if a.period > 0.0:
            x = a.nodes[0] + np.mod(x - a.nodes[0], a.period)
        i = np.clip(np.searchsorted(a.nodes, x), 1, max(a.size - 1, 1))
        i = np.where(np.abs(x - a.nodes[i - 1]) <= np.abs(a.nodes[np.minimum(i, a.size - 1)] - x), i - 1, i)
        out[:, d] = np.clip(i, 0, a.size - 1)
        if a.period > 0.0 and a.size > 1:  # past the last node, the first one may be nearer
            wrap = (a.nodes[0] + a.period - x) < np.abs(x - a.nodes[out[:, d]])
            out[wrap, d] = 0
    return out


def _angle_deg(a: NDArray, b: NDArray) -> NDArray[np.float64]:
    """Angle between unit vectors (rows), degrees, accurate at small angles (atan2 form)."""
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    return np.degrees(np.arctan2(cross, np.sum(a * b, axis=-1)))


def corner_cells(param: Any, rows: NDArray) -> NDArray[np.int64]:
    """Flat (C-order) cell indices of the 2^D nodes multilinear interpolation blends.

    Parameters
    ----------
    param : tables.param.Parameterization
    rows : ndarray, shape (M, D)
        Grid coordinates (:meth:`Parameterization.coords`).

    Returns
    -------
    ndarray of int64, shape (M, 2^D)
        Corner k takes the upper bracket on axis d when bit d of k is set (a clamped query
        past an edge has both brackets on the edge node, so some corners repeat).
    """
    brackets = [locate_axis(a, rows[:, d])[:2] for d, a in enumerate(param.axes)]
    out = np.empty((rows.shape[0], 1 << len(brackets)), dtype=np.int64)
    for corner in range(out.shape[1]):
        idx = tuple(brackets[d][(corner >> d) & 1] for d in range(len(brackets)))
        out[:, corner] = np.ravel_multi_index(idx, param.shape)
    return out


def _corners_measured(table: Any, rows: NDArray, node: NDArray[np.int64]) -> NDArray[np.bool_]:
    mask = table.mask
    if mask.all():
        return np.ones(rows.shape[0], dtype=bool)
    if table.method == "nearest":
        return mask[tuple(node.T)]
    return np.all(mask.reshape(-1)[corner_cells(table.param, rows)], axis=1)


def support(table: Any, wi: ArrayLike, wo: ArrayLike) -> Support:
    """The support of ``table`` (a :class:`tables.Table`) at direction pairs (see the module).

    Parameters
    ----------
    table : tables.Table
    wi, wo : array_like, shape (..., 3)
        Unit directions; leading axes broadcast.
    """
    wi_a, wo_a = np.broadcast_arrays(as_directions(wi, "wi"), as_directions(wo, "wo"))
    lead = wi_a.shape[:-1]
    wi_r, wo_r = wi_a.reshape(-1, 3), wo_a.reshape(-1, 3)
    rows = table.param.coords(wi_r, wo_r)
    node = nearest_nodes(table.param.axes, rows)
    flat = np.ravel_multi_index(tuple(node.T), table.param.shape)
    valid = np.unravel_index(table.nearest_valid_cells()[flat], table.param.shape)
    coords = np.stack([a.nodes[i] for a, i in zip(table.param.axes, valid)], axis=-1)
    node_wi, node_wo = table.param.directions(coords)
    distance = np.maximum(_angle_deg(wi_r, node_wi), _angle_deg(wo_r, node_wo))
    measured = _corners_measured(table, rows, node)
    return Support(distance.reshape(lead), measured.reshape(lead), node_wi.reshape(lead + (3,)),
                   node_wo.reshape(lead + (3,)))


__all__ = ["Support", "support", "nearest_nodes", "corner_cells"]
