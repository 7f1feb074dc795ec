"""The ``gonio`` command line.

Each subcommand lives in its own module under :mod:`gonio.commands` exposing
``register(subparsers)`` (adds its parser, with ``func`` set to a callable taking the parsed
arguments and returning an exit status).  Exit status: 0 success, 1 failure, 2 bad usage.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

from gonio.errors import GonioError, UsageError

#: Subcommand modules, in the order ``gonio --help`` lists them.
COMMAND_MODULES = ("demo", "run", "info", "query", "export", "report", "check", "study", "tabulate", "mock")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gonio",
        description="Simulated four-axis gonio-reflectometer: measure, store and query BRDFs.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"gonio.commands.{name}").register(sub)
    return parser


#: Options whose value may start with a minus sign (``--wi-deg -30,0``), which argparse
#: would otherwise take for an option of its own.
SIGNED_OPTIONS = ("--wi-deg", "--wo-deg")


def join_signed_values(argv: Sequence[str]) -> list[str]:
    """``["--wi-deg", "-30,0"]`` -> ``["--wi-deg=-30,0"]`` for the :data:`SIGNED_OPTIONS`."""
    out: list[str] = []
    k = 0
    while k < len(argv):
        token = argv[k]
        if token in SIGNED_OPTIONS and k + 1 < len(argv) and argv[k + 1][:2].lstrip("-")[:1].isdigit() \
                and argv[k + 1].startswith("-"):
            out.append(f"{token}={argv[k + 1]}")
            k += 2
            continue
        out.append(token)
        k += 1
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(join_signed_values(sys.argv[1:] if argv is None else list(argv)))
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args))
    except UsageError as exc:
        print(f"gonio {args.command}: {exc}", file=sys.stderr)
        return 2
    except (GonioError, ValueError, OSError) as exc:
        print(f"gonio {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"gonio {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
