"""The summary a campaign prints, and the end-of-campaign steps that fill it in.

:func:`fill_counts` reads the counts and the instrument time off the log rows;
:func:`finish` grids the readings into the campaign's table (:mod:`gonio.campaign.plan`),
writes it to the campaign file with an optional EXR preview, and records the table's error
against the simulated sample.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gonio.campaign.file import Campaign
from gonio.campaign.log import CampaignLog
from gonio.campaign.plan import grid_readings, independent_of, reading_error, sample_error, table_error, usable
from gonio.errors import NothingMeasuredError
from tables.store import FLAG_CALIBRATION, FLAG_RETRIED


@dataclass
class Summary:
    """What a campaign did and what it cost."""

    name: str
    file: str
    readings: int = 0
    replayed: int = 0
    blind: dict[str, int] = field(default_factory=dict)
    instrument_time_s: float = 0.0
    wall_time_s: float = 0.0
    bytes: int = 0
    table: str = ""
    valid_cells: int = 0
    cells: int = 0
    error: float | None = None
    reading_error: float | None = None
    recoveries: dict[str, int] = field(default_factory=dict)
    paused: bool = False
    filled_cells: int = 0
    group: str = "tables"  #: where the table is: /tables (grids), /warped, /ndf or /refined
    error_at: str = ""  #: where the table's error was taken (plan.independent_of)
    notes: list[str] = field(default_factory=list)  #: plan-specific lines (e.g. the NDF's error)
    campaign_file: str = ""  #: the campaign file (named in the resume hint)
    preview: str = ""  #: the EXR preview written, with how many of its pixels were filled
    ndf_error: float | None = None  #: a recovered NDF's error against the sample's own D
    offset_bias: float | None = None  #: what the retro pass's offset changes in the sample's NDF

    def format(self) -> str:
        """The summary as printed by ``gonio run``."""
        blind = sum(self.blind.values())
        reasons = ", ".join(f"{k} {v}" for k, v in sorted(self.blind.items())) or "none"
        lines = [
            f"campaign        {self.name or '(unnamed)'} -> {self.file}",
            f"readings        {self.readings} ({self.replayed} replayed from the log)",
            f"blind skipped   {blind} ({reasons})",
            f"instrument time {self.instrument_time_s:.1f} s ({self.instrument_time_s / 3600:.2f} h)",
            f"wall time       {self.wall_time_s:.1f} s",
            f"file size       {self.bytes:,} bytes",
        ]
        if self.recoveries:
            lines.append("recoveries      " + ", ".join(f"{k} {v}" for k, v in sorted(self.recoveries.items())))
        if self.paused:
            lines.append(f"PAUSED          resume with: gonio run {self.campaign_file or 'CAMPAIGN.toml'} --resume")
        else:
            filled = f", {self.filled_cells} filled from neighbours" if self.filled_cells else ""
            lines.append(f"table           /{self.group}/{self.table}: {self.valid_cells} of {self.cells} cells "
                         f"valid{filled}")
            if self.error is not None:
                lines.append(f"error vs truth  table {100 * self.error:.3f} % {self.error_at}, readings "
                             f"{100 * self.reading_error:.3f} % at their poses (cosine-weighted relative RMSE)")
            lines += self.notes
            if self.preview:
                lines.append(f"preview         {self.preview}")
        return "\n".join(lines)



def fill_counts(summary: Summary, rows: Any, log: CampaignLog, integration: float) -> None:
    """Readings, replays, instrument time and retries of the log rows into ``summary``."""
    meas = rows[(rows["flags"] & FLAG_CALIBRATION) == 0] if len(rows) else rows
    summary.readings = int(len(meas))
    summary.replayed = int(len(log.measures))
    summary.instrument_time_s = float(rows["t_instrument"][-1]) + integration if len(rows) else 0.0
    retried = int(np.count_nonzero(rows["flags"] & FLAG_RETRIED)) if len(rows) else 0
    if retried:
        summary.recoveries["retried readings"] = retried


def finish(summary: Summary, campaign: Campaign, log: CampaignLog, rows: Any, ref: Any, wavelengths: Any,
           result: Any = None) -> None:
    """Grid the readings into the campaign's table, write it (and the EXR preview), and
    record cells and the error against the simulated sample in ``summary``.

    ``retro_ndf``, ``warped`` and ``refine`` plans build their result from the plan's return
    value (:mod:`gonio.campaign.warped_finish`, :mod:`gonio.campaign.refine`) instead of
    gridding."""
    if log.store is None or not len(usable(rows)):
        raise NothingMeasuredError(f"the campaign took no usable reading ({summary.readings} logged, blind: "
                                   f"{', '.join(f'{k} {v}' for k, v in sorted(summary.blind.items())) or 'none'}); "
                                   "nothing to grid")
    spec = campaign.spec
    if spec["plan"]["kind"] in ("retro_ndf", "warped"):
        from gonio.campaign.warped_finish import finish_warped

        finish_warped(summary, campaign, log, rows, ref, wavelengths, result)
        return
    if spec["plan"]["kind"] == "refine":
        from gonio.campaign.refine import finish_refined

        finish_refined(summary, campaign, log, rows, ref, wavelengths, result)
        return
    table = grid_readings(rows, spec["plan"], spec["output"], ref, wavelengths)
    table.provenance.update({"campaign": spec, "blind": summary.blind, "readings": summary.readings})
    if spec["output"]["deconvolve"]:
        from gonio.campaign.deconvolve import deconvolved
        from gonio.mockrig import mock_config

        table, line = deconvolved(table, mock_config(spec["instrument"].get("mock", {})), campaign.sample)
        summary.notes.append(line)
    log.store.write_table(table, spec["output"]["table"])
    summary.table, summary.cells = table.name, int(np.size(table.mask))
    summary.valid_cells = int(np.count_nonzero(table.mask))
    if campaign.sample is not None:
        summary.error = sample_error(table, campaign.sample, spec["seed"])
        summary.error_at = independent_of("grid")
        summary.reading_error = reading_error(rows, campaign.sample, ref)
        summary.notes.append(f"at the nodes    table {100 * table_error(table, campaign.sample):.3f} % at its valid "
                             f"nodes (the sample at the grid's own nodes: what gridding kept, not what queries get)")
    exr = spec["output"]["exr"]
    if exr:
        from tables.exr import export_preview

        path = exr if os.path.isabs(exr) else os.path.join(campaign.base_dir, exr)
        summary.preview = f"{path} ({preview_note(export_preview(path, table))})"
    if spec["plan"]["kind"] == "scene" and campaign.sample is not None:
        from gonio.campaign.scene_report import scene_lines, write_scene_render

        scene, render = spec["plan"]["scene"], spec["output"]["scene_exr"]
        summary.notes += scene_lines(table, campaign.sample, scene)
        if render:
            path = render if os.path.isabs(render) else os.path.join(campaign.base_dir, render)
            summary.notes.append(f"scene render    {write_scene_render(path, table, campaign.sample, scene)}")


def preview_note(written: Any) -> str:
    """How many pixels of an exported image show no measured cell (a :class:`tables.exr.Exported`)."""
    if not written.filled:
        return "every pixel from measured cells"
    return (f"{written.filled} of {written.pixels} pixels filled from the nearest measured cell; "
            "its 'coverage' channel marks them 0")
