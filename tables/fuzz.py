"""Mutation fuzzing of the data layer's file readers: every failure typed, none hangs.

:func:`mutants` derives damaged files from good ones (bit flips, biased toward the first
kilobytes where HDF5 keeps its superblock and root metadata; truncation at any offset;
hostile attribute values written through h5py: wrong types, non-object JSON, JSON nested
thousands deep, huge strings).  :func:`run_cases` reads each file in a worker subprocess
(:func:`read_everything`: the reader a user's command would use, to the last value) and
bounds every case in time: a case that does not answer within ``timeout_s`` is a hang, its
worker is killed and a new one takes the remaining cases.

A case ends ``ok`` (the damage missed anything read), ``typed`` (a
:class:`~tables.errors.TableError`, the documented failure) or ``untyped`` (anything else:
a bug); ``hang`` when it timed out.  Used by ``tests/tables/test_tables_fuzz.py`` and
``bench/bench_reliability.py``.
"""

from __future__ import annotations

import json
import os
import pathlib
import random
import select
import subprocess
import sys
import time
from dataclasses import dataclass, field

#: Hostile values for attributes (name -> value), each written alone into a copy.
HOSTILE_ATTRIBUTES = {
    "provenance_json": ["1e999", "[1, 2]", "null", "[" * 2000 + "]" * 2000, '{"a": ' * 3000 + "1" + "}" * 3000,
                        "x" * (20 << 20), 7, b"\xff\xfe"],
    "spec_json": ["[1]", "{", "[" * 5000 + "]" * 5000, 3.5],
    "channels": ["three", -1, 10 ** 12, 2.5, [1, 2]],
    "format": [b"\xff" * 10, 12, "gonio-campaign" * 1000],
    "parameterization": ["torus7", 5, ""],
    "method": ["cubic-ish", 3],
    "units": [9, "x" * 100000],
    "wavelengths_nm": [[float("nan")] * 3, ["a", "b"], [1.0] * 7],
}


def _flip(data: bytes, rng: random.Random) -> bytes:
    out = bytearray(data)
    for _ in range(rng.choice((1, 1, 2, 3))):
        where = rng.randrange(min(len(out), 4096)) if rng.random() < 0.6 else rng.randrange(len(out))
        out[where] ^= 1 << rng.randrange(8)
    return bytes(out)


def _hostile(seed_file: pathlib.Path, target: pathlib.Path, rng: random.Random) -> bool:
    """Write one hostile attribute value into a copy; False if the seed has no such attribute."""
    import h5py

    target.write_bytes(seed_file.read_bytes())
    try:
        f = h5py.File(target, "a")
    except OSError:  # flagged open by a (killed) writer: HDF5 will not write it
        return False
    with f:
        holders: list = [f]
        f.visititems(lambda _name, obj: holders.append(obj))
        chances = [(obj, key) for obj in holders for key in obj.attrs if key in HOSTILE_ATTRIBUTES]
        if not chances:
            return False
        obj, key = rng.choice(chances)
        del obj.attrs[key]
        obj.attrs[key] = rng.choice(HOSTILE_ATTRIBUTES[key])
    return True


def mutants(seeds: list[pathlib.Path], count: int, folder: pathlib.Path, seed: int) -> list[pathlib.Path]:
    """``count`` damaged copies of the ``seeds`` files in ``folder`` (deterministic in ``seed``)."""
    rng = random.Random(seed)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for k in range(count):
        source = seeds[k % len(seeds)]
        data = source.read_bytes()
        target = folder / f"m{k:05d}{source.suffix}"
        kind = rng.random()
        if kind < 0.55:
            target.write_bytes(_flip(data, rng))
        elif kind < 0.85 or source.suffix not in (".h5", ".hdf5"):
            target.write_bytes(data[:rng.randrange(len(data))])
        elif not _hostile(source, target, rng):
            target.write_bytes(_flip(data, rng))
        out.append(target)
    return out


#: The probe deadline the commands use for files from elsewhere (see :mod:`gonio.commands`).
PROBE_S = 2.0


