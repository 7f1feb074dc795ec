"""What a report states about a file: the lines of ``gonio info`` and the facts they lack.

The ``gonio info`` lines are taken from :func:`gonio.commands.info.info_lines` itself, so the
page's figures are ``gonio info``'s.  :func:`load` adds what the page needs beyond them: the
table to draw (:func:`gonio.commands.query.pick_table`), the log's wall time and the motion
time of its poses in the order taken (:class:`gonio.schedule.motion.MotionModel`), cells
measured and filled, and the truth (the sample itself, from the campaign spec or ``--truth``).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from gonio.campaign.plan import ERROR_PAIRS

#: The metric the page states: the one ``gonio run`` prints (:func:`gonio.campaign.plan.sample_error`).
METRIC = ("cos_rel_rmse", "cosine-weighted relative RMSE of f_r over θ < 80° (Ngan et al. 2005), "
          f"{ERROR_PAIRS} direction pairs drawn independently of the grid, as gonio run prints it")


@dataclass
class Facts:
    """Everything the page states about one file.

    Attributes
    ----------
    path : str
        The file.
    info : list of str
        The lines ``gonio info`` prints for it.
    rows : list of (str, str)
        Further facts (key, value): wall time, motion time, cells, the error.
    table : object or None
        The table the page draws (a gridded, refined or warped table: a BRDF), None if the
        file holds none (a log only, or a recovered NDF).
    table_name : str
        Its name in the file.
    truth : object or None
        The sample itself (a BRDF), or None when neither the file nor ``--truth`` names it.
    truth_label : str
        Where the truth came from.
    readings : ndarray or None
        The log's measurement rows (campaign files), else None.
    """

    path: str
    info: list[str]
    table: Any
    table_name: str
    rows: list[tuple[str, str]] = field(default_factory=list)
    truth: Any = None
    truth_label: str = "none"
    readings: Any = None


def campaign_spec(path: str) -> dict[str, Any] | None:
    """The campaign spec logged in ``path``, or None for a table file."""
    from tables.h5safe import guarded, open_read
    from tables.store import LOG, CampaignReader

    with open_read(path) as f, guarded(path, LOG):
        if LOG not in f:
            return None
    with CampaignReader(path) as reader:
        return reader.spec


def _log_rows(path: str) -> Any:
    from tables.store import CampaignReader

    with CampaignReader(path) as reader:
        return reader.readings()


def parse_truth(text: str) -> dict[str, Any]:
    """A ``--truth`` sample spec: a JSON object, or a TOML file holding a ``[sample]`` table.

    Raises
    ------
    UsageError
        Neither a JSON object nor a readable TOML file with ``[sample]``.
    """
    import tomllib

    from gonio.errors import UsageError

    if os.path.isfile(text):
        with open(text, "rb") as fh:
            doc = tomllib.load(fh)
        if not isinstance(doc.get("sample"), dict):
            raise UsageError(f"--truth {text}: the file has no [sample] table")
        return doc["sample"]
    try:
        spec = json.loads(text)
    except json.JSONDecodeError as exc:
        raise UsageError(f"--truth {text!r}: neither a file nor a JSON object ({exc})") from None
    if not isinstance(spec, dict):
        raise UsageError(f"--truth {text!r}: must be a JSON object such as '{{\"model\": \"lambertian\"}}'")
    return spec


def _cells(table: Any) -> tuple[str, str]:
    """("cells measured/filled", what the table records of them) for any kind of table."""
    key = "cells measured/filled"
    if hasattr(table, "counts"):  # refined
        c = table.counts()
        return key, f"{c['measured']} measured, {c['filled']} filled of {c['nodes']} nodes"
    if hasattr(table, "filled") and hasattr(table, "valid"):  # warped: valid (measured) and filled are disjoint
        return key, (f"{int(np.sum(table.valid))} measured, {int(np.sum(table.filled))} filled of "
                     f"{np.size(table.valid)} nodes (the rest below the horizon)")
    mask = np.asarray(table.mask)
    valid = int(mask.sum())
    return key, (f"{valid} valid, {mask.size - valid} empty (no reading: blind or not planned) of {mask.size} "
                 "cells; a gridded table does not record which valid cells were filled from a neighbour")


def _motion_s(spec: Mapping[str, Any], readings: Any) -> float:
    """Motion time (s) of the logged poses in the order they were taken, with the stages of
    the campaign's mock instrument (the schedule's own cost model)."""
    from gonio.mockrig import mock_config
    from gonio.schedule.motion import MotionModel

    if not len(readings):
        return 0.0
    config = mock_config(spec.get("instrument", {}).get("mock", {}))
    return MotionModel.from_config(config).path_time(np.asarray(readings["commanded"]))


def load(path: str, truth: str | None = None) -> Facts:
    """The facts of ``path`` (any error from the readers propagates; see :mod:`gonio.report.page`)."""
    from gonio.commands.info import info_lines
    from gonio.commands.query import pick_table
    from gonio.errors import UsageError
    from gonio.samples import sample_from_spec
    from sim.errors import SpecError
    from tables.store import FLAG_CALIBRATION

    info = info_lines(path)
    try:
        table = pick_table(path, None)
    except UsageError:  # a log only (paused, or a retro_ndf plan's recovered NDF): facts, no figures
        table = None
    facts = Facts(path, info, table, str(getattr(table, "name", "") or "(unnamed)") if table is not None else "")
    logged = campaign_spec(path) if path.endswith((".h5", ".hdf5")) else None
    spec = logged if logged is not None else (getattr(table, "provenance", None) or {}).get("campaign")
    if logged is not None:
        rows = _log_rows(path)
        rows = rows[(rows["flags"] & FLAG_CALIBRATION) == 0] if len(rows) else rows
        facts.readings = rows
        wall = float(rows["t_wall"][-1] - rows["t_wall"][0]) if len(rows) else 0.0
        facts.rows += [("plan kind", str(spec.get("plan", {}).get("kind", "?"))),
                       ("wall time", f"{wall:.1f} s from the first logged reading to the last (the campaign's whole "
                                     "wall time, with gridding and the error, is printed by gonio run, not stored)"),
                       ("motion time", f"{_motion_s(logged, rows):.1f} s (the logged poses in order, mock stage model)")]
    if table is None:
        facts.rows.append(("table", "none: the file holds no BRDF table (gonio info lists what it holds)"))
        return facts
    facts.rows.append(_cells(table))
    sample = parse_truth(truth) if truth else (spec or {}).get("sample")
    if sample:
        try:
            facts.truth = sample_from_spec(sample, os.path.dirname(os.path.abspath(path)))
        except SpecError as exc:
            if truth:  # the user's spec: bad usage, not a bad file
                raise UsageError(f"--truth: {exc}") from None
            raise
        facts.truth_label = "--truth " + json.dumps(sample, sort_keys=True) if truth else \
            "the campaign's sample " + json.dumps(sample, sort_keys=True)
        from gonio.campaign.plan import sample_error

        err = sample_error(table, facts.truth, int((logged or {}).get("seed", 0)))
        facts.rows.append(("error vs sample", f"{100 * err:.3f} % ({METRIC[1]})"))
    else:
        facts.rows.append(("error vs sample", "not known: the file names no sample (give --truth SPEC)"))
    return facts
