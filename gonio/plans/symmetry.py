"""Reductions: leave out the poses a material's symmetries make redundant.

Three symmetries of a BRDF f(wi, wo), each a group acting on direction pairs:

* **reciprocity** (Helmholtz): f(wi, wo) = f(wo, wi); the swap of light and detector;
* **isotropy**: f is unchanged when both directions rotate about the normal, so φi = 0 can
  be fixed and only φo - φi matters;
* **bilateral symmetry** about the x-z plane: f is unchanged by the mirror y -> -y
  (φ -> -φ on both directions); for an isotropic material this is φd -> -φd, which with
  reciprocity halves φd's range to [0, π/2] (Romeiro, Vasilyev & Zickler, "Passive
  Reflectometry", ECCV 2008).

:func:`reduce_poses` keeps the first pose of every orbit in a pose set: it maps each pose to
a canonical representative of its orbit (rotate to φi = 0, then the lexicographically
smallest of the swap / mirror images, angles quantized to :data:`QUANTUM`) and keeps one
pose per distinct representative.  :func:`expected_count` gives the number of orbits of a
:func:`~gonio.plans.grids.uniform_grid` in closed form by Burnside's lemma, so the reduction
factor is known before measuring.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gonio.errors import PlanError
from gonio.poses import TWO_PI, as_poses, fold_phi

#: Angles closer than this (rad) are the same for the reduction (far below any stage's resolution).
QUANTUM = 1e-9


@dataclass(frozen=True)
class Symmetry:
    """Which symmetries the material has (all off: measure everything)."""

    reciprocal: bool = False
    isotropic: bool = False
    bilateral: bool = False


def _canonical_rotation(p: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotate about the normal so that φi = 0 (φo = 0 when the light is on the pole)."""
    pole_i = p[:, 0] < QUANTUM
    shift = np.where(pole_i, p[:, 3], p[:, 1])
    out = p.copy()
    out[:, 1] = 0.0
    out[:, 3] = fold_phi(p[:, 3] - shift)
    return out


def _mirror(p: NDArray[np.float64]) -> NDArray[np.float64]:
    out = p.copy()
    out[:, 1] = fold_phi(-p[:, 1])
    out[:, 3] = fold_phi(-p[:, 3])
    return out


def _keys(p: NDArray[np.float64]) -> NDArray[np.int64]:
    """Quantized angles; φ is 0 on the pole, and an azimuth a hair below 2π wraps to 0."""
    q = p.copy()
    q[:, 1] = np.where(p[:, 0] < QUANTUM, 0.0, p[:, 1])
    q[:, 3] = np.where(p[:, 2] < QUANTUM, 0.0, p[:, 3])
    k = np.rint(q / QUANTUM).astype(np.int64)
    period = int(round(TWO_PI / QUANTUM))
    k[:, 1::2] %= period
    return k


def _lex_less(a: NDArray[np.int64], b: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Row-wise ``a < b`` in lexicographic order, key arrays ``(N, 4)``."""
    differ = a != b
    first = np.argmax(differ, axis=1)
    rows = np.arange(len(a))
    return differ[rows, first] & (a[rows, first] < b[rows, first])


def canonical_poses(poses: ArrayLike, symmetry: Symmetry) -> NDArray[np.float64]:
    """The representative of each pose's orbit, ``(N, 4) -> (N, 4)`` (rad).

    With isotropy it has φi = 0; among the swap / mirror images the one with the
    lexicographically smallest quantized (θi, φi, θo, φo) is taken.
    """
    p = as_poses(poses)
    images = [p, p[:, [2, 3, 0, 1]]] if symmetry.reciprocal else [p]
    if symmetry.bilateral:
        images += [_mirror(q) for q in images]
    if symmetry.isotropic:
        images = [_canonical_rotation(q) for q in images]
    best, best_key = images[0], _keys(images[0])
    for q in images[1:]:
        key = _keys(q)
        take = _lex_less(key, best_key)
        best = np.where(take[:, None], q, best)
        best_key = np.where(take[:, None], key, best_key)
    return best


def canonical_keys(poses: ArrayLike, symmetry: Symmetry) -> NDArray[np.int64]:
    """Integer key ``(N, 4)`` of each pose's orbit: equal keys, equivalent poses."""
    return _keys(canonical_poses(poses, symmetry))


def reduce_poses(poses: ArrayLike, symmetry: Symmetry) -> NDArray[np.intp]:
    """Indices (ascending) of the poses to measure: the first pose of every orbit, shape (M,)."""
    keys = canonical_keys(poses, symmetry)
    if len(keys) == 0:
        return np.zeros(0, dtype=np.intp)
    _, first = np.unique(keys, axis=0, return_index=True)
    return np.sort(first)


def reduction_factor(poses: ArrayLike, symmetry: Symmetry) -> float:
    """N / M: how many times fewer poses :func:`reduce_poses` keeps."""
    p = as_poses(poses)
    return len(p) / max(len(reduce_poses(p, symmetry)), 1)


def expected_count(n_theta: int, n_phi: int, symmetry: Symmetry) -> int:
    """Number of orbits of ``uniform_grid(n_theta, n_phi)`` (``n_phi`` even), by Burnside.

    The grid's θ nodes are cell centres (none on the pole), its φ nodes k 2π/n_phi, so the
    grid is closed under every symmetry.  The orbit count is the mean, over the group, of
    the number of grid points each element fixes.  With isotropy the points are
    (θi, θo, Δφ), n_t² n_φ of them, and the elements fix: swap (θi = θo, Δφ ∈ {0, π}) 2 n_t,
    mirror (Δφ ∈ {0, π}) 2 n_t², swap∘mirror (θi = θo) n_t n_φ.  Without isotropy the
    points are pairs of the M = n_t n_φ directions: swap fixes M, mirror (both φ ∈ {0, π})
    (2 n_t)², swap∘mirror (wo the mirror of wi) M.
    """
    if n_phi % 2 or n_phi < 2 or n_theta < 1:
        raise PlanError(f"expected_count needs n_theta >= 1 and an even n_phi >= 2; got {n_theta}, {n_phi}")
    nt, npf = n_theta, n_phi
    if symmetry.isotropic:
        fixed = {"id": nt * nt * npf, "swap": 2 * nt, "mirror": 2 * nt * nt, "both": nt * npf}
    else:
        m = nt * npf
        fixed = {"id": m * m, "swap": m, "mirror": 4 * nt * nt, "both": m}
    elements = [("id", True), ("swap", symmetry.reciprocal), ("mirror", symmetry.bilateral),
                ("both", symmetry.reciprocal and symmetry.bilateral)]
    counts = [fixed[name] for name, present in elements if present]
    total, order = sum(counts), len(counts)
    return total // order


__all__ = ["Symmetry", "QUANTUM", "canonical_poses", "canonical_keys", "reduce_poses", "reduction_factor", "expected_count"]
