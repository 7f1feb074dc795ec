"""What a checked campaign measures and how its readings become a table.

:func:`build_plan` turns ``[plan]`` into one of the :mod:`gonio.plans` generators;
:func:`table_param` picks the table's parameterization (aligned with the plan's grid, so
that grid readings fill their cells exactly); :func:`grid_readings` calibrates the logged
readings, adds the images the material's symmetries imply and grids them
(:func:`tables.gridding.grid`); :func:`table_error` is the cosine-weighted relative RMSE
of a table against a ground truth at its valid nodes (:func:`tables.metrics.cosine_weighted_rel_rmse`).
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray

from gonio import plans
from gonio.plans.grids import phi_nodes, theta_nodes
from gonio.poses import TWO_PI, fold_phi
from tables.gridding import grid, samples_from_readings
from tables.metrics import cosine_weighted_rel_rmse
from tables.param import Axis, Spherical4, halfdiff3, halfdiff3u, halfdiff4, spherical4
from tables.store import FLAG_BLIND, FLAG_CALIBRATION
from tables.table import Table

DEG = math.pi / 180.0
#: Kernel width (rad) on a table aligned with the plan's grid: readings fill their own cells
#: (commanded poses hit the nodes; actual ones lie within the stages' errors, ~0.01°), and a
#: cell with no reading of its own (a blind pose) stays masked instead of being smeared over.
ALIGNED_BANDWIDTH = 1e-3
#: Table shape when neither the plan nor ``[output] shape`` fixes one.
DEFAULT_SHAPES = {"halfdiff3": [16, 16, 16], "halfdiff3u": [16, 16, 32], "spherical4": [9, 36, 9, 36],
                  "halfdiff4": [16, 32, 16, 32]}


def symmetry_of(plan: Mapping[str, Any]) -> plans.Symmetry:
    """The material symmetries a plan assumes (and that gridding may use)."""
    kind = plan["kind"]
    if kind == "grid":
        return plans.Symmetry(plan["reciprocal"], plan["isotropic"], plan["bilateral"])
    if kind == "half_diff":
        return plans.Symmetry(bool(plan.get("reciprocal", True)), True, plan["bilateral"])
    if kind == "scene":
        from gonio.scene import parse_scene

        return parse_scene(plan["scene"]).symmetry
    return plans.Symmetry(True, True, False)  # in-plane scans and lines: isotropic materials


def build_plan(plan: Mapping[str, Any], order: Any = None, blind_reason: Any = None) -> plans.core.Plan:
    """The plan generator ``[plan]`` describes (radians inside; ``_deg`` keys converted)."""
    kind = plan["kind"]
    opts: dict[str, Any] = {"order": order, "blind_reason": blind_reason}
    if kind == "adaptive":
        segs = plans.in_plane_segments(np.radians(plan["theta_i_deg"]), plan["theta_max_deg"] * DEG)
        return plans.adaptive_plan(segs, n_initial=plan["n_initial"], threshold=plan["threshold"],
                                   floor=plan["floor"], min_step=plan["min_step_deg"] * DEG,
                                   max_rounds=plan["max_rounds"], **opts)
    opts["batch_size"] = plan["batch_size"]
    if kind == "half_diff":
        return plans.half_diff_plan(plan["n_theta_h"], plan["n_theta_d"], plan["n_phi_d"],
                                    bilateral=plan["bilateral"], reciprocal=bool(plan.get("reciprocal", True)),
                                    **opts)
    if kind == "grid":
        return plans.uniform_grid_plan(plan["n_theta"], plan["n_phi"], symmetry=symmetry_of(plan), **opts)
    if kind == "in_plane":
        return plans.in_plane_plan(np.radians(plan["theta_i_deg"]), np.radians(plan["theta_o_deg"]), **opts)
    if kind == "scene":
        return plans.scene_plan(plan["scene"], shape=plan["shape"] or None, **opts)
    if kind in ("retro_ndf", "warped"):
        from gonio.campaign.warped import build

        return build(plan, **opts)
    if kind == "refine":
        from gonio.campaign.refine import build as build_refine

        return build_refine(plan, **opts)
    raise ValueError(f"unknown plan kind {kind!r}")  # the schema rules this out


#: Plan kinds whose poses depend on the readings: no dry run can count them.
ADAPTIVE_KINDS = ("adaptive", "warped", "refine")


def dry_run(plan: Mapping[str, Any]) -> tuple[int, dict[str, int]] | None:
    """``(measurements, {blind reason: poses})`` of the plan run without an instrument, or
    None for the kinds in :data:`ADAPTIVE_KINDS`."""
    from gonio import messages as msgs

    if plan["kind"] in ADAPTIVE_KINDS:
        return None
    measures, blind = 0, {}
    for msg in build_plan(plan):
        if isinstance(msg, msgs.Measure):
            measures += 1
        elif isinstance(msg, msgs.Blind):
            blind[msg.reason] = blind.get(msg.reason, 0) + 1
    return measures, blind


def _grid_spherical4(n_theta: int, n_phi: int) -> Spherical4:
    """spherical4 whose nodes are the grid plan's poses (θ cell centres, φ = k 2π/n)."""
    t, p = theta_nodes(n_theta), phi_nodes(n_phi)
    return Spherical4([Axis("theta_i", t), Axis("phi_i", p, TWO_PI), Axis("theta_o", t), Axis("phi_o", p, TWO_PI)])


