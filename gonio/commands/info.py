"""``gonio info FILE``: what a campaign or table file holds (log, calibration, tables, size)."""

from __future__ import annotations

import argparse
import os


#: Seconds HDF5 may take on a file's metadata before the file is refused as damaged (a sound
#: file takes milliseconds; see tables.h5probe.probe).
PROBE_S = 10.0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="describe a campaign or table file", description=__doc__)
    p.add_argument("file", metavar="FILE", help="an .h5 campaign/table file or a MERL .binary")
    p.set_defaults(func=run)


def _log_lines(path: str) -> list[str]:
    """Log summary lines; a running campaign is read through a SWMR reader and not disturbed."""
    import numpy as np

    from tables.h5probe import probe
    from tables.h5safe import guarded, open_read
    from tables.store import FLAG_BLIND, FLAG_CALIBRATION, FLAG_RETRIED, FLAG_SATURATED, LOG, CampaignReader

    probe(path, PROBE_S)
    with open_read(path) as f, guarded(path, LOG):
        if LOG not in f:
            return ["log             none (a table file)"]
    with CampaignReader(path) as reader:
        spec, channels, rows = reader.spec, reader.channels, reader.readings()
    cal = (rows["flags"] & FLAG_CALIBRATION) != 0
    count = lambda bit: int(np.count_nonzero(rows["flags"][~cal] & bit))  # noqa: E731
    t = float(rows["t_instrument"][-1]) if len(rows) else 0.0
    plan = spec.get("plan", {})
    return [
        f"campaign        {spec.get('name') or '(unnamed)'}: {plan.get('kind', '?')} plan, seed {spec.get('seed')}",
        *_spec_lines(path, spec),
        f"log             {int(np.count_nonzero(~cal))} readings + {int(np.count_nonzero(cal))} calibration, "
        f"{channels} channel(s)",
        f"flags           blind {count(FLAG_BLIND)}, saturated {count(FLAG_SATURATED)}, retried {count(FLAG_RETRIED)}",
        f"instrument time {t:.1f} s (to the last reading's start)",
    ]


def _spec_lines(path: str, spec: dict) -> list[str]:
    """The sample spec and the EXR preview the campaign wrote (found beside the file)."""
    import json

    sample = spec.get("sample")
    lines = [f"sample          {json.dumps(sample, sort_keys=True) if sample else 'none (real hardware)'}"]
    out = spec.get("output", {})
    exr, file = out.get("exr") or "", out.get("file") or ""
    if exr:
        # both names are relative to the campaign file's folder; the h5 file is found at `path`
        where = exr if os.path.isabs(exr) else os.path.join(os.path.dirname(path),
                                                             os.path.relpath(exr, os.path.dirname(file) or "."))
        lines.append(f"preview         {where} ({'present' if os.path.exists(where) else 'not written yet'})")
    else:
        lines.append("preview         none ([output] exr not set)")
    return lines


def _other_lines(path: str) -> list[str]:
    """One line per refined or warped table (their nodes, measured and filled)."""
    from gonio.commands.query import load_other, other_tables

    lines = []
    for name, kind in other_tables(path).items():
        t = load_other(path, name, kind)
        if kind == "refined":
            c = t.counts()
            lines.append(f"refined {name:7s} {t.layout.name} tree over {t.layout.axes}: {c['nodes']} nodes "
                         f"({c['measured']} measured, {c['filled']} filled), {c['leaves']} leaves, depth "
                         f"{c['depth']}, {t.channels} channel(s), {t.nbytes:,} bytes")
        else:
            p, th, _, sh, sw = t.values.shape
            lines.append(f"warped {name:8s} {th} θi x {p} φi incidences, {sh}x{sw} nodes each: "
                         f"{int(t.valid.sum())} valid, {int(t.filled.sum())} filled, {t.channels} channel(s)")
    return lines


def info_lines(path: str) -> list[str]:
    """The lines ``gonio info`` prints for ``path`` (also the facts of ``gonio report``).

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    """
    import numpy as np

    import tables

    if not os.path.exists(path):
        raise FileNotFoundError(f"no such file: {path}")
    lines = [f"file            {path} ({os.path.getsize(path):,} bytes)"]
    if path.endswith((".h5", ".hdf5")):
        lines += _log_lines(path)
    for name, t in tables.open(path, timeout_s=PROBE_S).items():
        mask = np.asarray(t.mask)
        shape = "x".join(str(n) for n in t.param.shape)
        lines.append(f"table {name:9s} {t.param.kind} {shape}, {t.channels} channel(s), "
                     f"{int(mask.sum())} of {mask.size} cells valid, method {t.method}")
    return lines + _other_lines(path)


def run(args: argparse.Namespace) -> int:
    print("\n".join(info_lines(args.file)))
    return 0
