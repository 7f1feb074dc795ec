"""Shared pieces of the study tests (tests/gonio/test_gonio_study*.py).

Not a test module: imported by those modules (pytest puts this folder on ``sys.path``).
"""

from __future__ import annotations

import csv
import pathlib
from typing import Any

from gonio.study.plots import TIMING_COLUMNS

#: A study of one cheap acquisition (a second or less): gold GGX, the reduced plan at n = 4.
TINY: dict[str, Any] = {"sample": "gold-ggx", "resolutions": [4], "plans": ["reduced"], "integration_s": [0.01],
                        "codecs": [{"codec": "lossless"}], "methods": ["linear"], "queries": 1000}


def tiny_spec(out: pathlib.Path, **over: Any) -> dict[str, Any]:
    """:data:`TINY` writing into ``out``, with the keys ``over`` replaced."""
    return {**TINY, "out": str(out), **over}


def csv_without_timing(path: pathlib.Path) -> list[dict[str, str]]:
    """The rows of a ``study.csv`` as written (strings), without the wall-clock columns."""
    with open(path, newline="") as fh:
        return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in csv.DictReader(fh)]


def is_acquisition_line(line: str) -> bool:
    """A progress line that ends an acquisition (not a note on resuming or on the cluster)."""
    return " readings, " in line or ": skipped (" in line
