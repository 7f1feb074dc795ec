"""Serving mock firmware on pty pairs (and optionally TCP), one event-loop thread.

Each device gets a pseudo-terminal pair in raw mode; clients open the slave path (printed by
``gonio mock``) exactly as they would open ``/dev/ttyUSB0``.  The server keeps the slave end
open too, so a client may close and reopen the port.  One thread multiplexes every device
with :mod:`selectors`, so the firmware and the shared simulated instrument are only ever
touched from that thread (or under :attr:`MockServer.lock`).

Timing: with ``baudrate`` set, a received line is handled only after the time its bytes
take on the wire, and a reply leaves one byte every ``10 / baudrate`` seconds (8N1), so a
client sees a reply trickle in as on a real link.  Delayed replies (fault injection) are
sent late by the same timer queue.
"""

from __future__ import annotations

import heapq
import itertools
import os
import selectors
import socket
import threading
import time
import tty
from dataclasses import dataclass, field
from typing import Iterable

from drivers.errors import DriverError
from drivers.mock.firmware import Firmware
from drivers.protocol import MAX_LINE

#: Output bytes kept for a client that does not read, per connection.
MAX_BACKLOG = 1 << 16
#: Longest the loop sleeps without looking at its timers.
MAX_SLEEP_S = 0.5


@dataclass(eq=False)
class Endpoint:
    """One byte stream to a firmware: a pty master or an accepted TCP socket."""

    fd: int
    firmwares: tuple[Firmware, ...]
    sock: socket.socket | None = None
    rx: bytearray = field(default_factory=bytearray)
    tx: bytearray = field(default_factory=bytearray)
    discarding: bool = False
    wire_free_at: float = 0.0
    closed: bool = False
    writing: bool = False

    def feed(self, data: bytes) -> list[bytes]:
        """Append received bytes; return complete lines (``b""`` marks an over-long line)."""
        self.rx += data
        lines = []
        while True:
            end = self.rx.find(b"\n")
            if end < 0:
                if len(self.rx) > MAX_LINE:
                    self.rx.clear()
                    self.discarding = True
                return lines
            line = bytes(self.rx[: end + 1])
            del self.rx[: end + 1]
            if self.discarding or len(line) > MAX_LINE:
                self.discarding = False
                lines.append(b"")
            else:
                lines.append(line)