def table_param(plan: Mapping[str, Any], output: Mapping[str, Any]):
    """The table's parameterization: ``[output] param/shape``, else the plan's own grid."""
    kind, param, shape = plan["kind"], output["param"], list(output["shape"])
    if param == "auto" and kind == "half_diff":
        layout = halfdiff3 if plan.get("reciprocal", True) else halfdiff3u
        return layout(plan["n_theta_h"], plan["n_theta_d"], plan["n_phi_d"])
    if param == "auto" and kind == "grid":
        return _grid_spherical4(plan["n_theta"], plan["n_phi"])
    if kind == "scene":  # the plan measures this layout's nodes ([output] param must stay "auto")
        from gonio.scene import parse_scene

        return plans.scene_layout(parse_scene(plan["scene"]), plan["shape"] or None)
    param = "halfdiff3" if param == "auto" else param
    builders = {"halfdiff3": halfdiff3, "halfdiff3u": halfdiff3u, "spherical4": spherical4, "halfdiff4": halfdiff4}
    return builders[param](*(shape or DEFAULT_SHAPES[param]))


def calibration_groups(rows: NDArray) -> list[NDArray]:
    """The calibrations in a log: its ``FLAG_CALIBRATION`` rows split by log batch."""
    cal = rows[(rows["flags"] & FLAG_CALIBRATION) != 0]
    if not len(cal):
        return []
    cuts = np.flatnonzero(np.diff(cal["batch"].astype(np.int64))) + 1
    return np.split(cal, cuts)


def calibrated_rows(rows: NDArray, reference: Any) -> NDArray:
    """Measurement rows (no calibration rows) with values times the latest calibration factor.

    The factor of a calibration (one log batch of ``FLAG_CALIBRATION`` rows measuring a
    standard of f_r ``reference`` per channel) applies to the rows that follow it; rows
    before any calibration keep factor 1.
    """
    from gonio.instrument import calibration_factor

    out = rows[(rows["flags"] & FLAG_CALIBRATION) == 0].copy()
    factor = np.ones(rows["value"].shape[1:])
    pending = [(int(g["seq"][0]), calibration_factor(reference, g["value"], g["uncertainty"])[0])
               for g in calibration_groups(rows)] if reference is not None else []
    for k, row_seq in enumerate(out["seq"]):
        while pending and pending[0][0] < row_seq:
            factor = pending.pop(0)[1]
        out["value"][k] *= factor
        out["uncertainty"][k] *= factor
    return out


def usable(rows: NDArray) -> NDArray:
    """The measurement rows a table can be made of: not calibration, not blind, finite values."""
    keep = ((rows["flags"] & (FLAG_BLIND | FLAG_CALIBRATION)) == 0) & np.all(np.isfinite(rows["value"]), axis=1)
    return rows[keep]


