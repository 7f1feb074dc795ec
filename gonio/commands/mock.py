"""``gonio mock``: serve the mock motion controller, detector and lamp on ptys until Ctrl-C."""

from __future__ import annotations

import argparse
import json

from gonio.errors import UsageError

DEFAULT_SAMPLE = '{"model": "lambertian", "albedo": [0.5]}'


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("mock", help="serve mock instrument firmware on virtual serial ports", description=__doc__)
    p.add_argument("--sample", default=DEFAULT_SAMPLE, help="sample spec as JSON (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="instrument noise seed")
    p.add_argument("--time-scale", type=float, default=1.0, help="instrument s per wall s; 0 = instant (default 1)")
    p.add_argument("--baud", type=int, default=None, help="emulate this line speed (per-byte delays)")
    p.add_argument("--tcp", action="store_true", help="also listen on TCP, one port per device")
    p.add_argument("--host", default="127.0.0.1", help="TCP bind address (default 127.0.0.1)")
    p.add_argument("--chain", action="store_true", help="also serve all devices daisy-chained on one pty")
    p.add_argument(
        "--fault", action="append", default=[], metavar="DEVICE:KEY=P[,KEY=P]",
        help="fault injection, e.g. motion:drop=0.01,corrupt=0.01 (repeatable)",
    )
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.set_defaults(func=run)


def parse_faults(items: list[str]) -> dict[str, dict[str, float]]:
    """``["motion:drop=0.01,seed=3"]`` -> ``{"motion": {"drop": 0.01, "seed": 3}}``."""
    faults: dict[str, dict[str, float]] = {}
    for item in items:
        device, sep, body = item.partition(":")
        if not sep or not body:
            raise UsageError(f"--fault {item!r}: expected DEVICE:KEY=VALUE[,KEY=VALUE]")
        for pair in body.split(","):
            key, sep, value = pair.partition("=")
            try:
                number = int(value) if key == "seed" else float(value)
            except ValueError:
                raise UsageError(f"--fault {item!r}: {pair!r} is not KEY=NUMBER") from None
            faults.setdefault(device, {})[key] = number
    return faults


def run(args: argparse.Namespace) -> int:
    from drivers.errors import DriverError
    from drivers.mock import serve
    from sim.brdf import from_spec

    try:
        sample = from_spec(json.loads(args.sample))
    except json.JSONDecodeError as exc:
        raise UsageError(f"--sample is not JSON: {exc}") from None
    try:
        server = serve(
            sample, seed=args.seed, time_scale=args.time_scale, baudrate=args.baud, faults=parse_faults(args.fault),
            tcp=args.tcp, host=args.host, chain=args.chain,
        )
    except DriverError as exc:
        raise UsageError(str(exc)) from None
    with server:
        for name, url in server.urls.items():
            print(f"{name}: {url}", flush=True)
        print("serving; Ctrl-C to stop", flush=True)
        if args.duration is not None:
            server.wait(args.duration)
        else:
            while not server.wait(0.25):  # wake up regularly so Ctrl-C is seen
                pass
    return 0
