"""Soaks: thousands of driver commands over faulty links, every accepted value checked against truth.

The drivers must finish every command (retrying or verifying) or raise a typed
:class:`~drivers.errors.DriverError`, and every value they return must equal what the
simulated instrument really holds (:mod:`drivers.mock.soak` runs the commands and keeps
the score).  ``bench/bench_reliability_serial.py`` runs the long version, with every fault
at its documented maximum.
"""

from __future__ import annotations

import contextlib

import pytest

from drivers.detector import Detector
from drivers.lamp import Lamp
from drivers.mock.soak import Soak, configure_faults
from drivers.motion import MotionController

OPTIONS = dict(timeout=0.05, retries=4)
#: 1% of lines corrupted (received and sent), 1% of replies dropped.
LOSSY = dict(corrupt=0.01, drop=0.01)
#: Every line fault, replies late by 1 s and duplicated 0.7 s later (a delayed one's copy
#: 1.7 s late: a few id cycles of 0-99 at these rates), and every device fault.
LATE = dict(
    corrupt=0.005, drop=0.005, delay=0.02, delay_s=1.0, duplicate=0.2, duplicate_s=0.7,
    again=0.01, reset=0.001, stall=0.01, limit=0.01, saturate=0.01,
)
#: What a device fault may legitimately raise (the soak clears it and goes on).
DEVICE_FAULTS = {
    "StallError", "LimitError", "NotHomedError", "DeviceResetError", "SaturationError",
    "DriverTimeoutError",  # five lost attempts in a row: a loaded machine's 0.05 s timeouts
    "RejectedError",  # RJ NODATA: a FETC? right after an injected detector reset lost the reading
}


@pytest.fixture
def truth(mock_only):
    """Fault injection needs the mock: these tests skip on real hardware."""
    return mock_only


@contextlib.contextmanager
def soak_over(server, seed: int = 0):
    """A prepared :class:`Soak` through three drivers on the server's ports."""
    with MotionController(server.ports["motion"], **OPTIONS) as motion, Detector(
        server.ports["detector"], **OPTIONS
    ) as detector, Lamp(server.ports["lamp"], **OPTIONS) as lamp:
        soak = Soak(server, motion, detector, lamp, seed=seed, hang_s=10.0)
        soak.prepare()
        yield soak


@pytest.mark.slow
def test_soak_5000_commands_over_lossy_links(truth):
    with soak_over(truth) as soak:
        configure_faults(truth, LOSSY, seed=10)
        report = soak.run(5000)
    print("\n".join(report.lines()))
    assert report.wrong == 0 and not report.untyped and not report.errors, "\n".join(report.lines())
    assert report.faults["corrupt"] > 40 and report.faults["drop"] > 20
    assert report.driver["retries"] > 40


@pytest.mark.slow
def test_soak_late_and_duplicated_replies_on_every_device(truth):
    """With ids 0-99 (no quarantine) this soak accepted 35 wrong values and raised 7 ProtocolErrors."""
    with soak_over(truth, seed=1) as soak:
        configure_faults(truth, LATE, seed=20)
        report = soak.run(6000)
    text = "\n".join(report.lines())
    print(text)
    assert report.wrong == 0 and not report.untyped and report.hangs == 0, text
    assert set(report.errors) <= DEVICE_FAULTS and set(report.recovery_errors) <= DEVICE_FAULTS, text
    assert report.faults["delay"] > 50 and report.faults["duplicate"] > 500, text
    assert report.driver["stale_replies"] > 500, text  # the late lines were seen, and skipped
