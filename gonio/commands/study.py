"""``gonio study [SPEC.toml] --sample SAMPLE --out DIR [--small | --full] [--serial | --workers N |
--scheduler ADDRESS]``: error against cost.

Sweeps acquisition resolution, plan kind (full, reduced, adaptive, scene), integration time,
codec and interpolation method for one sample and writes ``study.csv``, ``study.md``,
``error_vs_instrument_time.png``, ``error_vs_bytes.png`` (Pareto fronts marked) and ``report.html`` into DIR.

SAMPLE is a preset (gold-ggx, lambertian, alum-bronze, clear-coat or any Lafortune preset name), the
name of an RGL material in shared/data/measured/rgl (e.g. colodur_napoli_4f_rgb), a .bsdf
file, or a TOML file with a [sample] table.  SPEC.toml holds study keys (top level or in a
[study] table; see gonio.study.spec); command-line options override it.  --small (the
default preset) runs in well under 2 minutes; --full is the README study.

Where it runs: each acquisition is one Dask task.  By default on an embedded local cluster
of one worker process per usable core (--workers N: N processes); --scheduler ADDRESS
(tcp://host:8786) runs on the cluster of a scheduler started with `dask scheduler`, whose
workers (`dask worker ADDRESS`) have this package installed; --serial runs in this process,
one acquisition after another.  The points are the same, bit for bit, whichever way it runs
(wall-clock columns aside).  A progress bar over acquisitions shows the ETA on stderr.

Resuming: every finished acquisition is appended to DIR/study.partial.jsonl as it
finishes; run the same command again after an interruption (Ctrl-C, a kill, a lost
cluster) and only the missing acquisitions run.  A folder holding an unfinished study of
another spec is refused.  The log is removed once the artefacts are written.

Exit status: 0 done, 1 failure while running (also: the scheduler cannot be reached),
2 bad spec (the message names the key) or a folder holding another study, 130 interrupted
(resumable).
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
    p.add_argument("--quiet", action="store_true", help="no progress bar or lines")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--serial", action="store_true", help="run in this process, one acquisition after another")
    where.add_argument("--workers", type=_workers, metavar="N",
                       help="worker processes of the embedded local cluster (default: the usable cores)")
    where.add_argument("--scheduler", metavar="ADDRESS", help="run on the Dask cluster of this scheduler "
                       "(tcp://host:8786) instead of an embedded one")
    p.set_defaults(func=run)


def _workers(text: str) -> int:
    """``--workers N``: an integer in 1..MAX_LOCAL_WORKERS (else a usage error, exit status 2)."""
    from gonio.cluster import ClusterError, local_workers

    try:
        return local_workers(int(text))
    except (ValueError, ClusterError) as exc:
        raise argparse.ArgumentTypeError(str(exc) if isinstance(exc, ClusterError) else
                                         f"must be an integer; got {text!r}") from None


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


def where_to_run(args: argparse.Namespace) -> dict[str, Any]:
    """The ``client`` / ``workers`` of :func:`gonio.study.run_study` the options ask for."""
    from gonio.cluster import local_workers

    if args.serial:
        return {}
    if args.scheduler:
        return {"client": args.scheduler}
    return {"workers": local_workers(args.workers)}


def run(args: argparse.Namespace) -> int:
    from gonio.study import run_study
    from gonio.study.plots import summary_lines

    spec = build_spec(args)
    try:
        result = run_study(spec, progress=not args.quiet, **where_to_run(args))
    except KeyboardInterrupt:
        print("gonio study: interrupted; the finished acquisitions are logged in the output folder: run the "
              "same command again to resume", file=sys.stderr)
        return 130
    print(f"study of {result.spec['label']}: {len(result.rows)} points in {result.wall_s:.1f} s wall")
    for line in summary_lines(result.rows):
        print(f"  {line}")
    for name, path in result.files.items():
        print(f"  {name:10s} {pathlib.Path(path)}")
    return 0
