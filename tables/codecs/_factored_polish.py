"""The joint Levenberg-Marquardt polish of the factored fit, and the fit's driver.

:func:`fit_factors` runs the alternating non-negative least-squares sweeps of
:mod:`tables.codecs._factored_fit`, then :func:`polish`: one joint damped Gauss-Newton
system in the log of every factor (a direction that alternating sweeps take hundreds of
steps along converges in two), lobe by lobe, keeping the best state seen.
"""

from __future__ import annotations

import math
from dataclasses import replace
import numpy as np
from numpy.typing import NDArray
from tables.codecs._factored_kernels import half_width, lobe_warp
from tables.codecs.errors import FitError
from tables.codecs._factored_fit import Factors, FitData, FitOptions, STRETCH_RANGE, _accumulate, _check_table, _initial, _rewarp, _second_difference, _set_state, _slot_values, _state, _sweeps, cost, model_values, normalize, slot_hats, slot_values, update_table, weights


def _columns(fac: Factors, active: int) -> tuple[dict[int, int], int]:
    """Column offset of each distinct table in the joint system, and where ρd starts."""
    offsets, pos = {}, 0
    for table in sorted(set(fac.slot_table())):
        offsets[table] = pos
        pos += active * fac.tables[table].shape[1] * fac.tables[table].shape[2]
    return offsets, pos


def _stretch_derivative(data: FitData, fac: Factors, active: int, values: list[NDArray]) -> NDArray[np.float64]:
    """∂f̂/∂ln s_l at every sample, (active, C, M), by a forward difference (δ = 1e-4)."""
    rest = np.broadcast_to(data.geo, (active, 1, data.angles.shape[0]))
    for slot in range(1, 4):
        rest = rest * values[slot][:active]
    saved = fac.warp[:active, 4].copy()
    fac.warp[:active, 4] *= math.exp(1e-4)
    bumped = _slot_values(data, fac, 0)[:active]
    fac.warp[:active, 4] = saved
    return (bumped - values[0][:active]) / 1e-4 * rest


def _joint_system(data, fac, W, active, values, stretch):
    """Gauss-Newton H = JᵀWJ and b = -JᵀWr over every node in log parameters (z = ln v;
    ∂f/∂z = v ∂f/∂v), ρd (linear) and, with ``stretch``, ln s of each lobe; r = f̂ - f."""
    offsets, size = _columns(fac, active)
    channels, m = data.f.shape[1], data.angles.shape[0]
    total = size + channels + (active if stretch else 0)
    H, b = np.zeros((total, total)), np.zeros(total)
    r = model_values(data, fac, active, values) - data.f
    d_stretch = _stretch_derivative(data, fac, active, values) if stretch else None
    for c in range(channels):
        entries = []
        for s in range(4):
            table = fac.slot_table()[s]
            tab = fac.tables[table]
            n, ck = tab.shape[2], min(c, tab.shape[1] - 1)
            coef = np.broadcast_to(data.geo, (active, m))
            for other in range(4):
                if other != s:
                    coef = coef * values[other][:active, min(c, values[other].shape[1] - 1)]
            for lobe in range(active):
                k, t = slot_hats(data, fac, s, lobe, n)
                col, v = offsets[table] + (lobe * tab.shape[1] + ck) * n, tab[lobe, ck]
                entries += [(col + k, coef[lobe] * (1.0 - t) * v[k]), (col + k + 1, coef[lobe] * t * v[k + 1])]
        entries.append((np.full(m, size + c), np.full(m, 1.0 / math.pi)))
        if stretch:
            entries += [(np.full(m, size + channels + lobe), d_stretch[lobe, min(c, d_stretch.shape[1] - 1)])
                        for lobe in range(active)]
        _accumulate(H, b, entries, -r[:, c], W[:, c])
    return H, b, size


def _log_rows(fac: Factors, active: int) -> list[tuple[int, NDArray]]:
    """(column offset, view) of every table row (lobe, channel group) in the joint system."""
    offsets, _ = _columns(fac, active)
    return [(offsets[t] + (lobe * fac.tables[t].shape[1] + g) * fac.tables[t].shape[2], fac.tables[t][lobe, g])
            for t in offsets for lobe in range(active) for g in range(fac.tables[t].shape[1])]


def _penalty(fac: Factors, active: int) -> float:
    """Σ ‖Δ ln v‖² over every table row (the log-space smoothness of the polish)."""
    return float(sum(np.sum(np.diff(np.log(row), 2) ** 2) for _, row in _log_rows(fac, active)))


