"""``gonio demo``: the whole system end to end in under a minute.

Serves the embedded mock instrument on ptys, runs a small isotropic half/difference
campaign (MERL layout, coarse) on a gold GGX microfacet sample (RGB: 700, 546.1, 435.8 nm,
read through the lamp's filter wheel one channel at a time) through the serial drivers,
logs every reading to ``demo.h5``, grids them into a table in the same file, writes an EXR
preview (``demo_preview.exr``: hemispheres for θi = 0, 30, 60, 80°) and prints the summary:
readings, blind poses, instrument time, wall time, bytes and the table's error against the
sample's exact BRDF.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from gonio.errors import UsageError

#: The demo campaign (a campaign-file document; see examples/half_diff.toml).
DEMO = {
    "name": "demo: gold GGX, isotropic half/difference grid",
    "seed": 0,
    "sample": {"model": "microfacet", "distribution": "ggx", "alpha": 0.25,
               "fresnel": {"conductor": {"material": "Au"}}},
    "plan": {"kind": "half_diff", "n_theta_h": 8, "n_theta_d": 8, "n_phi_d": 8, "order": "scheduled"},
    "detector": {"integration_time_s": 0.05, "read": "sequential"},
    "output": {"file": "demo.h5", "exr": "demo_preview.exr"},
}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run the end-to-end demo on the embedded mock", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default=".", help="folder for demo.h5 and demo_preview.exr, made if its parent exists (default: here)")
    p.add_argument("--size", type=int, default=8, help="cells per half/difference axis (default 8)")
    p.add_argument("--seed", type=int, default=0, help="instrument noise seed")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def demo_campaign(out: str | pathlib.Path, size: int = 8, seed: int = 0):
    """The demo as a checked :class:`~gonio.campaign.file.Campaign` writing into ``out``."""
    from gonio.campaign.file import check_campaign

    doc = {**DEMO, "seed": seed, "plan": {**DEMO["plan"], "n_theta_h": size, "n_theta_d": size, "n_phi_d": size}}
    return check_campaign(doc, pathlib.Path(out) / "demo.toml")


def run(args: argparse.Namespace) -> int:
    from gonio.campaign import run_campaign

    if not 2 <= args.size <= 30:
        raise UsageError(f"--size {args.size}: must lie in [2, 30]")
    out = pathlib.Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    if not out.parent.is_dir():
        raise UsageError(f"--out {out}: its parent folder {out.parent} does not exist")
    out.mkdir(exist_ok=True)  # a new folder in an existing one, as a user naming it expects
    campaign = demo_campaign(out, args.size, args.seed)
    campaign.output.unlink(missing_ok=True)  # the demo always starts afresh
    print(f"gonio demo: serving the mock instrument on ptys; measuring {DEMO['sample']['model']} "
          f"(GGX, gold) into {campaign.output}", flush=True)
    summary = run_campaign(campaign, progress=not args.no_progress, stream=sys.stderr)
    print(summary.format())  # its "preview" line names the EXR
    print(f"report          gonio report {campaign.output} --out {out / 'demo_report.html'}")
    return 0
