"""Reliability soak: 100,000 driver commands through the pty mock with every fault on.

Run ``python bench/bench_reliability_serial.py [--commands 100000] [--seed 0]``.  The three
drivers talk to the mock firmware on ptys at memory speed (time scale 0) while every device
corrupts, drops, delays and duplicates lines, refuses with ``RJ AGAIN``, resets, stalls,
hits limits and saturates; replies are held as long as the fault configuration allows
(``delay_s`` and ``duplicate_s`` at their 10 s maximum, so a delayed reply's duplicate
comes 20 s late).  Every value a driver returns is compared with the simulated
instrument's truth (:mod:`drivers.mock.soak`).  Prints, and does not assert:

- commands sent, operations, wall time;
- faults injected, by kind;
- values checked, and wrong values (with the first few described);
- errors by type: typed ``DriverError`` subclasses (a lost command or a device fault,
  reported), and untyped exceptions (a driver bug);
- hangs: operations slower than ``--hang-s``; a watchdog aborts the run, printing the
  figures so far and every thread's stack, when none finishes within ``--abort-s``;
- the drivers' counters (retries, timeouts, stale replies skipped, id waits).

``--id-count`` and ``--quarantine-s`` shrink the message-id space and its quarantine to
make the quarantine work at memory speed (say ``--id-count 2000 --quarantine-s 25``: ids
then come back within seconds, and each must wait out the 20 s a reply may be held).
"""

from __future__ import annotations

import argparse
import faulthandler
import os
import pathlib
import sys
import threading
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from drivers.detector import Detector  # noqa: E402
from drivers.ids import ID_COUNT, ID_QUARANTINE_S, MessageIds  # noqa: E402
from drivers.lamp import Lamp  # noqa: E402
from drivers.mock import serve  # noqa: E402
from drivers.mock.soak import Soak, SoakReport, configure_faults  # noqa: E402
from drivers.motion import MotionController  # noqa: E402

#: Per-device fault probabilities; the hold times at the FaultConfig maximum (10 s each).
FAULTS = dict(
    corrupt=0.01, drop=0.01, delay=0.01, duplicate=0.05, again=0.01,
    reset=0.001, stall=0.01, limit=0.01, saturate=0.01, delay_s=10.0, duplicate_s=10.0,
)
#: Driver settings: a short timeout, so a held reply costs one 50 ms retry.
OPTIONS = dict(timeout=0.05, retries=4)


def watchdog(soak: Soak, abort_s: float) -> None:
    """Abort the process when no operation finished within ``abort_s`` (a hang)."""

    def watch() -> None:
        seen, since = -1, time.monotonic()
        while True:
            time.sleep(1.0)
            done = soak.report.operations
            if done != seen:
                seen, since = done, time.monotonic()
            elif time.monotonic() - since > abort_s:
                print(f"HANG: no operation finished in {abort_s:.0f} s; figures so far:", flush=True)
                print_report(soak.report)
                faulthandler.dump_traceback(all_threads=True)
                os._exit(2)

    threading.Thread(target=watch, name="bench-watchdog", daemon=True).start()


def print_report(report: SoakReport) -> None:
    print("\n".join(report.lines()), flush=True)


def run(args: argparse.Namespace) -> SoakReport:
    with serve(seed=args.seed) as server, MotionController(server.ports["motion"], **OPTIONS) as motion, Detector(
        server.ports["detector"], **OPTIONS
    ) as detector, Lamp(server.ports["lamp"], **OPTIONS) as lamp:
        for device in (motion, detector, lamp):
            device.ids = MessageIds(args.quarantine_s, args.id_count)
        soak = Soak(server, motion, detector, lamp, seed=args.seed, hang_s=args.hang_s)
        soak.prepare()
        configure_faults(server, FAULTS, seed=args.seed + 100)
        watchdog(soak, args.abort_s)
        report = soak.run(args.commands)
        if server.errors:
            print(f"firmware raised {len(server.errors)} times: {server.errors[:3]!r}")
        return report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--commands", type=int, default=100_000, help="driver requests to send")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--hang-s", type=float, default=60.0, help="an operation slower than this is a hang")
    parser.add_argument("--abort-s", type=float, default=300.0, help="abort when no operation ends for this long")
    parser.add_argument("--id-count", type=int, default=ID_COUNT, help="message ids per device")
    parser.add_argument("--quarantine-s", type=float, default=ID_QUARANTINE_S, help="message-id quarantine (s)")
    args = parser.parse_args()
    print(f"faults per device: {FAULTS}")
    print(f"drivers: {OPTIONS}, {args.id_count} message ids, quarantine {args.quarantine_s:g} s")
    print_report(run(args))


if __name__ == "__main__":
    main()
