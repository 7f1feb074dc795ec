"""Reliability figures for issue 18: kill -9 at seeded moments, and mutated files.

    .venv/bin/python bench/bench_reliability.py [--kills N] [--files N] [--seed S]

Prints, per example campaign, how many kills left a file that opens, how many resumed, how
many finished bit-identical to an uninterrupted run, and which phases the kills hit; then,
for mutated HDF5 files and mutated measured files (MERL, RGL, ASTM), the outcome counts,
untyped errors, hangs (a case bounded at 5 s) and the slowest case.  The serial-link soak is
``bench/bench_reliability_serial.py``.  Figures, not pass/fail.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "tables"))

from gonio.crashtest import EXAMPLES, kill_and_resume, shrunk_example  # noqa: E402
from tables.fuzz import mutants, run_cases  # noqa: E402

MEASURED = ROOT.parent / "shared" / "data" / "measured"


def kills(n: int, seed: int, tmp: pathlib.Path) -> None:
    print(f"kill -9 at {n} seeded moments per campaign, then --resume")
    print(f"{'campaign':20s} {'run s':>6s} {'kills':>6s} {'open':>6s} {'resumed':>8s} {'identical':>10s}  phases")
    for k, (example, output, sizes) in enumerate(EXAMPLES):
        t0 = time.monotonic()
        report = kill_and_resume(shrunk_example(example, sizes, tmp / f"campaign{k}"), output, "measured", n,
                                 seed + k, tmp / f"runs{k}")
        print(f"{example:20s} {report.reference_s:6.1f} {len(report.outcomes):6d} "
              f"{report.count(lambda o: o.opened):6d} {report.count(lambda o: o.resumed):8d} "
              f"{report.count(lambda o: o.identical):10d}  {report.phases()}  ({time.monotonic() - t0:.0f} s)")
        for o in report.outcomes:
            if not o.identical:
                print(f"    moment {o.moment_s:.2f} s ({o.phase}): {o.problem}")


def files(n: int, seed: int, tmp: pathlib.Path) -> None:
    from test_tables_fuzz import _seed_files

    print("\nmutated files (bit flips, truncations, hostile attributes), each case bounded at 5 s")
    groups = {"HDF5 (table, campaign, killed campaign)": _seed_files(tmp / "seeds")}
    measured = sorted(MEASURED.glob("cornell_astm/*.astm")) + sorted(MEASURED.glob("rgl/*.bsdf"))[:2]
    if measured:
        groups["measured (ASTM, RGL)"] = measured
    for k, (name, seeds) in enumerate(groups.items()):
        t0 = time.monotonic()
        report = run_cases(mutants(seeds, n, tmp / f"mutants{k}", seed + k), timeout_s=5.0)
        print(f"{name:40s} {report.cases:6d} cases  {report.outcomes}  untyped {len(report.untyped)}  "
              f"hangs {len(report.hangs)}  slowest {report.slowest_s:.2f} s  ({time.monotonic() - t0:.0f} s)")
        for path, answer in report.untyped[:5]:
            print(f"    {path}: {answer}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=100, help="kills per campaign")
    parser.add_argument("--files", type=int, default=10000, help="mutated files per group")
    parser.add_argument("--seed", type=int, default=2026)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        kills(args.kills, args.seed, pathlib.Path(tmp))
        files(args.files, args.seed, pathlib.Path(tmp))


if __name__ == "__main__":
    main()
