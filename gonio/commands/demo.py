"""``gonio demo``: the README's main job (grows into the full pty campaign demo)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="run the end-to-end demo", description=__doc__)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gonio.commands.check import run_model_check

    return run_model_check(verbose=True)