def read_everything(path: str) -> None:
    """Read a file as the commands do: every table to its last value, every log row."""
    import numpy as np

    import tables
    from tables.store import CampaignReader

    if path.endswith((".h5", ".hdf5")):
        with tables.open(path, timeout_s=PROBE_S) as tf:
            for name in tf:
                t = tf[name]
                np.asarray(t.values).sum()
        _read_groups(path)
        try:
            reader = CampaignReader(path, timeout_s=PROBE_S)
        except tables.TableError as exc:
            if "missing the measurement log" in str(exc):
                return  # a table file
            raise
        with reader:
            reader.readings()
        return
    from tables.formats.astm import read_astm
    from tables.formats.merl import read_merl
    from tables.formats.rgl import read_rgl

    readers = {".binary": read_merl, ".bsdf": read_rgl, ".astm": read_astm}
    readers[os.path.splitext(path)[1].lower()](path)


def _read_groups(path: str) -> None:
    """Every warped table, NDF and refined tree of a file, read as ``gonio info`` reads them,
    and each refined tree evaluated (its kernel walks the tree a file gave it)."""
    import numpy as np

    from tables.h5groups import names
    from tables.h5warped import load_ndf, load_warped
    from tables.refined.store import load_refined

    for root, load in (("warped", load_warped), ("ndf", load_ndf), ("refined", load_refined)):
        for name in names(path, root):
            table = load(path, name)
            if root == "refined":
                rng = np.random.default_rng(0)
                lo, hi = table.layout.lo, table.layout.hi
                table.eval_coords(lo + (hi - lo) * rng.random((64, table.layout.ndim))).sum()


def _worker() -> None:
    """Read paths from stdin, one a line; answer ``ok``, ``typed <Error>`` or ``untyped <Error> <msg>``."""
    import tables
    import tables.formats.astm  # noqa: F401 - imported before the first case is timed
    import tables.formats.merl  # noqa: F401
    import tables.formats.rgl  # noqa: F401
    import tables.store  # noqa: F401

    sys.stdout.write('"ready"\n')
    sys.stdout.flush()
    for line in sys.stdin:
        path = line.rstrip("\n")
        try:
            read_everything(path)
            answer = "ok"
        except tables.TableError as exc:
            answer = f"typed {type(exc).__name__}"
        except BaseException as exc:  # noqa: BLE001 - anything else is the finding
            answer = f"untyped {type(exc).__name__} {str(exc)[:200]!r}"
        sys.stdout.write(json.dumps(answer) + "\n")
        sys.stdout.flush()


@dataclass
class FuzzReport:
    """Counts by outcome, the untyped and hung cases, and the slowest case (s)."""

    cases: int = 0
    outcomes: dict[str, int] = field(default_factory=dict)
    untyped: list[tuple[str, str]] = field(default_factory=list)
    hangs: list[str] = field(default_factory=list)
    slowest_s: float = 0.0


def _start(root: str) -> subprocess.Popen:
    """A worker that has finished its imports (so no case is charged with them)."""
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    worker = subprocess.Popen([sys.executable, "-c", "from tables.fuzz import _worker; _worker()"],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env, bufsize=1)
    if json.loads(worker.stdout.readline() or '""') != "ready":
        raise RuntimeError("the fuzz worker did not start")
    return worker


def run_cases(paths: list[pathlib.Path], timeout_s: float = 5.0) -> FuzzReport:
    """Read every path in a worker subprocess, each case bounded by ``timeout_s``."""
    root = str(pathlib.Path(__file__).resolve().parents[1])
    report, worker = FuzzReport(), _start(root)
    try:
        for path in paths:
            worker.stdin.write(f"{path}\n")
            worker.stdin.flush()
            t0 = time.monotonic()
            ready, _, _ = select.select([worker.stdout], [], [], timeout_s)
            elapsed = time.monotonic() - t0
            report.cases += 1
            if not ready:
                report.hangs.append(str(path))
                kind = "hang"
                worker.kill()
                worker.wait()
                worker = _start(root)
            else:
                answer = json.loads(worker.stdout.readline() or '"untyped worker died"')
                kind = answer.split()[0]
                report.slowest_s = max(report.slowest_s, elapsed)
                if kind == "untyped":
                    report.untyped.append((str(path), answer))
                    if "worker died" in answer:
                        worker = _start(root)
            report.outcomes[kind] = report.outcomes.get(kind, 0) + 1
    finally:
        worker.kill()
        worker.wait()
    return report
