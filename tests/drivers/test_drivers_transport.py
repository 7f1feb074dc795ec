"""The line transport over loop://, a pty echo and socket://: deadlines, resync, reconnect."""

from __future__ import annotations

import errno
import os
import socket
import threading
import time
import tty

import pytest

from drivers.errors import ConnectionLostError, DriverError, DriverTimeoutError
from drivers.mock import EchoPort
from drivers.protocol import MAX_LINE
from drivers.transport import Transport


def test_loop_url_round_trip():
    with Transport("loop://") as t:
        t.write(b"/1 0 1 get pos\r\n")
        assert t.read_line(0.5) == b"/1 0 1 get pos\r\n"


def test_pty_echo_round_trip_and_split_lines():
    with EchoPort() as echo, Transport(echo.path) as t:
        t.write(b"one\ntwo\nthr")
        assert t.read_line(0.5) == b"one\n"
        assert t.read_line(0.5) == b"two\n"
        t.write(b"ee\n")
        assert t.read_line(0.5) == b"three\n"


def test_deadline_bounds_a_trickling_reply():
    master, slave = os.openpty()
    tty.setraw(slave)
    stop = threading.Event()

    def trickle():
        while not stop.wait(0.01):
            os.write(master, b"x")

    thread = threading.Thread(target=trickle)
    thread.start()
    try:
        with Transport(os.ttyname(slave)) as t:
            start = time.monotonic()
            with pytest.raises(DriverTimeoutError):
                t.read_line(0.15)
            assert time.monotonic() - start < 0.15 + 1.0  # the trickle never ends: only the deadline stops it
    finally:
        stop.set()
        thread.join()
        os.close(master)
        os.close(slave)


def test_resync_after_garbage():
    with EchoPort() as echo, Transport(echo.path) as t:
        t.write(b"\x00\xff garbage " * (MAX_LINE // 8) + b"\n@01 0 01 OK IDLE --\r\n")
        assert t.read_line(1.0) == b"@01 0 01 OK IDLE --\r\n"
        assert t.discarded > MAX_LINE


def test_stale_input_is_flushed_on_open():
    with EchoPort() as echo:
        with Transport(echo.path) as t:
            t.write(b"stale\n")
            time.sleep(0.05)
        with Transport(echo.path) as t:
            with pytest.raises(DriverTimeoutError):
                t.read_line(0.05)


def unplug_once(t: Transport) -> None:
    """Make the transport's next write fail as a yanked USB adapter does."""

    def fail(data):
        del t._write_fd
        raise OSError(errno.EIO, "Input/output error")

    t._write_fd = fail


def test_reconnect_after_the_port_fails():
    with EchoPort() as echo, Transport(echo.path) as t:
        port = t._port
        unplug_once(t)  # the port dies under the transport
        t.write(b"again\n")
        assert t._port is not port
        assert t.read_line(0.5) == b"again\n"


def test_lost_port_raises_connection_lost_in_bounded_time(tmp_path):
    echo = EchoPort()
    link = tmp_path / "ttyGONIO0"  # a udev-style alias: gone for good when the device goes
    link.symlink_to(echo.path)
    t = Transport(str(link), reconnects=2)
    echo.close()
    link.unlink()
    start = time.monotonic()
    with pytest.raises(ConnectionLostError):
        for _ in range(3):
            t.write(b"x\n")
            t.read_line(0.2)
    assert time.monotonic() - start < 5.0
    t.close()


def test_bad_urls_raise_driver_errors():
    for url in ("", "/dev/does-not-exist", "nosuchscheme://x"):
        with pytest.raises(DriverError):
            Transport(url)


def test_socket_url_round_trip():
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]

    def echo_once():
        conn, _ = server.accept()
        with conn:
            conn.settimeout(2.0)
            data = b""
            while not data.endswith(b"\n"):
                data += conn.recv(100)
            conn.sendall(data)

    thread = threading.Thread(target=echo_once)
    thread.start()
    try:
        with Transport(f"socket://127.0.0.1:{port}") as t:
            t.write(b"hello\r\n")
            assert t.read_line(1.0) == b"hello\r\n"
    finally:
        thread.join(timeout=3)
        server.close()
