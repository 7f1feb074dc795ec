"""``gonio tabulate SAMPLE --layout L --resolution DEG --out FILE.h5``: a table of any size.

Evaluates SAMPLE at every node of the layout, one storage chunk per Dask task, and writes
the table into FILE.h5 (``/tables/<name>``, float32 unless ``--dtype float64``, chunked
along the query pattern, compressed).  ``--layout warped`` tabulates the RGL adaptive
parameterization instead (θi every DEG degrees, ``--square`` nodes per side, one task per
incident direction) into ``/warped/<name>``; ``gonio export FILE.h5 OUT.bsdf`` writes it
as an RGL file.  Memory on this process stays a few chunks whatever
the table's size.  Killed, it resumes from FILE.h5.partial when run again with the same
arguments; FILE.h5 appears only when the table is whole.

SAMPLE is a preset (gold-ggx, lambertian, ...), an RGL material name, a .bsdf file, or a
TOML file with a [sample] table (any model of DESIGN.md, Monte Carlo ground truths
included).  Without ``--scheduler`` it runs on an embedded local cluster of ``--workers``
processes (default: the machine's cores); ``--scheduler tcp://host:8786`` uses a cluster
started with ``dask scheduler`` and ``dask worker tcp://host:8786``; ``--serial`` runs in
this process without Dask.  Read the result with ``gonio info`` / ``gonio query`` or
``tables.open`` (lazily: only the chunks a query touches are read).

Exit status: 0 done, 1 failure while running (unreachable scheduler, disk full, ...), 2 bad
arguments (the message names the option).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import tomllib
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    from gonio.tabulate import LAYOUTS

    p = sub.add_parser("tabulate", help="evaluate a sample on a grid into an HDF5 table (Dask, out of core)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sample", metavar="SAMPLE", help="preset, RGL material name, .bsdf file or TOML file with [sample]")
    p.add_argument("--layout", required=True, choices=sorted(LAYOUTS) + ["warped"],
                   help="grid layout (see gonio.tabulate); warped: the RGL adaptive parameterization")
    p.add_argument("--resolution", type=float, default=2.0, metavar="DEG", help="cell size in degrees (default 2)")
    p.add_argument("--square", type=int, default=32, metavar="N",
                   help="warped layout: unit-square nodes per side (default 32)")
    p.add_argument("--out", required=True, metavar="FILE.h5", help="the table file to write")
    p.add_argument("--name", default="tabulated", help="table name in the file (default tabulated)")
    p.add_argument("--dtype", choices=("float32", "float64"), help="storage precision of a grid (default float32)")
    p.add_argument("--filter", help="compression of a grid: none, lzf, gzip1, gzip4, gzip9 (default gzip4)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler address, e.g. tcp://host:8786")
    where.add_argument("--serial", action="store_true", help="evaluate in this process, without Dask")
    p.add_argument("--workers", type=int, metavar="N", help="worker processes of the local cluster")
    p.add_argument("--assume", action="append", default=[], choices=("reciprocal", "isotropic"),
                   help="fold a symmetry the sample does not declare (you accept the fold's error)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def sample_of(text: str) -> dict[str, Any]:
    """The sample spec SAMPLE names, with file paths made absolute (workers resolve them)."""
    from gonio.study.spec import StudyError, sample_spec
    from gonio.tabulate import TabulateError

    if text.endswith(".toml"):
        try:
            with open(text, "rb") as fh:
                data = tomllib.load(fh)
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise TabulateError(f"sample file {text}: {exc}") from None
        spec = dict(data.get("sample", data))
        base = pathlib.Path(text).resolve().parent
        for key in ("table", "merl", "rgl", "astm"):
            if isinstance(spec.get(key), str):
                spec[key] = str((base / spec[key]).resolve())
        return spec
    try:
        return sample_spec(text)
    except StudyError as exc:
        raise TabulateError(str(exc).replace("study.sample:", "SAMPLE:", 1)) from None


def run(args: argparse.Namespace) -> int:
    from gonio.tabulate import TabulateError, tabulate

    if args.layout == "warped" and (args.dtype or args.filter):
        raise TabulateError("--dtype and --filter apply to the grid layouts; a warped table keeps its own format")
    args.dtype, args.filter = args.dtype or "float32", args.filter or "gzip4"

    result = tabulate(sample_of(args.sample), args.layout, args.resolution, args.out, name=args.name,
                      dtype=args.dtype, filter=args.filter, scheduler=args.scheduler, workers=args.workers,
                      serial=args.serial, progress=not args.quiet, assume=tuple(args.assume),
                      square=args.square)
    shape = " x ".join(str(n) for n in result.shape)
    group = "warped" if args.layout == "warped" else "tables"
    print(f"tabulated {shape} into {os.fspath(result.path)}:/{group}/{result.name}: "
          f"{result.computed} of {result.chunks} chunks computed this run, {result.file_bytes / 2**20:.1f} MiB "
          f"on disk, {result.wall_s:.1f} s wall on {result.cluster}")
    return 0
