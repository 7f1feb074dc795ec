"""Line transport over any pyserial URL, with whole-call deadlines, resync and reconnect.

The port is opened with :func:`serial.serial_for_url`, so a real port (``/dev/ttyUSB0``), a
pty (``/dev/pts/7``), ``loop://`` and ``socket://127.0.0.1:PORT`` all work.  pyserial's
``timeout`` bounds the wait for *each* byte; :meth:`Transport.read_line` instead bounds the
whole call, so a reply that trickles in one byte at a time cannot hold the caller.  Bytes
that do not end in a newline within :data:`~drivers.protocol.MAX_LINE` are dropped up to the
next newline (resync after garbage), and a port that fails is reopened a bounded number of
times before :class:`~drivers.errors.ConnectionLostError`.
"""

from __future__ import annotations

import os
import select
import time
from typing import Any

import serial

from drivers.errors import ConnectionLostError, DriverError, DriverTimeoutError
from drivers.protocol import MAX_LINE

#: Longest single blocking wait inside pyserial when the port has no file descriptor.
POLL_S = 0.01
#: Longest a write may wait for the port to accept bytes.
WRITE_TIMEOUT_S = 2.0


class Transport:
    """A line-oriented serial connection.

    Parameters
    ----------
    url : str
        Anything :func:`serial.serial_for_url` accepts.
    baudrate : int
        Line speed (ignored by ptys, ``loop://`` and ``socket://``).
    reconnects : int
        How many times a failed port is reopened before giving up.
    **options
        Passed to :func:`serial.serial_for_url` (``bytesize``, ``parity``, ...).
    """

    def __init__(self, url: str, baudrate: int = 115200, reconnects: int = 3, **options: Any) -> None:
        if not isinstance(url, str) or not url:
            raise DriverError(f"a port URL is a non-empty string, not {url!r}")
        self.url = url
        self.baudrate = baudrate
        self.reconnects = reconnects
        self._options = options
        self._port: serial.SerialBase | None = None
        self._fd: int | None = None
        self._buffer = bytearray()
        self._discarding = False
        #: Bytes thrown away while resynchronising (counted for diagnostics).
        self.discarded = 0
        self.open()

    # -- lifecycle -------------------------------------------------------------------------
    def open(self) -> None:
        """Open the port (a no-op when already open).

        Raises
        ------
        ConnectionLostError
            The port cannot be opened.
        """
        if self._port is not None:
            return
        try:
            port = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=POLL_S, **self._options)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise ConnectionLostError(f"cannot open {self.url}: {exc}") from exc
        self._port = port
        self._fd = self._file_descriptor(port)
        if self._fd is not None:
            self._poller = select.poll()
            self._poller.register(self._fd, select.POLLIN)
        self.flush_input()

    @staticmethod
    def _file_descriptor(port: serial.SerialBase) -> int | None:
        fd = getattr(port, "fd", None)
        return fd if isinstance(fd, int) and fd >= 0 else None

    def close(self) -> None:
        """Close the port; safe to call twice."""
        port, self._port, self._fd = self._port, None, None
        if port is not None:
            try:
                port.close()
            except (serial.SerialException, OSError):
                # A dead descriptor: make sure a later close (io's __del__) cannot close
                # whatever file reuses that number.
                if hasattr(port, "fd"):
                    port.fd = None
                port.is_open = False

    def reconnect(self) -> None:
        """Close and reopen the port, retrying with a short backoff.

        Raises
        ------
        ConnectionLostError
            Still failing after :attr:`reconnects` attempts.
        """
        self.close()
        for attempt in range(self.reconnects + 1):
            try:
                self.open()
                return
            except ConnectionLostError:
                if attempt == self.reconnects:
                    raise
                time.sleep(0.05 * (attempt + 1))

    @property
    def is_open(self) -> bool:
        return self._port is not None

    def __enter__(self) -> "Transport":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- I/O -------------------------------------------------------------------------------
    def flush_input(self) -> None:
        """Forget buffered and pending input (stale replies, garbage)."""
        self._buffer.clear()
        self._discarding = False
        if self._port is not None:
            try:
                self._port.reset_input_buffer()
            except (serial.SerialException, OSError):
                pass

    def write(self, data: bytes) -> None:
        """Write bytes, reopening the port once if it failed.

        Raises
        ------
        ConnectionLostError
            The port failed and could not be reopened.
        """
        for attempt in (0, 1):
            try:
                if self._fd is not None:
                    self._write_fd(data)
                else:
                    self._require_open().write(data)
                return
            except DriverTimeoutError:
                raise
            except (serial.SerialException, OSError) as exc:
                if attempt or isinstance(exc, ConnectionLostError):
                    raise ConnectionLostError(f"write to {self.url} failed: {exc}") from exc
                self.reconnect()

    def _write_fd(self, data: bytes) -> None:
        """Write straight to the descriptor (pyserial adds a select per write)."""
        fd = self._fd
        assert fd is not None
        try:
            sent = os.write(fd, data)
        except BlockingIOError:
            sent = 0
        if sent == len(data):  # the usual case: all of it at once
            return
        view = memoryview(data)[sent:]
        deadline = time.monotonic() + WRITE_TIMEOUT_S
        while view:
            try:
                view = view[os.write(fd, view) :]
            except BlockingIOError:
                if time.monotonic() > deadline:
                    raise DriverTimeoutError(f"{self.url} accepts no output (flow stopped?)") from None
                select.select([], [fd], [], POLL_S)

    def _require_open(self) -> serial.SerialBase:
        if self._port is None:
            self.reconnect()
        assert self._port is not None
        return self._port

    def read_line(self, timeout: float) -> bytes:
        """Return the next complete line (terminator included) within ``timeout`` seconds.

        Lines longer than :data:`MAX_LINE` are discarded up to their newline.

        Raises
        ------
        DriverTimeoutError
            No complete line before the deadline.
        ConnectionLostError
            The port failed and could not be reopened.
        """
        deadline = time.monotonic() + timeout
        while True:
            line = self._take_line()
            if line is not None:
                return line
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise DriverTimeoutError(f"no complete line from {self.url} within {timeout:.3g} s")
            self._fill(remaining)

    def _take_line(self) -> bytes | None:
        buf = self._buffer
        while True:
            end = buf.find(b"\n")
            if end < 0:
                if len(buf) > MAX_LINE:
                    self.discarded += len(buf)
                    buf.clear()
                    self._discarding = True
                return None
            line = bytes(buf[: end + 1])
            del buf[: end + 1]
            if self._discarding or len(line) > MAX_LINE:
                self.discarded += len(line)
                self._discarding = False
                continue
            return line

    def _fill(self, remaining: float) -> None:
        try:
            chunk = self._read_fd(remaining) if self._fd is not None else self._read_port()
        except (serial.SerialException, OSError):
            self.reconnect()
            return
        self._buffer += chunk

    def _read_fd(self, remaining: float) -> bytes:
        fd = self._fd
        assert fd is not None
        if not self._poller.poll(remaining * 1000.0):
            return b""
        try:
            data = os.read(fd, 4096)
        except BlockingIOError:
            return b""
        if not data:
            raise ConnectionLostError(f"{self.url} reached end of file")
        return data

    def _read_port(self) -> bytes:
        port = self._require_open()
        waiting = port.in_waiting
        return port.read(waiting if waiting > 0 else 1)
