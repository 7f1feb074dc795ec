"""``gonio export FILE OUT``: write a stored table as OpenEXR (or MERL ``.binary``).

``--kind preview`` (default): hemispheres f_r(wi, ·) for θi = 0, 30, 60, 80° side by side;
``--kind slices``: one θh x θd layer per φd node of a halfdiff3 table;
``--kind hemisphere --wi-deg θ,φ``: the outgoing hemisphere for one light direction;
an OUT ending in ``.binary`` writes the MERL format (RGB halfdiff3 tables).
"""

from __future__ import annotations

import argparse

from gonio.errors import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export a stored table (EXR preview/slices/hemisphere, MERL)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", metavar="FILE", help="an .h5 campaign/table file")
    p.add_argument("out", metavar="OUT", help="output .exr (or .binary)")
    p.add_argument("--table", default=None, help="table name (default: the first one)")
    p.add_argument("--kind", choices=("preview", "slices", "hemisphere"), default="preview")
    p.add_argument("--wi-deg", default="30,0", metavar="θ,φ", help="light direction for --kind hemisphere")
    p.add_argument("--size", type=int, default=64, help="hemisphere image size in pixels (default 64)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gonio.commands.query import parse_direction, pick_table
    from tables import exr

    table = pick_table(args.file, args.table)
    if args.size < 4 or args.size > 4096:
        raise UsageError(f"--size {args.size}: must lie in [4, 4096]")
    if args.out.endswith(".binary"):
        from tables.formats.merl import write_merl

        write_merl(args.out, table)
    elif args.kind == "slices":
        exr.export_halfdiff_slices(args.out, table)
    elif args.kind == "hemisphere":
        exr.export_hemisphere(args.out, table, parse_direction(args.wi_deg, "--wi-deg"), args.size)
    else:
        exr.export_preview(args.out, table, size=args.size)
    print(f"wrote {args.out}")
    return 0