def _images(rows: NDArray, sym: plans.Symmetry, isotropic_steps: int) -> NDArray:
    """Rows plus their images under the symmetries gridding does not apply itself.

    Gridding applies reciprocity (the swap) and, with ``isotropic=True``, ignores φh; on a
    spherical4 table isotropy is made explicit as rotations by multiples of 2π/steps, and
    bilateral symmetry as the mirror φ -> -φ.
    """
    parts = [rows]
    if sym.bilateral:
        m = rows.copy()
        for col in ("commanded", "actual"):
            m[col][:, 1], m[col][:, 3] = fold_phi(-m[col][:, 1]), fold_phi(-m[col][:, 3])
        parts.append(m)
    out = np.concatenate(parts)
    if sym.isotropic and isotropic_steps > 1:
        rot = []
        for k in range(1, isotropic_steps):
            r = out.copy()
            for col in ("commanded", "actual"):
                r[col][:, 1] = fold_phi(r[col][:, 1] + k * TWO_PI / isotropic_steps)
                r[col][:, 3] = fold_phi(r[col][:, 3] + k * TWO_PI / isotropic_steps)
            rot.append(r)
        out = np.concatenate([out] + rot)
    return out


def grid_readings(rows: NDArray, plan: Mapping[str, Any], output: Mapping[str, Any],
                  reference: Any = None, wavelengths_nm: Any = None) -> Table:
    """The campaign's table from its log rows (calibrated against ``reference``, symmetrized, gridded)."""
    param = table_param(plan, output)
    sym = symmetry_of(plan)
    meas = usable(calibrated_rows(rows, reference))
    steps = param.axes[1].size if isinstance(param, Spherical4) and param.axes[1].period else 1
    meas = _images(meas, sym, steps)
    samples = samples_from_readings(meas, pose=output["pose"])
    if wavelengths_nm is not None and len(wavelengths_nm) == samples.channels:
        object.__setattr__(samples, "wavelengths_nm", tuple(float(w) for w in wavelengths_nm))
    aligned = output["param"] == "auto" and plan["kind"] in ("half_diff", "grid", "scene")
    return grid(samples, param, reciprocal=sym.reciprocal, isotropic=sym.isotropic, name=output["table"],
                bandwidth=ALIGNED_BANDWIDTH if aligned else scatter_bandwidth(param))


def scatter_bandwidth(param: Any) -> float:
    """Kernel width (rad) for scattered readings: the finest node spacing, so that only the
    nodes right next to a reading are filled and the rest stay masked (no smearing)."""
    steps = [float(np.min(np.diff(a.to_physical(a.nodes)))) for a in param.axes if a.size > 1]
    return min(steps) if steps else DEG


def reading_error(rows: NDArray, truth: Any, reference: Any = None) -> float:
    """Cosine-weighted relative RMSE of the calibrated readings against ``truth`` at their
    commanded poses (what the instrument measured, before any gridding)."""
    from gonio.poses import directions

    meas = usable(calibrated_rows(rows, reference))
    if not len(meas):
        return math.nan
    wi, wo = directions(meas["commanded"])
    return cosine_weighted_rel_rmse(truth.eval(wi, wo), meas["value"], wi[:, 2])


#: Direction pairs (θ < 80°, drawn apart from any grid) at which a campaign's table is
#: compared with its sample.
ERROR_PAIRS = 1 << 15


def sample_error(table: Any, truth: Any, seed: int) -> float:
    """Cosine-weighted relative RMSE of any table against ``truth.eval`` at
    :data:`ERROR_PAIRS` direction pairs (θ < 80°) drawn independently of its grid, tree or
    warp (:func:`tables.metrics.sample_pairs` at ``seed``): the truth is the sample itself."""
    from tables.metrics import cosine_weighted_rel_rmse, sample_pairs

    wi, wo = sample_pairs(ERROR_PAIRS, seed=seed)
    return cosine_weighted_rel_rmse(truth.eval(wi, wo), table.eval(wi, wo), wi[:, 2])


def independent_of(what: str) -> str:
    """Where :func:`sample_error` was taken, for the summary's line."""
    return f"at {ERROR_PAIRS} direction pairs (θ < 80°) independent of the {what}"


def table_error(table: Table, truth: Any) -> float:
    """Cosine-weighted relative RMSE of the table's valid nodes against ``truth.eval``."""
    wi, wo = table.param.directions(table.param.node_coords())
    mask = np.asarray(table.mask)
    wi, wo = wi[mask], wo[mask]
    if not len(wi):
        return math.nan
    return cosine_weighted_rel_rmse(truth.eval(wi, wo), np.asarray(table.values)[mask], wi[:, 2])


__all__ = [
    "build_plan", "dry_run", "ADAPTIVE_KINDS", "sample_error", "independent_of", "ERROR_PAIRS", "symmetry_of", "table_param", "calibration_groups", "calibrated_rows", "usable", "grid_readings", "table_error",
    "reading_error", "scatter_bandwidth",
]
