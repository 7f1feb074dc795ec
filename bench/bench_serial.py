"""Serial benchmark: raw pty echo vs the full driver + mock firmware stack, checksums on.

Run ``python bench/bench_serial.py [--n 5000]``.  Prints, in one run:

- raw pty round trips per second: a bare echo device on a pty, the client writing one
  45-byte line and reading it back (the ceiling for any request/reply protocol here);
- driver + mock round trips per second for a position query (``get pos``) and for a
  detector reading fetch (``FETC?``), LRC checksums on, as a fraction of the raw rate;
- complete detector readings per second (``INIT`` + ``FETC?``, bounded by the simulated
  instrument's cone cubature, not by the link);
- the time each command would occupy a real 115200-baud 8N1 line, and the same measured
  through the mock's baud-rate emulation.

The echo device and the mock run in a child process, as real devices are separate from
the host; the figures with the mock in a thread of this process are printed too.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import pathlib
import select
import sys
import time
from typing import Callable

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from drivers.detector import Detector  # noqa: E402
from drivers.lamp import Lamp  # noqa: E402
from drivers.motion import MotionController  # noqa: E402
from drivers.protocol import Reply, Request, encode_reply, encode_request  # noqa: E402

ECHO_LINE = b"@01 0 07 OK IDLE -- 785398 0 523599 3141593:B3\r\n"
BAUD = 115200


def _serve_in_child(conn, baudrate) -> None:
    """Child process: an echo pty and the mock, until the parent says stop."""
    from sim.brdf import Lambertian

    from drivers.mock import EchoPort, serve

    with EchoPort() as echo, serve(Lambertian(0.5), baudrate=baudrate) as server:
        conn.send({"echo": echo.path, **server.ports})
        conn.recv()


class Devices:
    """Echo port and mock firmware, in a child process (default) or in this one."""

    def __init__(self, in_process: bool = False, baudrate: int | None = None) -> None:
        self._proc = self._server = self._echo = None
        if in_process:
            from sim.brdf import Lambertian

            from drivers.mock import EchoPort, serve

            self._echo, self._server = EchoPort(), serve(Lambertian(0.5), baudrate=baudrate)
            self.ports = {"echo": self._echo.path, **self._server.ports}
            return
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve_in_child, args=(child, baudrate), daemon=True)
        self._proc.start()
        if not self._conn.poll(120):
            raise RuntimeError("the mock process did not start")
        self.ports = self._conn.recv()

    def close(self) -> None:
        if self._proc is not None:
            self._conn.send("stop")
            self._proc.join(10)
        else:
            self._server.close()
            self._echo.close()

    def __enter__(self) -> "Devices":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


#: Each figure is the best of this many bursts (the machine may be shared and noisy).
BURSTS = 7


def warm(fn: Callable[[], object], count: int = 50) -> Callable[[], object]:
    for _ in range(count):
        fn()
    return fn


def rates(fns: dict[str, Callable[[], object]], n: int) -> dict[str, float]:
    """Calls per second of each function, best of :data:`BURSTS` bursts of ``n / BURSTS``.

    The bursts of the different functions alternate, so that a load change on a shared
    machine affects them alike.
    """
    size = max(1, n // BURSTS)
    best = {name: 0.0 for name in fns}
    for _ in range(BURSTS):
        for name, fn in fns.items():
            start = time.perf_counter()
            for _ in range(size):
                fn()
            best[name] = max(best[name], size / (time.perf_counter() - start))
    return best


def echo_functions(port) -> dict[str, Callable[[], object]]:
    """Bare pty round trips: os.write/select/os.read, and pyserial's write/read_until."""
    fd = port.fd

    def raw() -> None:
        os.write(fd, ECHO_LINE)
        got = b""
        while not got.endswith(b"\n"):
            if not select.select([fd], [], [], 1.0)[0]:
                raise TimeoutError("echo lost")
            got += os.read(fd, 4096)

    def via_pyserial() -> None:
        port.write(ECHO_LINE)
        port.read_until(b"\n")

    return {"raw": warm(raw), "pyserial": warm(via_pyserial)}


