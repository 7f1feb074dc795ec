"""The instrument's cones divided out of a table: Van Cittert / Jansson iteration through the cubature.

Every reading is the BRDF averaged over the beam cone (half-angle δb around wi, the
source's divergence) and the detector cone (δd around wo, its aperture), uniform in solid
angle (:func:`sim.instrument.cubature.cone_average`).  A table built from readings stores
those averages m at its nodes.  Issue 14 (sec. 5) asks for the inverse: fit the
representation "through the forward model of the cones rather than to the raw readings",
that is, look for node values v whose table, read through the same cones at every node's
pose, gives back m:

    A(v) = m,    A(v)_n = ⟨ table(v) ⟩ over the cones at (wi_n, wo_n),

with A the instrument's own cubature applied to the table that interpolates v.  It is
solved by the damped fixed-point iteration of P. H. van Cittert (Z. Physik 69, 298-308,
1931, "Zum Einfluß der Spaltbreite auf die Intensitätsverteilung in Spektrallinien. II")
with the positivity constraint of P. A. Jansson (ed.), *Deconvolution of Images and
Spectra*, 2nd ed., Academic Press, 1997, Ch. 4 (a BRDF is never negative):

    v_0 = m,    v_{k+1} = max(0, v_k + ω (m − A(v_k))).

The iteration converges for 0 < ω < 2 where A's eigenvalues lie in (0, 1] (an average
with non-negative weights).  Each step's size is measured against the readings' own noise (σ
per node where the table carries uncertainties), else against ``tol`` times the readings'
RMS per channel; the iteration stops when a step is below that scale (``"noise"`` /
``"tolerance"``) or after ``max_iter`` steps (``"max_iter"``).  Zero cones are the
identity.  Van Cittert's iteration semi-converges (Jansson 1997, Ch. 3): here the forward
model is the cone average of a *multilinear interpolant*, whose kinks at the nodes give it
a smear several times the instrument's where the cells are wider than the cones, so the
fixed point over-sharpens the nodes; on the refine trees of ``bench/bench_smear.py`` the
first step gains the most and later ones give part of it back (RGL paint 2.03 % -> 1.96 %
after one step, 2.07 % after three; gold GGX α = 0.3 1.17 % -> 1.07 % -> 1.11 %), hence
``max_iter = 1`` by default (the classic one-step correction 2m − A(m)).

:func:`deconvolve` is the one code path: node directions, measured values and a callable
that rebuilds a BRDF from node values.  :func:`deconvolve_table` applies it to a
:class:`tables.refined.RefinedTable` (its measured nodes; filled nodes are made again from
the corrected values by the rules that made them, :func:`tables.refined.fill.refill`) or a
gridded :class:`tables.Table` (its valid nodes; masked cells keep following their nearest
valid one), and records what it did in the table's provenance (``"deconvolution"``).
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, fields
from typing import Any, Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.geometry import spherical_to_cartesian
from sim.instrument.cubature import cone_average
from tables.errors import DeconvolutionError

Array = NDArray[np.float64]
#: Largest cone half-angle accepted (rad): beyond it the cones are no instrument's.
MAX_CONE = math.radians(20.0)
#: What the values of a deconvolved table are, for its provenance.
HOW = ("readings (cone averages) deconvolved by the known beam and detector cones: damped Van Cittert "
       "iteration v <- max(0, v + omega (m - A(v))), A = sim.instrument.cubature.cone_average of the table "
       "interpolating v at each node's pose (Van Cittert 1931; Jansson 1997; issue 14 sec. 5)")


@dataclass(frozen=True)
class Deconvolution:
    """What a deconvolution did.

    Attributes
    ----------
    values : ndarray, (N, C)
        The corrected node values (1/sr), finite, and >= 0 once a step is taken (with no
        step, the readings as given).
    iterations : int
        Steps taken (0 for zero cones or ``max_iter = 0``).
    steps : tuple of float
        Size of each step: RMS over nodes and channels of the update divided by the
        stopping scale (σ, or ``tol`` x the readings' RMS per channel); < 1 stops.
    correction : float
        ‖v − m‖ / ‖m‖ over nodes and channels (dimensionless).
    correction_max : float
        max |v − m| / max |m| (dimensionless).
    residual : float
        ‖m − A(v)‖ / ‖m‖ before the last step (dimensionless; 0 when no step was taken).
    stopped : str
        ``"identity"``, ``"noise"``, ``"tolerance"`` or ``"max_iter"``.
    points : int
        BRDF evaluations the forward model took (all steps).
    unresolved : int
        Node averages the cubature did not resolve to its tolerance in the last step.
    omega : float
        The damping ω.
    wall_s : float
        Wall seconds.
    """

    values: Array
    iterations: int
    steps: tuple[float, ...]
    correction: float
    correction_max: float
    residual: float
    stopped: str
    points: int
    unresolved: int
    omega: float
    wall_s: float

    def describe(self) -> dict[str, Any]:
        """Everything but the values, JSON-able (for a table's provenance)."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "values"}
        out["steps"] = list(self.steps)
        return out


def _number(name: str, value: Any, lo: float, hi: float, lo_open: bool = False, hi_open: bool = False) -> float:
    ok = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)
    ok = ok and math.isfinite(value) and (value > lo if lo_open else value >= lo)
    ok = ok and (value < hi if hi_open else value <= hi)
    if not ok:
        brackets = ("(" if lo_open else "[") + f"{lo:g}, {hi:g}" + (")" if hi_open else "]")
        raise DeconvolutionError(f"{name} must be a number in {brackets}; got {value!r}")
    return float(value)


def _arrays(wi: ArrayLike, wo: ArrayLike, measured: ArrayLike, sigma: ArrayLike | None) -> tuple[Array, ...]:
    """Checked ``wi, wo (N, 3)``, ``measured (N, C)`` and ``sigma (N, C)`` (or None)."""
    wi, wo = np.asarray(wi, dtype=np.float64), np.asarray(wo, dtype=np.float64)
    m = np.asarray(measured, dtype=np.float64)
    if wi.ndim != 2 or wi.shape[1] != 3 or wo.shape != wi.shape:
        raise DeconvolutionError(f"wi and wo must both be (N, 3); got {wi.shape} and {wo.shape}")
    if not (np.all(np.isfinite(wi)) and np.all(np.isfinite(wo))):
        raise DeconvolutionError("wi and wo must be finite unit vectors")
    if m.ndim != 2 or m.shape[0] != wi.shape[0] or m.shape[1] < 1:
        raise DeconvolutionError(f"measured must be (N, C) = ({wi.shape[0]}, C >= 1); got {m.shape}")
    if not np.all(np.isfinite(m)):
        raise DeconvolutionError("measured must be finite (1/sr) at every node")
    if sigma is None:
        return wi, wo, m, None
    s = np.asarray(sigma, dtype=np.float64)
    if s.shape != m.shape or not np.all(np.isfinite(s)) or np.any(s < 0.0):
        raise DeconvolutionError(f"sigma must be finite, >= 0 and shaped like measured {m.shape}; got {s.shape}")
    return wi, wo, m, s


def deconvolve(wi: ArrayLike, wo: ArrayLike, measured: ArrayLike, rebuild: Callable[[Array], Any], beam: float,
               aperture: float, *, sigma: ArrayLike | None = None, omega: float = 1.0, max_iter: int = 1,
               tol: float = 1e-3, cubature_rtol: float = 1e-3, cubature_atol: float = 1e-12) -> Deconvolution:
    """Node values whose table, read through the cones, gives back the readings (module docstring).

    Parameters
    ----------
    wi, wo : array_like, (N, 3)
        Each node's pose as sample-frame unit vectors (toward the light, the detector).
    measured : array_like, (N, C)
        The readings m at the nodes (1/sr, cone averages), finite (noise may make a few
        slightly negative; every step's values are >= 0).
    rebuild : callable
        ``rebuild(v)`` with ``v`` (N, C) returns a BRDF (``eval(wi, wo) -> (M, C)``): the
        table that interpolates node values ``v``.
    beam, aperture : float
        Half-angles δb, δd (rad) of the beam and detector cones, in [0, 20°].
    sigma : array_like, (N, C), optional
        One-sigma noise of the readings (1/sr); a step below it (RMS) stops the iteration.
        Entries of 0 use the relative scale of ``tol``.
    omega : float
        Damping ω in (0, 2).
    max_iter : int
        Most steps (0 ... 100).
    tol : float
        Without ``sigma``: stop once a step's RMS is below ``tol`` x the readings' RMS (per
        channel).  In (0, 1].
    cubature_rtol, cubature_atol : float
        Accuracy of the forward cone average (relative; absolute in 1/sr).  1e-3 is ample:
        the correction is itself a small fraction of the values.

    Returns
    -------
    Deconvolution

    Raises
    ------
    DeconvolutionError
        A bad argument (named), or a forward model that returns non-finite values.
    """
    start = time.perf_counter()
    wi, wo, m, s = _arrays(wi, wo, measured, sigma)
    beam, aperture = _number("beam", beam, 0.0, MAX_CONE), _number("aperture", aperture, 0.0, MAX_CONE)
    omega = _number("omega", omega, 0.0, 2.0, lo_open=True, hi_open=True)
    tol = _number("tol", tol, 0.0, 1.0, lo_open=True)
    crtol = _number("cubature_rtol", cubature_rtol, 1e-10, 0.1)
    catol = _number("cubature_atol", cubature_atol, 0.0, 1.0)
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or not 0 <= max_iter <= 100:
        raise DeconvolutionError(f"max_iter must be an integer in [0, 100]; got {max_iter!r}")
    if not callable(rebuild):
        raise DeconvolutionError(f"rebuild must be a callable (node values -> BRDF); got {type(rebuild).__name__}")
    rms = np.sqrt(np.mean(m * m, axis=0))  # (C,)
    scale = np.broadcast_to(np.maximum(tol * rms, 1e-300), m.shape)
    if s is not None:
        scale = np.where(s > 0.0, s, scale)
    v, steps, points, unresolved, residual = m.copy(), [], 0, 0, 0.0
    stopped = "identity" if beam == 0.0 and aperture == 0.0 else "max_iter"
    for _ in range(max_iter if stopped == "max_iter" else 0):
        avg, pts, unres = cone_average(rebuild(v), wi, wo, beam, aperture, crtol, catol)
        if avg.shape != m.shape or not np.all(np.isfinite(avg)):
            raise DeconvolutionError(f"the forward model (rebuild's cone average) gave {avg.shape} values, "
                                     f"{int(np.sum(~np.isfinite(avg)))} not finite; expected finite {m.shape}")
        points, unresolved = points + int(pts.sum()), int(unres.sum())
        r = m - avg
        residual = float(np.linalg.norm(r) / max(np.linalg.norm(m), 1e-300))
        new = np.maximum(v + omega * r, 0.0)
        steps.append(float(np.sqrt(np.mean(((new - v) / scale) ** 2))))
        v = new
        if steps[-1] <= 1.0:
            stopped = "tolerance" if s is None else "noise"
            break
    norm = max(float(np.linalg.norm(m)), 1e-300)
    return Deconvolution(v, len(steps), tuple(steps), float(np.linalg.norm(v - m) / norm),
                         float(np.max(np.abs(v - m), initial=0.0) / max(float(m.max(initial=0.0)), 1e-300)),
                         residual, stopped, points, unresolved, omega, time.perf_counter() - start)


# --------------------------------------------------------------------------- tables
def _refined_problem(table: Any) -> tuple[Array, Array, Array, None, Callable[[Array], Any], Callable]:
    """Nodes, readings and rebuilder of a refined table (its measured nodes)."""
    from tables.refined.checks import MEASURED, PENDING
    from tables.refined.fill import fill_plan, refill

    if np.any(table.status == PENDING) or not table.channels:
        raise DeconvolutionError("table: a refined table with pending nodes (measure them first)")
    ids = np.flatnonzero(table.status == MEASURED)
    poses = table.poses_of(ids)
    wi, wo = spherical_to_cartesian(poses[:, 0], poses[:, 1]), spherical_to_cartesian(poses[:, 2], poses[:, 3])
    plan = fill_plan(table)

    def rebuild(v: Array) -> Any:
        out = copy.copy(table)
        out.values = table.values.copy()
        out.values[ids] = v
        refill(out, plan)
        return out

    def finish(v: Array) -> Any:
        out = rebuild(v)
        out.provenance = dict(table.provenance)
        return out

    return wi, wo, table.values[ids], None, rebuild, finish


def _grid_problem(table: Any) -> tuple[Array, Array, Array, Array | None, Callable[[Array], Any], Callable]:
    """Nodes, readings, noise and rebuilder of a gridded table (its valid nodes above the horizon)."""
    from tables.table import Table

    if table.is_lazy:
        raise DeconvolutionError("table: values read lazily from a file; read it with lazy=False "
                                 "(tables.h5tables.read_table) before deconvolving")
    wi, wo = table.param.directions(table.param.node_coords())
    nodes = table.mask & (wi[..., 2] > 0.0) & (wo[..., 2] > 0.0)
    full = np.asarray(table.values, dtype=np.float64)
    sigma = None if table.uncertainty is None else np.asarray(table.uncertainty, dtype=np.float64)[nodes]

    def rebuild(v: Array) -> Any:
        out = table.with_method(table.method)
        out.values = full.copy()
        out.values[nodes] = v
        return out

    def finish(v: Array) -> Any:
        vals = full.copy()
        vals[nodes] = v
        return Table(table.param, vals, table.mask, method=table.method, wavelengths_nm=table.wavelengths_nm,
                     units=table.units, provenance=table.provenance, uncertainty=table.uncertainty,
                     name=table.name, dtype=table.dtype)

    return wi[nodes], wo[nodes], full[nodes], sigma, rebuild, finish


def deconvolve_table(table: Any, beam: float, aperture: float, **options: Any) -> tuple[Any, Deconvolution]:
    """A copy of ``table`` with its cones divided out (module docstring), and the report.

    Parameters
    ----------
    table : RefinedTable or Table
        Built from cone-averaged readings; a gridded table's ``uncertainty`` (when present)
        is the noise the iteration stops at.
    beam, aperture : float
        The cones' half-angles δb, δd (rad) the readings were taken with.
    **options
        ``omega``, ``max_iter``, ``tol``, ``cubature_rtol``, ``cubature_atol`` of
        :func:`deconvolve`.

    Returns
    -------
    table : same type as ``table``
        The deconvolved table; its ``provenance["deconvolution"]`` says how its values
        were made (:data:`HOW`, the cones, the report), and which nodes are measured and
        filled is unchanged.
    report : Deconvolution

    Raises
    ------
    DeconvolutionError
        Another kind of table, a lazy or unfinished one, or a bad option (named).
    """
    from tables.refined.table import RefinedTable
    from tables.table import Table

    if isinstance(table, RefinedTable):
        wi, wo, m, sigma, rebuild, finish = _refined_problem(table)
    elif isinstance(table, Table):
        wi, wo, m, sigma, rebuild, finish = _grid_problem(table)
    else:
        raise DeconvolutionError(f"table must be a RefinedTable or a gridded Table; got {type(table).__name__}")
    unknown = sorted(set(options) - {"omega", "max_iter", "tol", "cubature_rtol", "cubature_atol"})
    if unknown:
        raise DeconvolutionError(f"{unknown[0]}: unknown option (allowed: omega, max_iter, tol, cubature_rtol, "
                                 "cubature_atol)")
    report = deconvolve(wi, wo, m, rebuild, beam, aperture, sigma=sigma, **options)
    out = finish(report.values)
    out.provenance["deconvolution"] = {"how": HOW, "beam_deg": math.degrees(beam),
                                       "aperture_deg": math.degrees(aperture), "nodes": int(len(m)),
                                       **report.describe()}
    return out, report


__all__ = ["Deconvolution", "deconvolve", "deconvolve_table", "DeconvolutionError", "HOW", "MAX_CONE"]
