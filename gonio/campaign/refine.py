"""Campaign files of the ``refine`` plan kind: keys, checks, plan, and the end of the campaign.

``[plan]`` keys (schema in :data:`REFINE_KEYS`)::

    kind = "refine"
    layout = "auto"        # "iso3" | "iso3u" | "aniso4"; auto: from the sample's declared
                           # symmetries (resolved when the file is checked; aniso4 without a sample)
    bilateral = false      # with an isotropic sample and layout auto: fold φd to [0°, 180°] (iso3;
                           # an explicit "iso3" folds by mirror symmetry whatever this says)
    base = []              # root cells per axis ([]: 4 per θ axis, 4 per 180° and 8 per 360° of φ)
    max_level = 5          # most halvings of a root cell per axis
    target = 0.02          # estimated cosine-weighted relative RMSE to stop at
    safety = 0.8           # each round aims at safety x target
    budget_readings = 0    # no round starts past this many readings (0: none)
    theta_max_deg = 84.0   # the table's largest θ (just inside the instrument's 85° grazing limit)

The plan is :func:`gonio.plans.refine_plan.refine_plan`; the result, a
:class:`tables.refined.RefinedTable`, goes to ``/refined/<table>`` with its measured and
filled nodes marked.  When the campaign simulates its sample, the summary gives the table's
error against the sample itself at :data:`gonio.campaign.plan.ERROR_PAIRS` direction pairs drawn independently of
the tree (:func:`tables.metrics.sample_pairs`), beside the plan's own estimate of it.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

from gonio.errors import CampaignError
from gonio.plans.refine_plan import RefinedMeasured, refine_plan
from gonio.schema import Field
from tables.refined.layout import LAYOUT_NAMES, RefinedLayout
from tables.refined.checks import size_problem

REFINE_KEYS: dict[str, Field] = {
    "layout": Field(str, default="auto", choices=("auto",) + LAYOUT_NAMES, doc="coordinates of the tree"),
    "bilateral": Field(bool, default=False, doc="fold φd by mirror symmetry (layout auto, isotropic sample)"),
    "base": Field(list, default=[], items=int, lo=1, hi=64, doc="root cells per axis"),
    "max_level": Field(int, default=5, lo=0, hi=12, doc="most halvings per axis"),
    "target": Field(float, default=0.02, lo=1e-6, hi=10.0, doc="estimated relative RMSE to stop at"),
    "safety": Field(float, default=0.8, lo=1e-3, hi=1.0),
    "budget_readings": Field(int, default=0, lo=0, doc="readings after which no round starts (0: none)"),
    "theta_max_deg": Field(float, default=84.0, lo=1.0, hi=90.0, doc="largest θ (below the grazing limit)"),
}


def layout_of(plan: Mapping[str, Any], sample: Any) -> RefinedLayout:
    """The plan's layout: as given, or from what the sample declares (module docstring)."""
    name = plan["layout"]
    if name == "auto":
        iso = bool(getattr(sample, "is_isotropic", False))
        name = ("iso3" if plan["bilateral"] else "iso3u") if iso else "aniso4"
    return RefinedLayout(name, math.radians(plan["theta_max_deg"]))


def plan_problems(plan: Mapping[str, Any], sample: Any, where: str) -> list[str]:
    """What is wrong with a ``refine`` plan before any reading."""
    problems = []
    if plan["layout"] in ("iso3", "iso3u") and sample is not None and not getattr(sample, "is_isotropic", False):
        problems.append(f"{where}.layout: {plan['layout']!r} assumes an isotropic sample, and the sample does not "
                        "declare isotropy; use \"aniso4\" (or \"auto\")")
    if plan["bilateral"] and plan["layout"] in ("iso3u", "aniso4"):
        problems.append(f"{where}.bilateral: only the iso3 layout folds by mirror symmetry; got layout "
                        f"{plan['layout']!r}")
    lay = layout_of(plan, sample)
    if plan["base"] and len(plan["base"]) != lay.ndim:
        problems.append(f"{where}.base: the {lay.name} layout has {lay.ndim} axes {lay.axes}; got {plan['base']}")
    elif plan["base"] and size_problem(lay.ndim, plan["base"], plan["max_level"]):
        problems.append(f"{where}.base, {where}.max_level: {size_problem(lay.ndim, plan['base'], plan['max_level'])}")
    return problems


def build(plan: Mapping[str, Any], **opts: Any) -> Any:
    """The plan generator of a checked ``refine`` ``[plan]`` (a layout still "auto", which
    :func:`gonio.campaign.file.check_campaign` resolves from the sample, means aniso4)."""
    opts.pop("batch_size", None)
    return refine_plan(layout_of(plan, None), plan["base"], target=plan["target"], max_level=plan["max_level"],
                       safety=plan["safety"], budget_readings=plan["budget_readings"], **opts)


def finish_refined(summary: Any, campaign: Any, log: Any, rows: Any, ref: Any, wavelengths: Any,
                   result: Any) -> None:
    """Store the plan's table in the campaign file and fill in ``summary`` (module docstring)."""
    from gonio.campaign.plan import independent_of, reading_error, sample_error

    if not isinstance(result, RefinedMeasured):
        raise CampaignError("the refine plan ended without its table; nothing to store")
    spec, sample, table = campaign.spec, campaign.sample, result.table
    table.name = spec["output"]["table"]
    table.description = spec["name"] or "gonio refine campaign"
    if wavelengths is not None and len(wavelengths) == table.channels:
        table.wavelengths_nm = tuple(float(w) for w in wavelengths)
    prov = {"campaign": spec, "blind": summary.blind, "readings": summary.readings,
            "estimates": result.estimates, "round_readings": result.readings, "stopped": result.stopped}
    table.provenance.update(prov)
    notes = []
    if spec["output"]["deconvolve"]:
        from gonio.campaign.deconvolve import deconvolved
        from gonio.mockrig import mock_config

        table, line = deconvolved(table, mock_config(spec["instrument"].get("mock", {})), sample)
        notes.append(line)
    log.store.write_table(table, table.name)
    counts = table.counts()
    summary.group, summary.table = "refined", table.name
    summary.cells, summary.valid_cells, summary.filled_cells = counts["nodes"], counts["measured"], counts["filled"]
    estimate = result.estimates[-1] if result.estimates else math.nan
    summary.notes = [f"refinement      {table.layout.name} tree: {counts['leaves']} leaves, depth {counts['depth']}, "
                     f"{len(result.estimates)} rounds, stopped at {result.stopped}; estimated error "
                     f"{100 * estimate:.3f} % (target {100 * spec['plan']['target']:g} %)"] + notes
    if sample is not None:
        summary.error = sample_error(table, sample, spec["seed"])
        summary.reading_error = reading_error(rows, sample, ref)
        summary.error_at = independent_of("tree")


__all__ = ["REFINE_KEYS", "layout_of", "plan_problems", "build", "finish_refined"]