def measure_all(ports: dict[str, str], n: int, readings: int) -> dict[str, float]:
    """Every rate of one configuration, the bursts of raw echo and driver stack interleaved."""
    import serial

    with serial.serial_for_url(ports["echo"], timeout=1.0) as port, MotionController(
        ports["motion"]
    ) as motion, Detector(ports["detector"]) as detector, Lamp(ports["lamp"]) as lamp:
        motion.home()
        lamp.set_output(True)
        lamp.set_shutter(True)
        detector.set_integration_time(0.01)
        detector.read()
        fns = {**echo_functions(port), "get pos": warm(motion.positions), "FETC?": warm(detector.fetch)}
        figures = rates(fns, n)
        figures["INIT+FETC?"] = rates({"read": warm(detector.read, 3)}, readings)["read"]
    return figures


def wire_bytes(ports: dict[str, str]) -> dict[str, int]:
    """Bytes on the line (request + reply, terminators included) of each benchmarked command."""
    with Detector(ports["detector"]) as detector:
        fetch_reply = detector.call("FETC?")
    pos = Reply(1, 0, 7, True, False, (), ("785398", "0", "523599", "3141593"), True)
    return {
        "get pos": len(encode_request(Request(1, 0, 7, "get", ("pos",), True))) + len(encode_reply(pos)),
        "FETC?": len(encode_request(Request(2, 0, 7, "FETC?", (), True))) + len(encode_reply(fetch_reply)),
        "INIT": len(encode_request(Request(2, 0, 7, "INIT", (), True))) + len(encode_reply(Reply(2, 0, 7, True, True, (), ("12",), True))),
    }


def emulated_times(n: int) -> dict[str, float]:
    """Seconds per command measured through the mock's 115200-baud emulation."""
    with Devices(baudrate=BAUD) as devices, MotionController(devices.ports["motion"]) as motion, Detector(
        devices.ports["detector"]
    ) as detector, Lamp(devices.ports["lamp"]) as lamp:
        motion.home()
        lamp.set_output(True)
        detector.read()
        figures = rates({"get pos": warm(motion.positions), "FETC?": warm(detector.fetch)}, n)
        return {name: 1.0 / value for name, value in figures.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=5000, help="round trips per figure (default 5000)")
    parser.add_argument("--readings", type=int, default=100, help="complete readings timed (default 100)")
    args = parser.parse_args(argv)
    print(f"serial benchmark: {args.n} round trips per figure, LRC checksums on, {os.cpu_count()} CPUs")
    for label, in_process in (("mock in a child process", False), ("mock in this process (thread)", True)):
        with Devices(in_process=in_process) as devices:
            got = measure_all(devices.ports, args.n, args.readings)
            sizes = wire_bytes(devices.ports)
        raw = got["raw"]
        print(f"\n[{label}]")
        print(f"  raw pty echo ({len(ECHO_LINE)}-byte line)    {raw:9.0f} round trips/s  (os.write/select/os.read)")
        print(f"  same echo via pyserial          {got['pyserial']:9.0f} round trips/s  (write/read_until)")
        for name in ("get pos", "FETC?"):
            print(
                f"  driver+mock {name:<10s} {got[name]:17.0f} round trips/s  ({100 * got[name] / raw:4.0f}% of raw, "
                f"{got[name] / got['pyserial']:4.1f}x the pyserial echo)"
            )
        print(f"  complete readings INIT+FETC? {got['INIT+FETC?']:11.1f} readings/s (instrument cubature bound)")
    measured = emulated_times(min(args.n, 200))
    print(f"\n[a real {BAUD}-baud 8N1 line: 10 bits per byte, {1e6 * 10 / BAUD:.1f} us per byte]")
    for name, nbytes in sizes.items():
        line = f"  {name:<8s} {nbytes:4d} bytes on the wire -> {1e3 * nbytes * 10 / BAUD:6.2f} ms per command"
        if name in measured:
            line += f"   (measured through the mock's baud emulation: {1e3 * measured[name]:6.2f} ms)"
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
