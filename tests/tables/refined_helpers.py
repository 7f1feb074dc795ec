"""Shared pieces of the refined-table tests (tests/tables/test_refined_*.py): tables, functions, fixtures.

Not a test module: imported by those modules (pytest puts this folder on ``sys.path``)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from tables.refined import PENDING, RefinedTable
from tables.refined.layout import LAYOUT_NAMES, RefinedLayout

BASES = {"iso3": (2, 2, 2), "iso3u": (2, 2, 3), "aniso4": (2, 2, 1, 2)}
#: The fields that define a table (compared bit for bit across a file round trip).
FIELDS = ("lattice", "values", "status", "origin", "level", "child", "split", "parent", "corners")


# ------------------------------------------------------------------------ helpers
def measure(table: RefinedTable, f, blind=()) -> np.ndarray:
    """Give every pending node f(its coordinates); the ids in ``blind`` are blind poses."""
    ids = np.flatnonzero(table.status == PENDING)
    table.set_readings(ids, f(table.coords_of(ids)), ~np.isin(ids, np.asarray(blind, dtype=np.int64)))
    return ids


def random_values(seed: int, channels: int = 2):
    rng = np.random.default_rng(seed)
    return lambda x: rng.uniform(0.1, 2.0, (len(x), channels))


def piecewise_multilinear(layout: RefinedLayout, base, seed: int, terms: int = 3, channels: int = 2):
    """Σ_terms Π_axes g_k(x_k), each g_k affine on every root cell (periodic on periodic axes).

    Every leaf lies in one root cell, so multilinear interpolation reproduces it exactly
    whatever the refinement; outside the box it is clamped (wrapped on periodic axes) as the
    table clamps its queries.
    """
    rng = np.random.default_rng(seed)
    lo, hi, per = layout.lo, layout.hi, layout.periodic
    knots = [np.linspace(lo[k], hi[k], b + 1) for k, b in enumerate(base)]
    coef = [rng.uniform(-1.0, 2.0, (terms, channels, b + 1)) for b in base]
    for k in np.flatnonzero(per):
        coef[k][..., -1] = coef[k][..., 0]

    def f(x):
        x = np.asarray(x, dtype=np.float64)
        out = np.zeros(x.shape[:-1] + (channels,))
        for t, c in itertools.product(range(terms), range(channels)):
            prod = np.ones(x.shape[:-1])
            for k in range(layout.ndim):
                xk = np.mod(x[..., k], hi[k]) if per[k] else np.clip(x[..., k], lo[k], hi[k])
                prod = prod * np.interp(xk, knots[k], coef[k][t, c])
            out[..., c] += prod
        return out

    return f


def reference_eval(table: RefinedTable, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Values at ``x`` (Q, d) by a brute-force search of the leaf boxes, and the leaf of each query.

    Half-open boxes [o, o + s) in finest-cell units, closed at the top of the domain; the
    queries are clamped or wrapped into the box first, as the table does.
    """
    lay, base = table.layout, np.asarray(table.base)
    u = (x - lay.lo) / (lay.hi - lay.lo) * base
    u = np.where(lay.periodic, np.mod(u, base), np.clip(u, 0.0, base))
    p, ext = u * float(1 << table.max_level), base << table.max_level
    leaves = table.leaves()
    o, s = table.origin[leaves], table.sizes(table.level[leaves])
    inside = (o <= p[:, None]) & ((p[:, None] < o + s) | ((p[:, None] == ext) & (o + s == ext)))
    hit = np.all(inside, axis=-1)
    assert np.all(hit.sum(axis=1) == 1), "every point lies in exactly one leaf"
    leaf = leaves[np.argmax(hit, axis=1)]
    w = (p - table.origin[leaf]) / table.sizes(table.level[leaf])
    bits = np.asarray(list(itertools.product((0, 1), repeat=lay.ndim)))
    weight = np.prod(np.where(bits[None] == 1, w[:, None, :], 1.0 - w[:, None, :]), axis=-1)
    return np.einsum("qj,qjc->qc", weight, table.values[table.corners[leaf]]), leaf


def grow_randomly(table: RefinedTable, f, rng: np.random.Generator, rounds: int, share: float = 0.3) -> None:
    """``rounds`` times, split a random share of the leaves along random axes (room permitting)."""
    d = table.layout.ndim
    bits = 1 << np.arange(d - 1, -1, -1)
    for _ in range(rounds):
        leaves = table.leaves()
        room = table.level[leaves] < table.max_level
        leaves, room = leaves[room.any(axis=1)], room[room.any(axis=1)]
        if not len(leaves):
            return
        pick = rng.random(len(leaves)) < share
        pick[rng.integers(len(leaves))] = True
        masks = np.array([rng.choice([m for m in range(1, 1 << d) if not m & ~np.sum(r * bits)]) for r in room[pick]])
        table.refine(leaves[pick], masks)
        measure(table, f)


def queries(layout: RefinedLayout, table: RefinedTable, rng: np.random.Generator, n: int = 300) -> np.ndarray:
    """Points inside the box, on the finest lattice (faces of cells), at the nodes and a little outside."""
    lo, hi = layout.lo, layout.hi
    inside = lo + (hi - lo) * rng.random((n, layout.ndim))
    ext = np.asarray(table.base) << table.max_level
    on_lattice = lo + (hi - lo) * rng.integers(0, ext + 1, (n, layout.ndim)) / ext
    outside = lo + (hi - lo) * rng.uniform(-0.3, 1.3, (n // 3, layout.ndim))
    return np.concatenate([inside, on_lattice, table.coords_of(np.arange(len(table.lattice))), outside])


def built(name: str = "iso3u", seed: int = 0, channels: int = 2, rounds: int = 2) -> RefinedTable:
    """A refined table with measured and blind nodes, wavelengths, a description and provenance."""
    layout = RefinedLayout(name)
    table = RefinedTable.empty(layout, BASES[name], 3, name="t", wavelengths_nm=[450.0, 600.0][:channels],
                               description="a test table", provenance={"sample": "random", "n": 3})
    f = random_values(seed, channels)
    ids = np.flatnonzero(table.status == PENDING)
    measure(table, f, blind=ids[[1, -1]])
    table.refine(np.arange(len(table.origin)))
    new = np.flatnonzero(table.status == PENDING)
    measure(table, f, blind=new[::7])
    grow_randomly(table, f, np.random.default_rng(seed), rounds)
    return table


def table_arrays(table: RefinedTable) -> dict:
    return {k: getattr(table, k).copy() for k in FIELDS}




@pytest.fixture(scope="module")
def tables_by_layout():
    return {name: built(name) for name in LAYOUT_NAMES}
