"""Fitting the factored microfacet model: alternating NNLS, then a joint Levenberg-Marquardt.

The model (Bagher, Snyder & Nowrouzezahrai 2016, Eq. 1, with a detector-side G', several
lobes and a stretched θh' per lobe, :func:`._factored_kernels.stretched`) is, per channel c,

    f_c = ρd_c/π + Σ_l D_lc(θh') F_lc(θd) G_l(θi) G'_l(θo) / (4 cosθi cosθo),

each factor a 1-D table with linear interpolation (:mod:`._factored_kernels`).

Stage 1 (:func:`update_table`, :func:`_sweeps`).  With all factors but one fixed, f is
linear in that factor's nodes, so each step is a linear least-squares problem (the
alternating scheme of Bagher et al. 2016, Sec. 4, who fit in log space; here weights make
it a relative-error fit):

    min Σ_m,c W_mc (f̂_mc - f_mc)² + λ Σ_k (v_max/v̄_k)² (v_{k-1} - 2 v_k + v_{k+1})²,  v >= 0,

with W_mc = w_m / (f_mc + ε_c)², w_m the sample's weight (cos²θi times its importance
weight: the measure of :func:`tables.metrics.cosine_weighted_rel_rmse`), ε_c = ``eps``
times the channel's median value (ε -> ∞ is the cosine-weighted L2 metric itself, ε -> 0 a
relative, log-like error), and a smoothness penalty on second differences weighted by
(v_max/v̄_k)², v̄ the previous iterate (a curvature relative to the local value: a sharp
peak is not flattened, a low tail is smooth in log terms), scaled by the mean diagonal of
the data term so ``smooth`` is dimensionless.  Positivity is exact: each step is a
non-negative least-squares problem (Lawson-Hanson ``nnls`` on the Cholesky factor of the
normal equations).  Lobes are added one at a time (each new lobe starts from the D that
best explains what the others leave), so they do not start symmetric; ρd is solved with D.

Stage 2 (:func:`polish`): Levenberg-Marquardt over every node, ρd and the stretches at
once, in log parameters (positivity by construction), with the smoothness as λ ‖Δ ln v‖².
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.linalg import cho_factor, solve_triangular
from scipy.optimize import nnls

from tables.codecs._factored_kernels import hats, node_angles
from tables.codecs.errors import FitError

#: Range of a lobe's stretch s (its width across the plane of n and h over the width in it).
STRETCH_RANGE = (0.25, 8.0)
#: Factor tables and the angle each is a function of (columns of :func:`angles_rows`).
KINDS = ("D", "F", "G", "Gp")
AXES = ("theta_h", "theta_d", "theta_i", "theta_o")


@dataclass
class Factors:
    """The factor tables of a fitted model.

    Attributes
    ----------
    rho_d : ndarray (C,)
        Diffuse albedo per channel (f gains ρd/π, 1/sr).
    tables : list of 4 ndarrays (L, C or 1, n_k)
        D (1/sr), F, G, G' node values per lobe (a channel axis of 1 is shared).  When
        ``reciprocal`` the last entry is the same array as the third.
    warp : ndarray (L, 5)
        Warp exponent p of each lobe's D, F, G and G' axes, and the lobe's stretch s
        (θh' = θh sqrt(cos²ψ + sin²ψ/s²), ``_factored_kernels.stretched``).
    reciprocal : bool
        G' is G: f(wi, wo) = f(wo, wi) exactly.
    """

    rho_d: NDArray[np.float64]
    tables: list[NDArray[np.float64]]
    warp: NDArray[np.float64]
    reciprocal: bool = False

    @property
    def lobes(self) -> int:
        return int(self.tables[0].shape[0])

    def slot_table(self) -> tuple[int, int, int, int]:
        """Which table serves each of the 4 angle slots (θh, θd, θi, θo)."""
        return (0, 1, 2, 2) if self.reciprocal else (0, 1, 2, 3)


@dataclass
class FitData:
    """Samples of a fit: angles (M, 4), targets f (M, C) in 1/sr, sample weights w (M,)."""

    angles: NDArray[np.float64]
    f: NDArray[np.float64]
    w: NDArray[np.float64]
    geo: NDArray[np.float64] = field(init=False)  #: 1/(4 cosθi cosθo), (M,)
    _hats: dict = field(init=False, default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.geo = 0.25 / (np.cos(self.angles[:, 2]) * np.cos(self.angles[:, 3]))

    def theta(self, slot: int, stretch: float = 1.0) -> NDArray[np.float64]:
        """The angle of a slot at every sample (slot 0: the stretched θh')."""
        if slot > 0 or stretch == 1.0:
            return self.angles[:, slot]
        return self.angles[:, 0] * np.sqrt(1.0 - self.angles[:, 4] * (1.0 - 1.0 / stretch ** 2))

    def hats(self, slot: int, p: float, n: int, stretch: float = 1.0) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """:func:`hats` of a slot's angle, cached by (slot, p, n, stretch) (a few entries)."""
        key = (slot, float(p), int(n), float(stretch) if slot == 0 else 1.0)
        if key not in self._hats:
            if len(self._hats) > 64:
                self._hats.clear()
            self._hats[key] = hats(self.theta(slot, key[3]), p, n)
        return self._hats[key]


def slot_hats(data: FitData, fac: Factors, slot: int, lobe: int, n: int) -> tuple[NDArray, NDArray]:
    """Node indices and weights of one lobe's factor in one slot at every sample."""
    return data.hats(slot, fac.warp[lobe, slot], n, fac.warp[lobe, 4])


def _slot_values(data: FitData, fac: Factors, slot: int) -> NDArray[np.float64]:
    """Factor values of one angle slot at every sample: (L, C or 1, M)."""
    table = fac.tables[fac.slot_table()[slot]]
    out = np.empty(table.shape[:2] + (data.angles.shape[0],))
    for lobe in range(fac.lobes):
        k, t = slot_hats(data, fac, slot, lobe, table.shape[2])
        out[lobe] = (1.0 - t) * table[lobe][:, k] + t * table[lobe][:, k + 1]
    return out


def slot_values(data: FitData, fac: Factors) -> list[NDArray[np.float64]]:
    """:func:`_slot_values` of the 4 slots (refreshed by :func:`update_table` as it goes)."""
    return [_slot_values(data, fac, s) for s in range(4)]


def model_values(data: FitData, fac: Factors, active: int | None = None,
                 values: list[NDArray] | None = None) -> NDArray[np.float64]:
    """f̂ at the samples (M, C) using the first ``active`` lobes (all by default)."""
    active = fac.lobes if active is None else active
    values = slot_values(data, fac) if values is None else values
    prod = np.ones((active, 1, data.angles.shape[0]))
    for slot in range(4):
        prod = prod * values[slot][:active]
    spec = prod.sum(axis=0).T * data.geo[:, None] if active else 0.0
    return fac.rho_d[None, :] / math.pi + spec


def weights(data: FitData, eps: float) -> NDArray[np.float64]:
    """W_mc = w_m / (f_mc + ε_c)², ε_c = eps x median positive f of channel c (module docstring)."""
    scale = np.array([np.median(col[col > 0]) if np.any(col > 0) else 1.0 for col in data.f.T])
    if math.isinf(eps):
        return data.w[:, None] / scale[None, :] ** 2
    return data.w[:, None] / (data.f + eps * scale[None, :]) ** 2


def cost(data: FitData, fac: Factors, W: NDArray, active: int | None = None,
         values: list[NDArray] | None = None) -> float:
    """Σ W (f̂ - f)² / Σ W f²: the relative weighted residual of the fit (dimensionless)."""
    r = model_values(data, fac, active, values) - data.f
    return float(np.sum(W * r * r) / np.sum(W * data.f * data.f))


def _second_difference(n: int) -> NDArray[np.float64]:
    """The (n - 2, n) second-difference matrix."""
    delta = np.zeros((n - 2, n))
    rows = np.arange(n - 2)
    delta[rows, rows], delta[rows, rows + 1], delta[rows, rows + 2] = 1.0, -2.0, 1.0
    return delta


def _smoothness(prev: NDArray, n: int) -> NDArray[np.float64]:
    """Δᵀ diag((v_max/v̄)²) Δ of one factor row (n,): second differences relative to the
    previous values v̄ (floored at 1e-3 v_max); plain second differences while v̄ is all 0."""
    top = float(np.max(np.abs(prev)))
    rel = top / np.maximum(np.abs(prev[1:-1]), 1e-3 * top) if top > 0.0 else np.ones(n - 2)
    delta = _second_difference(n)
    return (delta.T * rel ** 2) @ delta


def _nnls_normal(H: NDArray, b: NDArray, what: str) -> NDArray[np.float64]:
    """argmin_{x >= 0} xᵀHx - 2 bᵀx through the Cholesky factor of H (H = RᵀR)."""
    ridge = 1e-12 * max(float(np.trace(H)) / H.shape[0], 1e-300)
    for _ in range(6):
        try:
            R, _lower = cho_factor(H + ridge * np.eye(H.shape[0]), lower=False)
            break
        except np.linalg.LinAlgError:
            ridge *= 1e3
    else:
        raise FitError(f"the normal equations of {what} are not positive definite")
    R = np.triu(R)
    rhs = solve_triangular(R, b, trans="T")
    x, _ = nnls(R, rhs, maxiter=50 * H.shape[0])
    if not np.all(np.isfinite(x)):
        raise FitError(f"{what}: the solve returned non-finite node values")
    return x


def _accumulate(H: NDArray, b: NDArray, entries: list[tuple[NDArray, NDArray]], y: NDArray, w: NDArray) -> None:
    """Add Σ_rows w a aᵀ to H and Σ_rows w y a to b, each design row a given by its
    nonzero entries (column index array, value array), one pair per entry position
    (repeated columns add up).  One sparse product: cost ~ rows x entries²."""
    m, size = y.shape[0], H.shape[0]
    cols = np.concatenate([c for c, _ in entries])
    vals = np.concatenate([v for _, v in entries])
    A = sp.csr_matrix((vals, (np.tile(np.arange(m), len(entries)), cols)), shape=(m, size))
    Aw = A.multiply(w[:, None]).tocsr()
    H += (A.T @ Aw).toarray()
    b += Aw.T @ y


def _normal_equations(data, fac, W, table, active, group, values):
    """H (P, P) and b (P,) of one table's update for one channel group (P = active·n, plus
    C ρd columns for D): rows per channel and per angle slot the table serves."""
    slots = [s for s in range(4) if fac.slot_table()[s] == table]
    n, channels = fac.tables[table].shape[2], data.f.shape[1]
    size = active * n + (channels if table == 0 else 0)
    H, b = np.zeros((size, size)), np.zeros(size)
    m = data.angles.shape[0]
    for c in group:
        for s in slots:
            coef = np.broadcast_to(data.geo, (active, m))
            for other in range(4):
                if other != s:
                    v = values[other]
                    coef = coef * v[:active, min(c, v.shape[1] - 1)]
            entries = []
            for lobe in range(active):
                k, t = slot_hats(data, fac, s, lobe, n)
                entries += [(lobe * n + k, coef[lobe] * (1.0 - t)), (lobe * n + k + 1, coef[lobe] * t)]
            y = data.f[:, c]
            if table == 0:  # ρd_c joins the D update
                entries.append((np.full(m, active * n + c), np.full(m, 1.0 / math.pi)))
            else:
                y = y - fac.rho_d[c] / math.pi
            _accumulate(H, b, entries, y, W[:, c] / len(slots))
    return H, b


def update_table(data: FitData, fac: Factors, W: NDArray, table: int, active: int, smooth: float,
                 values: list[NDArray]) -> None:
    """Solve one factor table (and ρd with D) for its best non-negative values, in place;
    ``values`` (:func:`slot_values`) is refreshed for the slots the table serves."""
    tab = fac.tables[table]
    n, channels = tab.shape[2], data.f.shape[1]
    groups = [[c] for c in range(channels)] if tab.shape[1] == channels and channels > 1 else [list(range(channels))]
    for g, group in enumerate(groups):
        H, b = _normal_equations(data, fac, W, table, active, group, values)
        lam = smooth * float(np.trace(H)) / H.shape[0]
        for lobe in range(active):
            sl = slice(lobe * n, (lobe + 1) * n)
            H[sl, sl] += lam * _smoothness(tab[lobe, g], n)
        x = _nnls_normal(H, b, f"factor {KINDS[table]} (channel group {g})")
        tab[:active, g] = x[: active * n].reshape(active, n)
        if table == 0:
            fac.rho_d[group] = x[active * n:][group]
    _check_table(fac, table)
    for s in range(4):
        if fac.slot_table()[s] == table:
            values[s] = _slot_values(data, fac, s)


def _check_table(fac: Factors, table: int) -> None:
    tab = fac.tables[table]
    if not np.all(np.isfinite(tab)) or np.any(tab < 0.0):
        raise FitError(f"factor {KINDS[table]} went non-finite or negative during the fit")


def normalize(fac: Factors, active: int) -> None:
    """Fix the scale gauge: F, G, G' have their largest node = 1 per lobe; D takes the scale."""
    for table in sorted(set(fac.slot_table()[1:])):
        for lobe in range(active):
            top = float(np.max(fac.tables[table][lobe]))
            if top > 0.0:
                fac.tables[table][lobe] /= top
                power = 2 if fac.reciprocal and table == 2 else 1
                fac.tables[0][lobe] *= top ** power


@dataclass(frozen=True)
class FitOptions:
    """Shape and regularization of a fit (see :func:`tables.codecs.factored.fit_readings`)."""

    lobes: int = 1
    nodes: tuple[int, int, int, int] = (90, 32, 32, 32)
    per_channel: tuple[bool, bool, bool, bool] = (True, True, False, False)
    reciprocal: bool = False
    warp_h: float | str = "auto"
    eps: float = 1.0
    smooth: float = 1e-6
    iterations: int = 10
    polish: int = 30
    tol: float = 1e-5
    stretch: bool = True


def _initial(channels: int, opts: FitOptions) -> Factors:
    """F = G = G' = 1, D = 0, ρd = 0; warps: √ on θh (or ``warp_h``), identity elsewhere."""
    lobes = opts.lobes
    tables = [np.ones((lobes, channels if pc else 1, n)) for n, pc in zip(opts.nodes, opts.per_channel)]
    tables[0][:] = 0.0
    p_h = 0.5 if opts.warp_h == "auto" else float(opts.warp_h)
    warp = np.tile([p_h, 1.0, 1.0, 1.0, 1.0], (lobes, 1))
    if opts.reciprocal:
        tables[3] = tables[2]
    return Factors(np.zeros(channels), tables, warp, opts.reciprocal)


def _rewarp(fac: Factors, lobe: int, p: float) -> None:
    """Move lobe ``lobe``'s D to warp p: its values interpolated at the new nodes."""
    row = fac.tables[0][lobe]
    new = node_angles(row.shape[1], p)
    k, t = hats(new, fac.warp[lobe, 0], row.shape[1])
    fac.tables[0][lobe] = (1.0 - t) * row[:, k] + t * row[:, k + 1]
    fac.warp[lobe, 0] = p


def _state(fac: Factors) -> list[NDArray]:
    """Copies of every array a step changes (ρd, the distinct tables; the warps and
    stretches last, which the ALS line search leaves alone)."""
    return [fac.rho_d.copy()] + [t.copy() for t in fac.tables[: 3 if fac.reciprocal else 4]] + [fac.warp.copy()]


def _set_state(fac: Factors, state: list[NDArray]) -> None:
    fac.rho_d[:] = state[0]
    for tab, new in zip(fac.tables, state[1:-1]):
        tab[:] = new
    fac.warp[:] = state[-1]


def _extrapolate(data, fac, W, active, prev, current, step):
    """Try x + step (x - x_prev) (clipped at 0): kept, and the cost returned, when it is lower.

    The line search of CP-ALS (Bro 1998, Sec. 4.3; Rajih, Comon & Harshman 2008, "Enhanced
    line search"), which crosses the long flat valleys ("swamps") of alternating least
    squares in a few sweeps instead of hundreds.
    """
    base = cost(data, fac, W, active)
    _set_state(fac, [np.maximum(c + step * (c - p), 0.0) for p, c in zip(prev[:-1], current[:-1])] + [current[-1]])
    normalize(fac, active)
    trial = cost(data, fac, W, active)
    if np.isfinite(trial) and trial < base:
        return trial
    _set_state(fac, current)
    return None


def _sweeps(data: FitData, fac: Factors, W: NDArray, active: int, opts: FitOptions) -> list[float]:
    """ALS sweeps with line search until the cost improves by less than ``tol`` (relative)."""
    tables = [0, 1, 2] + ([] if opts.reciprocal else [3])
    history = [cost(data, fac, W, active)]
    step = 1.0
    for _ in range(opts.iterations):
        prev = _state(fac)
        values = slot_values(data, fac)
        for table in tables:
            update_table(data, fac, W, table, active, opts.smooth, values)
        normalize(fac, active)
        now = cost(data, fac, W, active)
        if len(history) > 1 and math.isfinite(now):
            better = _extrapolate(data, fac, W, active, prev, _state(fac), step)
            now, step = (better, min(step * 2.0, 64.0)) if better is not None else (now, max(step / 4.0, 0.25))
        history.append(now)
        if not math.isfinite(history[-1]) or history[-1] > 10.0 * history[0] + 1.0:
            raise FitError(f"the fit diverged: cost {history[0]:.3g} -> {history[-1]:.3g} after "
                           f"{len(history) - 1} sweeps")
        if history[-2] - history[-1] <= opts.tol * history[-2]:
            break
    return history