class MockServer:
    """Serves firmwares on ptys (and TCP) from one background thread.

    Parameters
    ----------
    firmwares : iterable of Firmware
        The devices, all bound to one instrument; names must be unique.
    baudrate : int, optional
        Emulated line speed; None sends at memory speed.
    tcp : bool
        Also listen on TCP, one port per device.
    host : str
        TCP bind address; 127.0.0.1 unless told otherwise.
    tcp_ports : dict, optional
        Fixed TCP port per device name (default: ephemeral).
    chain : bool
        Also serve every device daisy-chained on one more pty, ``ports["chain"]``
        (requests reach all devices; the addressed one answers).
    """

    def __init__(
        self,
        firmwares: Iterable[Firmware],
        baudrate: int | None = None,
        tcp: bool = False,
        host: str = "127.0.0.1",
        tcp_ports: dict[str, int] | None = None,
        chain: bool = False,
    ) -> None:
        self.firmware = {fw.name: fw for fw in firmwares}
        #: The simulated instrument behind the firmwares (set by :func:`drivers.mock.serve`).
        self.instrument: object = None
        if baudrate is not None and (not isinstance(baudrate, int) or baudrate <= 0):
            raise DriverError(f"baudrate {baudrate!r} must be a positive integer or None")
        self.byte_time = 10.0 / baudrate if baudrate else 0.0
        self.lock = threading.RLock()
        #: Unexpected exceptions raised by firmware handlers (the line got no reply).
        self.errors: list[BaseException] = []
        self.ports: dict[str, str] = {}
        self.tcp_addresses: dict[str, tuple[str, int]] = {}
        self._selector = selectors.DefaultSelector()
        self._timers: list[tuple[float, int, Endpoint, str, bytes]] = []
        self._seq = itertools.count()
        self._fds: list[int] = []
        self._endpoints: list[Endpoint] = []
        self._listeners: list[socket.socket] = []
        self._wake_r, self._wake_w = os.pipe()
        self._selector.register(self._wake_r, selectors.EVENT_READ, None)
        self._closed = threading.Event()
        try:
            for fw in self.firmware.values():
                self._open_pty(fw.name, (fw,))
                if tcp:
                    self._listen(fw, host, (tcp_ports or {}).get(fw.name, 0))
            if chain:
                self._open_pty("chain", tuple(self.firmware.values()))
        except OSError:
            self._release()
            raise
        self._thread = threading.Thread(target=self._run, name="gonio-mock", daemon=True)
        self._thread.start()

    # -- setup -----------------------------------------------------------------------------
    def _open_pty(self, name: str, firmwares: tuple[Firmware, ...]) -> None:
        master, slave = os.openpty()
        self._fds += [master, slave]
        tty.setraw(slave)
        os.set_blocking(master, False)
        self.ports[name] = os.ttyname(slave)
        self._add_endpoint(Endpoint(master, firmwares))

    def _listen(self, fw: Firmware, host: str, port: int) -> None:
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listeners.append(listener)
        listener.bind((host, port))
        listener.listen(4)
        listener.setblocking(False)
        self.tcp_addresses[fw.name] = listener.getsockname()[:2]
        self._selector.register(listener, selectors.EVENT_READ, fw)

    def _add_endpoint(self, ep: Endpoint) -> None:
        self._endpoints.append(ep)
        self._selector.register(ep.fd, selectors.EVENT_READ, ep)

    @property
    def urls(self) -> dict[str, str]:
        """pyserial URLs of every device: pty paths, and ``socket://`` when listening."""
        urls = dict(self.ports)
        for name, (host, port) in self.tcp_addresses.items():
            urls[f"{name}-tcp"] = f"socket://{host}:{port}"
        return urls

    # -- lifecycle -------------------------------------------------------------------------
    def close(self) -> None:
        """Stop the thread and close every port; safe to call twice."""
        if self._closed.is_set():
            return
        self._closed.set()
        os.write(self._wake_w, b"x")
        self._thread.join(timeout=5.0)
        self._release()

    def _release(self) -> None:
        for ep in self._endpoints:
            if ep.sock is not None:
                ep.sock.close()
        for listener in self._listeners:
            listener.close()
        for fd in self._fds + [self._wake_r, self._wake_w]:
            try:
                os.close(fd)
            except OSError:
                pass
        self._fds.clear()
        self._selector.close()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until :meth:`close` (or ``timeout``); True when closed."""
        return self._closed.wait(timeout)

    def __enter__(self) -> "MockServer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the loop --------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._closed.is_set():
            sleep = MAX_SLEEP_S
            if self._timers:
                sleep = min(sleep, max(0.0, self._timers[0][0] - time.monotonic()))
            events = self._selector.select(sleep)
            with self.lock:
                for key, mask in events:
                    self._on_event(key, mask)
                self._run_timers()

    def _on_event(self, key: selectors.SelectorKey, mask: int) -> None:
        data = key.data
        if isinstance(data, Endpoint):
            if mask & selectors.EVENT_WRITE:
                self._flush(data)
            if mask & selectors.EVENT_READ:
                self._receive(data)
        elif data is None:
            os.read(self._wake_r, 64)
        else:
            self._accept(key.fileobj, data)

    def _accept(self, listener: socket.socket, fw: Firmware) -> None:
        try:
            conn, _ = listener.accept()
        except OSError:
            return
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._add_endpoint(Endpoint(conn.fileno(), (fw,), sock=conn))

    def _receive(self, ep: Endpoint) -> None:
        try:
            data = os.read(ep.fd, 4096)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            self._drop(ep)
            return
        now = time.monotonic()
        for line in ep.feed(data):
            if self.byte_time:
                self._schedule(now + len(line) * self.byte_time, ep, "line", line)
            else:
                self._handle_line(ep, line, now)

    def _drop(self, ep: Endpoint) -> None:
        """A TCP peer went away (a pty master never reads EOF: we hold the slave)."""
        if ep.sock is None or ep.closed:
            return
        ep.closed = True
        self._selector.unregister(ep.fd)
        self._endpoints.remove(ep)
        ep.sock.close()

    def _schedule(self, due: float, ep: Endpoint, kind: str, payload: bytes) -> None:
        heapq.heappush(self._timers, (due, next(self._seq), ep, kind, payload))

    def _run_timers(self) -> None:
        if not self._timers:
            return
        now = time.monotonic()
        while self._timers and self._timers[0][0] <= now:
            _, _, ep, kind, payload = heapq.heappop(self._timers)
            if ep.closed:
                continue
            if kind == "line":
                self._handle_line(ep, payload, now)
            else:
                self._send(ep, payload)

    def _handle_line(self, ep: Endpoint, line: bytes, now: float) -> None:
        for fw in ep.firmwares:
            try:
                reply = fw.too_long() if line == b"" else fw.handle(line)
            except Exception as exc:  # a firmware bug must not kill the loop; tests check
                self.errors.append(exc)
                continue
            if reply is None:
                continue
            for delay, data in fw.faults.outgoing(reply):
                self._emit(ep, data, now + delay, delay)

    def _emit(self, ep: Endpoint, data: bytes, start: float, delay: float) -> None:
        if not self.byte_time:
            if delay <= 0.0:
                self._send(ep, data)
            else:
                self._schedule(start, ep, "send", data)
            return
        start = max(start, ep.wire_free_at)
        for k in range(len(data)):
            self._schedule(start + (k + 1) * self.byte_time, ep, "send", data[k : k + 1])
        ep.wire_free_at = start + len(data) * self.byte_time

    def _send(self, ep: Endpoint, data: bytes) -> None:
        if len(ep.tx) + len(data) > MAX_BACKLOG:
            return
        ep.tx += data
        self._flush(ep)

    def _flush(self, ep: Endpoint) -> None:
        try:
            sent = os.write(ep.fd, ep.tx) if ep.tx else 0
        except BlockingIOError:
            sent = 0
        except OSError:
            self._drop(ep)
            return
        del ep.tx[:sent]
        if bool(ep.tx) != ep.writing:  # wait for the port to drain, or stop waiting
            ep.writing = bool(ep.tx)
            events = selectors.EVENT_READ | (selectors.EVENT_WRITE if ep.writing else 0)
            self._selector.modify(ep.fd, events, ep)
