"""``gonio export FILE OUT``: write a stored table as OpenEXR (or MERL ``.binary``).

``--kind preview`` (default): hemispheres f_r(wi, ·) for θi = 0, 30, 60, 80° side by side;
``--kind slices``: one θh x θd layer per φd node of a halfdiff3 table;
``--kind hemisphere --wi-deg θ,φ``: the outgoing hemisphere for one light direction
(default θ = 30°, φ = 0°; a negative θ is the mirror side, θ = |θ| at φ + 180°);
a table's images carry a ``coverage`` channel: 0 where a pixel was filled from the nearest
measured cell (their number is printed), 1 where it was measured around;
an OUT ending in ``.binary`` writes the MERL format (RGB halfdiff3 tables; one not on
MERL's 90 x 90 x 180 grid is resampled onto it, cells with no measured support as MERL's -1);
an OUT ending in ``.bsdf`` writes the warped table of a ``warped`` campaign (``/warped/<name>``)
as an RGL-EPFL tensor file (:func:`tables.formats.rgl_write.write_rgl`), which renderers
that read the RGL format load (Mitsuba 3: ``<bsdf type="measured"><string name="filename"
value="OUT.bsdf"/></bsdf>``).  Three channels are written as ``rgb`` (the RGL files' RGB), one
channel as grey ``rgb``; ``--spectral`` keeps a table with wavelengths spectral.
"""

from __future__ import annotations

import argparse

from gonio.errors import UsageError


#: Light direction of ``--kind hemisphere`` without ``--wi-deg``.
DEFAULT_WI_DEG = "30,0"
#: What OUT may end in.
EXTENSIONS = (".exr", ".binary", ".bsdf")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export a stored table (EXR preview/slices/hemisphere, MERL)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", metavar="FILE", help="an .h5 campaign/table file")
    p.add_argument("out", metavar="OUT", help="output .exr, .binary (MERL) or .bsdf (RGL); no other format")
    p.add_argument("--table", default=None, help="table name (default: the first one)")
    p.add_argument("--kind", choices=("preview", "slices", "hemisphere"), default="preview")
    p.add_argument("--wi-deg", default=None, metavar="θ,φ",
                   help=f"light direction for --kind hemisphere (default {DEFAULT_WI_DEG}: θ = 30°, φ = 0°)")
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
    from gonio.commands.query import normalized_direction, parse_direction, pick_table
    from tables import exr

    from gonio.campaign.summary import preview_note

    check_out(args.out)
    if args.wi_deg is not None and args.kind != "hemisphere":
        raise UsageError(f"--wi-deg: only for --kind hemisphere (got --kind {args.kind})")
    if args.out.endswith(".bsdf"):
        return export_bsdf(args)
    table = pick_table(args.file, args.table)
    if args.size < 4 or args.size > 4096:
        raise UsageError(f"--size {args.size}: must lie in [4, 4096]")
    if args.out.endswith(".binary"):
        return export_merl(args.out, table)
    if args.kind == "slices":
        written, what = exr.export_halfdiff_slices(args.out, table), "θh x θd slices"
    elif args.kind == "hemisphere":
        text = args.wi_deg if args.wi_deg is not None else DEFAULT_WI_DEG
        theta, phi = normalized_direction(text, "--wi-deg")
        written = exr.export_hemisphere(args.out, table, parse_direction(text, "--wi-deg"), args.size)
        what = f"hemisphere for θi = {theta:g}°, φi = {phi:g}°" + (" (the default)" if args.wi_deg is None else "")
    else:
        written, what = exr.export_preview(args.out, table, size=args.size), "preview for θi = 0, 30, 60, 80°"
    print(f"wrote {args.out}: {what}; {preview_note(written)}")
    return 0


def check_out(out: str) -> None:
    """OUT must name a known format in an existing folder (UsageError otherwise)."""
    import os

    if not out.endswith(EXTENSIONS):
        raise UsageError(f"{out}: unknown output format; OUT must end in {', '.join(EXTENSIONS)} "
                         "(no PNG writer: convert the EXR with any HDR tool)")
    folder = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(folder):
        raise UsageError(f"{out}: the folder {folder} does not exist")


def export_merl(out: str, table) -> int:
    """Write ``table`` as MERL ``.binary``, resampled onto MERL's 90 x 90 x 180 grid (saying so)
    when it is another halfdiff3 grid: MERL readers read only that grid."""
    from tables.exr import coverage_table
    from tables.formats.merl import MERL_SHAPE, write_merl
    from tables.param import HalfDiff3, halfdiff3
    from tables.table import Table

    note = ""
    if isinstance(table.param, HalfDiff3) and table.param.shape != MERL_SHAPE and table.channels == 3:
        merl = halfdiff3(*MERL_SHAPE)
        assume = tuple(s for s in ("reciprocal", "isotropic") if getattr(table.param, s))  # the source's folds
        values = Table.from_brdf(table, merl, assume=assume)
        support = Table.from_brdf(coverage_table(table), merl, assume=assume).values[..., 0] > 0.0
        note = (f" (resampled from {'x'.join(map(str, table.param.shape))} onto MERL's 90x90x180 grid; "
                f"{int((~support).sum()):,} cells with no measured support written as -1)")
        table = Table(merl, values.values, support & values.mask, name=table.name)
    write_merl(out, table)
    print(f"wrote {out}{note}")
    return 0
