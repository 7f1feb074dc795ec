"""``gonio run CAMPAIGN.toml [--resume]``: run a measurement campaign file.

The file is checked first; a bad file prints every problem with its key path and exits
with status 2 before anything is written.  Ctrl-C pauses after the current reading is
flushed (exit status 130); ``--resume`` continues from the log after a pause, a crash or
``kill -9``, without measuring any logged reading again.
"""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run (or resume) a campaign file", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("campaign", metavar="CAMPAIGN.toml", help="the campaign file")
    p.add_argument("--resume", action="store_true", help="continue the campaign's existing output file")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--check", action="store_true", help="only check the file (exit 0 if valid, 2 if not)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gonio.campaign import run_campaign
    from gonio.campaign.file import load_campaign

    campaign = load_campaign(args.campaign)  # CampaignFileError (a UsageError): exit 2
    if args.check:
        print(f"{args.campaign}: ok ({campaign.spec['plan']['kind']} plan -> {campaign.output})")
        return 0
    summary = run_campaign(campaign, resume=args.resume, progress=not args.no_progress, stream=sys.stderr)
    print(summary.format(), flush=True)
    if not summary.paused:
        print(f"report          gonio report {campaign.output}", flush=True)
    return 130 if summary.paused else 0
