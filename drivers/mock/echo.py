"""A bare echo device on a pty: the baseline for transport tests and the serial benchmark."""

from __future__ import annotations

import os
import selectors
import threading
import tty


class EchoPort:
    """Echo every byte written to a raw pty back to its writer, from one thread.

    Attributes
    ----------
    path : str
        The slave path to open (``serial.serial_for_url(path)``).
    """

    def __init__(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.path = os.ttyname(self._slave)
        self._wake_r, self._wake_w = os.pipe()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gonio-echo", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        with selectors.DefaultSelector() as sel:
            sel.register(self._master, selectors.EVENT_READ)
            sel.register(self._wake_r, selectors.EVENT_READ)
            while not self._stop.is_set():
                for key, _ in sel.select(0.5):
                    if key.fd == self._master:
                        self._echo()

    def _echo(self) -> None:
        try:
            data = os.read(self._master, 4096)
        except OSError:
            return
        view = memoryview(data)
        while view:
            view = view[os.write(self._master, view) :]

    def close(self) -> None:
        """Stop the thread and close the pty; safe to call twice."""
        if self._stop.is_set():
            return
        self._stop.set()
        os.write(self._wake_w, b"x")
        self._thread.join(timeout=5.0)
        for fd in (self._master, self._slave, self._wake_r, self._wake_w):
            os.close(fd)

    def __enter__(self) -> "EchoPort":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
