"""``gonio export FILE OUT``: write a stored table as OpenEXR (or MERL ``.binary``).

``--kind preview`` (default): hemispheres f_r(wi, ·) for θi = 0, 30, 60, 80° side by side;
``--kind slices``: one θh x θd layer per φd node of a halfdiff3 table;
``--kind hemisphere --wi-deg θ,φ``: the outgoing hemisphere for one light direction;
an OUT ending in ``.binary`` writes the MERL format (RGB halfdiff3 tables);
an OUT ending in ``.bsdf`` writes the warped table of a ``warped`` campaign (``/warped/<name>``)
as an RGL-EPFL tensor file (:func:`tables.formats.rgl_write.write_rgl`), which renderers
that read the RGL format load (Mitsuba 3: ``<bsdf type="measured"><string name="filename"
value="OUT.bsdf"/></bsdf>``).  Three channels are written as ``rgb`` (the RGL files' RGB), one
channel as grey ``rgb``; ``--spectral`` keeps a table with wavelengths spectral.
"""

from __future__ import annotations

import argparse

from gonio.errors import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export a stored table (EXR preview/slices/hemisphere, MERL)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", metavar="FILE", help="an .h5 campaign/table file")
    p.add_argument("out", metavar="OUT", help="output .exr (or .binary, .bsdf)")
    p.add_argument("--table", default=None, help="table name (default: the first one)")
    p.add_argument("--kind", choices=("preview", "slices", "hemisphere"), default="preview")
    p.add_argument("--wi-deg", default="30,0", metavar="θ,φ", help="light direction for --kind hemisphere")
    p.add_argument("--size", type=int, default=64, help="hemisphere image size in pixels (default 64)")
    p.add_argument("--spectral", action="store_true", help=".bsdf: write spectra (the table's wavelengths)")
    p.set_defaults(func=run)


def export_bsdf(args: argparse.Namespace) -> int:
    """``gonio export FILE OUT.bsdf``: the file's warped table as an RGL-EPFL tensor file."""
    import numpy as np

    from tables.formats.rgl_write import write_rgl
    from tables.h5warped import load_warped
    from tables.warped import WarpedTable

    t = load_warped(args.file, args.table)
    spectral = args.spectral and t.wavelengths_nm is not None
    if args.spectral and not spectral:
        raise UsageError(f"--spectral: the warped table of {args.file} has no wavelengths")
    if not spectral:
        if t.channels not in (1, 3):
            raise UsageError(f"{t.channels} channels: write them with --spectral (an RGB file holds 1 or 3)")
        values = np.repeat(t.values, 3, axis=2) if t.channels == 1 else t.values
        t = WarpedTable(t.grid, values, jacobian=t.jacobian, valid=t.valid, filled=t.filled,
                        description=t.description, provenance=t.provenance)
    write_rgl(args.out, t, allow_negative=True)
    print(f"wrote {args.out} ({int(t.valid.sum())} measured nodes, {int(t.filled.sum())} filled)")
    return 0


def run(args: argparse.Namespace) -> int:
    from gonio.commands.query import parse_direction, pick_table
    from tables import exr

    if args.out.endswith(".bsdf"):
        return export_bsdf(args)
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
