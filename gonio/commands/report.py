"""``gonio report FILE.h5 [--out report.html] [--truth SPEC]``: one self-contained HTML page.

Campaign facts (the lines of ``gonio info`` plus wall and motion time, cells and the error
against the sample), lobes in the plane of incidence, θh x θd slices and hemispheres,
sphere renders against the truth.  Every image is embedded; the page needs no server and no
network.  FILE may also be a ``gonio study`` folder (its Pareto plots).  The truth is the
file's own sample, or ``--truth`` (a JSON sample spec, or a TOML file with ``[sample]``).
"""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="write an HTML page of a campaign, table or study", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", metavar="FILE", help="an .h5 campaign/table file, or a gonio study folder")
    p.add_argument("--out", default=None, help="the HTML file (default: FILE's stem + _report.html)")
    p.add_argument("--truth", default=None, metavar="SPEC",
                   help="the sample, as a JSON spec ('{\"rgl\": \"x.bsdf\"}') or a TOML file with [sample]")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gonio.report import write_report

    print(f"gonio report: wrote {write_report(args.file, args.out, args.truth)}")
    return 0
