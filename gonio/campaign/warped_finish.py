"""The end of a ``retro_ndf`` or ``warped`` campaign: its result stored, its errors against the sample.

The plan returns what it measured (:class:`~gonio.plans.warped_plan.RetroMeasured`,
:class:`~gonio.plans.warped_plan.WarpedMeasured`; on resume the same, from the replayed
readings).  Here:

* the recovered NDF goes to ``/ndf/<table>`` and, for a warped plan, the
  :class:`~tables.warped.WarpedTable` (blind nodes filled in the warped domain,
  :func:`tables.warped_fill.from_partial_readings`) to ``/warped/<table>``
  (:mod:`tables.h5warped`); ``gonio export FILE OUT.bsdf`` writes it as an RGL file;
* the errors are taken against the sample itself: the warped table's cosine-weighted
  relative RMSE at :data:`gonio.campaign.plan.ERROR_PAIRS` direction pairs drawn independently of any grid
  (:func:`tables.metrics.sample_pairs`); the NDF's relative L2 error against a microfacet
  sample's own D (:func:`tables.retro.ndf_error`), beside the same recovery from the
  sample's exact retro-reflection (what the method's G2 ≈ G1 assumption costs) and the
  model's D sampled at the same nodes (what the grid's resolution costs); and the offset's
  bias, the difference between the NDFs recovered from the sample's own noise-free values
  at the offset and at exact retro-reflection (:func:`tables.retro.offset_bias`).
"""

from __future__ import annotations

import math
from typing import Any


from gonio.campaign.file import Campaign
from gonio.campaign.log import CampaignLog
from gonio.campaign.plan import independent_of, reading_error, sample_error
from gonio.errors import CampaignError
from gonio.plans.warped_plan import RetroMeasured, WarpedMeasured
from sim.brdf.microfacet import Distribution
from tables.retro import RetroNDF, ndf_error, offset_bias, unique_nodes
from tables.warped import model_ndf
from tables.warped_fill import from_partial_readings

#: Direction pairs of the warped table's error against the sample (uniform in solid angle, θ < 80°).


def ndf_report(ndf: RetroNDF, sample: Any, plan: dict) -> tuple[float | None, float | None, list[str]]:
    """(error vs the sample's D or None, offset bias or None, summary lines) of a recovered NDF."""
    shape = ndf.ndf.shape
    keep = unique_nodes(shape)[0]
    lines = [f"NDF (retro)     {shape[1]} θh x {shape[0] - 1 if shape[0] > 2 else 1} φh nodes at a "
             f"{math.degrees(ndf.offset):.2f}° offset: {int(ndf.measured.reshape(-1)[keep].sum())} directions "
             f"measured, {int(ndf.filled.reshape(-1)[keep].sum())} filled; {ndf.iterations} iterations "
             f"(change {ndf.residual:.2g})"]
    if sample is None:
        return None, None, lines
    at_offset, exact, bias = offset_bias(sample, shape, ndf.offset, plan["ndf_tolerance"], plan["ndf_iterations"])
    dist = getattr(sample, "distribution", None)
    err = None
    if isinstance(dist, Distribution):
        err = ndf_error(ndf.ndf, dist)
        lines.append(f"NDF vs sample   {100 * err:.3f} % (rel. L2, cos θh dω) against the sample's own D; "
                     f"noise-free at this offset {100 * ndf_error(at_offset.ndf, dist):.3f} %, at exact retro "
                     f"{100 * ndf_error(exact.ndf, dist):.3f} %, the model's D at these nodes "
                     f"{100 * ndf_error(model_ndf(dist, shape), dist):.3f} %")
    else:
        lines.append("NDF vs sample   the sample is not a microfacet model: it has no NDF of its own to compare")
    lines.append(f"offset bias     {100 * bias:.4f} % (the sample's NDF recovered at {math.degrees(ndf.offset):.2f}° "
                 "against exact retro-reflection, both noise-free)")
    return err, bias, lines


def warped_table(result: WarpedMeasured, **kw: Any) -> Any:
    """The :class:`~tables.warped.WarpedTable` of a warped plan's result, its blind nodes
    filled (:func:`tables.warped_fill.from_partial_readings`; ``kw`` go to the table)."""
    if result.grid is None:
        raise CampaignError("the warped plan ended without its warped pass; nothing to store")
    return from_partial_readings(result.grid, result.f_r, result.measured, **kw)


def finish_warped(summary: Any, campaign: Campaign, log: CampaignLog, rows: Any, ref: Any, wavelengths: Any,
                  result: Any) -> None:
    """Store the plan's result in the campaign file and fill in ``summary`` (module docstring)."""
    spec, sample = campaign.spec, campaign.sample
    name = spec["output"]["table"]
    retro = result.retro if isinstance(result, WarpedMeasured) else result
    if not isinstance(retro, RetroMeasured) or retro.ndf is None:
        raise CampaignError("the plan ended without recovering an NDF; nothing to store")
    prov = {"campaign": spec, "blind": summary.blind, "readings": summary.readings}
    log.store.write_table(retro.ndf, name)
    summary.ndf_error, summary.offset_bias, summary.notes = ndf_report(retro.ndf, sample, spec["plan"])
    if not isinstance(result, WarpedMeasured):
        summary.group, summary.table = "ndf", name
        if summary.ndf_error is not None:
            summary.error, summary.error_at = summary.ndf_error, "(its NDF against the sample's own D, rel. L2)"
            summary.reading_error = reading_error(rows, sample, ref)
        keep = unique_nodes(retro.ndf.ndf.shape)[0]  # distinct directions (the pole and φh = ±180° once)
        summary.cells, summary.valid_cells = int(keep.size), int(retro.ndf.measured.reshape(-1)[keep].sum())
        summary.filled_cells = int(retro.ndf.filled.reshape(-1)[keep].sum())
        return
    channels = result.f_r.shape[-1]
    wl = tuple(float(w) for w in wavelengths) if wavelengths is not None and len(wavelengths) == channels else None
    table = warped_table(result, wavelengths_nm=wl, description=spec["name"] or "gonio warped campaign",
                         provenance=prov)
    log.store.write_table(table, name)
    summary.group, summary.table = "warped", name
    summary.cells, summary.valid_cells = int(result.up.sum()), int(table.valid.sum())
    summary.filled_cells = int(table.filled.sum())
    if sample is not None:
        summary.error = sample_error(table, sample, spec["seed"])
        summary.reading_error = reading_error(rows, sample, ref)
        summary.error_at = independent_of("warp")


__all__ = ["finish_warped", "ndf_report"]
