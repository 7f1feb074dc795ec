"""``gonio study [SPEC.toml] --sample SAMPLE --out DIR [--small | --full]``: error against cost.

Sweeps acquisition resolution, plan kind (full, reduced, adaptive, scene), integration time,
codec and interpolation method for one sample and writes ``study.csv``, ``study.md``,
``error_vs_instrument_time.png`` and ``error_vs_bytes.png`` (Pareto fronts marked) into DIR.

SAMPLE is a preset (gold-ggx, lambertian, alum-bronze, clear-coat or any Lafortune preset name), the
name of an RGL material in shared/data/measured/rgl (e.g. colodur_napoli_4f_rgb), a .bsdf
file, or a TOML file with a [sample] table.  SPEC.toml holds study keys (top level or in a
[study] table; see gonio.study.spec); command-line options override it.  --small (the
default preset) runs in well under 2 minutes; --full is the README study.

Exit status: 0 done, 1 failure while running, 2 bad spec (the message names the key).
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import tomllib
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("study", help="error against instrument time and bytes, with Pareto fronts",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", nargs="?", metavar="SPEC.toml", help="a study spec file (optional)")
    p.add_argument("--sample", help="preset, RGL material name, .bsdf file or TOML file with [sample]")
    p.add_argument("--out", help="output folder (default study-out)")
    size = p.add_mutually_exclusive_group()
    size.add_argument("--small", action="store_const", const="small", dest="preset", help="the small preset (CI)")
    size.add_argument("--full", action="store_const", const="full", dest="preset", help="the full preset (README)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run)


def _toml(path: str, what: str) -> dict[str, Any]:
    from gonio.study.spec import StudyError

    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise StudyError(f"{what} {path}: {exc}") from None


def build_spec(args: argparse.Namespace) -> dict[str, Any]:
    """The study spec the command line describes (file, then options)."""
    spec: dict[str, Any] = {}
    if args.spec:
        data = _toml(args.spec, "spec file")
        spec = dict(data.get("study", data))
    if args.sample:
        sample: Any = args.sample
        if sample.endswith(".toml"):
            data = _toml(sample, "sample file")
            sample = data.get("sample", data)
        spec["sample"] = sample
    if args.out:
        spec["out"] = args.out
    if args.preset:
        spec["preset"] = args.preset
    return spec


def run(args: argparse.Namespace) -> int:
    from gonio.study import run_study
    from gonio.study.plots import summary_lines

    progress = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    result = run_study(build_spec(args), progress=progress)
    print(f"study of {result.spec['label']}: {len(result.rows)} points in {result.wall_s:.1f} s wall")
    for line in summary_lines(result.rows):
        print(f"  {line}")
    for name, path in result.files.items():
        print(f"  {name:10s} {pathlib.Path(path)}")
    return 0