def polish(data: FitData, fac: Factors, W: NDArray, active: int, opts: FitOptions) -> list[float]:
    """Levenberg-Marquardt on every node at once, in log parameters (Marquardt 1963).

    Alternating least squares crawls along the near-gauge valleys of this model (ln G +=
    a cosθ, ln F -= 2a cosθd, ln D nearly compensating, since cosθi + cosθo = 2 cosθh cosθd),
    which a joint Gauss-Newton step crosses at once.  The smoothness prior becomes λ ‖Δ ln v‖²;
    v = e^z stays positive; a rejected step raises the damping μ (x10), an accepted one lowers it (/3).
    """
    floor = [(col, row) for col, row in _log_rows(fac, active)]
    for _, row in floor:
        row[:] = np.maximum(row, 1e-9 * max(float(row.max()), 1e-300))
    norm = float(np.sum(W * data.f ** 2))
    mu, history = 1e-9, []
    for _ in range(opts.polish):
        values = slot_values(data, fac)
        H, b, size = _joint_system(data, fac, W, active, values, opts.stretch)
        lam = opts.smooth * float(np.trace(H)) / H.shape[0]
        for col, row in _log_rows(fac, active):
            delta = _second_difference(row.size)
            sl = slice(col, col + row.size)
            H[sl, sl] += lam * delta.T @ delta
            b[sl] -= lam * delta.T @ (delta @ np.log(row))
        objective = cost(data, fac, W, active, values) + lam * _penalty(fac, active) / norm
        history.append(objective)
        saved = _state(fac)
        for _attempt in range(8):
            damping = mu * (np.diag(H) + 1e-9 * float(np.trace(H)) / H.shape[0])
            step = np.linalg.solve(H + np.diag(damping), b)
            if not np.all(np.isfinite(step)):
                raise FitError("the polish step of the fit is non-finite")
            for col, row in _log_rows(fac, active):
                row *= np.exp(np.clip(step[col:col + row.size], -2.0, 2.0))
            channels = fac.rho_d.size
            fac.rho_d[:] = np.maximum(fac.rho_d + step[size:size + channels], 0.0)
            if opts.stretch:
                grown = fac.warp[:active, 4] * np.exp(np.clip(step[size + channels:], -0.5, 0.5))
                fac.warp[:active, 4] = np.clip(grown, STRETCH_RANGE[0], STRETCH_RANGE[1])
            normalize(fac, active)
            trial = cost(data, fac, W, active) + lam * _penalty(fac, active) / norm
            if np.isfinite(trial) and trial < objective:
                mu = max(mu / 3.0, 1e-12)
                break
            _set_state(fac, saved)
            mu *= 10.0
        else:
            break
        if objective - trial <= opts.tol * objective:
            break
    for table in range(4):
        _check_table(fac, table)
    return history


def fit_factors(data: FitData, opts: FitOptions) -> tuple[Factors, list[float]]:
    """Fit the factors to the samples (module docstring); returns them and the cost history.

    Raises
    ------
    FitError
        A solve failed, a factor went negative or non-finite, or the cost diverged.
    """
    W = weights(data, opts.eps)
    fac = _initial(data.f.shape[1], opts)
    history: list[float] = []
    best: tuple[float, list[NDArray]] | None = None
    for active in range(1, opts.lobes + 1):
        update_table(data, fac, W, 0, active, opts.smooth, slot_values(data, fac))  # the new lobe's D
        if opts.warp_h == "auto":  # a few sweeps on the √ warp measure the lobe, then its own warp
            history += _sweeps(data, fac, W, active, replace(opts, iterations=min(opts.iterations, 4)))
            lobe = active - 1
            _rewarp(fac, lobe, lobe_warp(half_width(fac.tables[0][lobe].max(axis=0), fac.warp[lobe, 0])))
        history += _sweeps(data, fac, W, active, opts)
        history += polish(data, fac, W, active, opts)
        best = _keep_best(data, fac, W, best)  # a lobe that fits worse (a poorer optimum) goes off
    return fac, history


def _keep_best(data: FitData, fac: Factors, W: NDArray, best: tuple[float, list[NDArray]] | None):
    """The (cost, state) of the better of ``fac`` and ``best``; ``fac`` is set to it.

    Lobes are added one at a time from D = 0, so the state before a lobe was added is a
    valid model with that lobe off: the fit never returns more lobes that fit worse."""
    now = cost(data, fac, W)
    if best is not None and not now < best[0]:
        _set_state(fac, best[1])
        return best
    return now, _state(fac)
