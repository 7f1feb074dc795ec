"""Late and duplicated replies are never taken for a later request's, whatever the speed.

The drivers match a reply to its request by message id.  At memory speed a device sends
thousands of requests a second, so with ids that wrap quickly a reply delayed or duplicated
by the link came back carrying the id of the request then outstanding, and was accepted
(issue 18: ``detector.identify()`` returned a count).  These tests run the drivers through
the pty mock with every reply duplicated and check every returned value against the truth.
"""

from __future__ import annotations

import math
import random
import time

import pytest

from drivers.detector import Detector
from drivers.errors import DriverError, DriverTimeoutError
from drivers.ids import ID_COUNT, ID_QUARANTINE_S, MessageIds
from drivers.mock import FaultConfig
from drivers.motion import MotionController

IDENTITY = "GONIO,DET-1,0002,fw1.0"


@pytest.fixture
def truth(mock_only):
    """Fault injection needs the mock: these tests skip on real hardware."""
    return mock_only


def faults(server, device: str, **config) -> None:
    with server.lock:
        server.firmware[device].faults.configure(FaultConfig(**config))


class FakeClock:
    """A monotonic clock that only moves when slept on."""

    def __init__(self) -> None:
        self.now = 100.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.slept.append(seconds)
        self.now += seconds


def test_ids_are_issued_in_turn_over_the_whole_id_space():
    ids = MessageIds()
    assert (ids.count, ids.quarantine_s) == (ID_COUNT, ID_QUARANTINE_S) == (100_000, 30.0)
    assert [ids.take() for _ in range(3)] == [(0, False), (1, False), (2, False)]


def test_a_quarantined_id_is_waited_for_not_reused():
    clock = FakeClock()
    ids = MessageIds(quarantine_s=2.0, count=3, clock=clock, sleep=clock.sleep)
    for expected in range(3):
        msg_id, _ = ids.take()
        assert msg_id == expected
        ids.sent(msg_id)
        ids.drained(clock.now)
        clock.now += 0.5
    # id 0 was sent at 100.0: free at 102.0, and it is now 101.5
    assert ids.take() == (0, True)  # lines may have come in since the last exchange began
    assert clock.now == 102.0 and clock.slept == [0.5] and (ids.waits, ids.waited_s) == (1, 0.5)
    ids.sent(0)
    ids.drained(102.5)  # an exchange that began after id 1 left quarantine (101.5)
    clock.now = 103.0
    assert ids.take() == (1, False) and ids.waits == 1


def test_an_idle_port_is_drained_before_an_id_is_reused():
    """A stale reply that came in while the port sat idle must not wait for its id."""
    clock = FakeClock()
    ids = MessageIds(quarantine_s=1.0, count=2, clock=clock, sleep=clock.sleep)
    for msg_id in (0, 1):
        assert ids.take()[0] == msg_id
        ids.sent(msg_id)
    ids.drained(100.0)
    clock.now = 500.0  # idle long past every quarantine: nothing to wait for...
    assert ids.take() == (0, True)  # ...but what came in meanwhile is unread
    assert ids.waits == 0


@pytest.mark.parametrize("bad", [dict(quarantine_s=-1.0), dict(quarantine_s=math.inf), dict(quarantine_s=True),
                                 dict(count=0), dict(count=ID_COUNT + 1), dict(count=2.0)])
def test_bad_id_settings_are_refused(bad):
    with pytest.raises(DriverError):
        MessageIds(**bad)
    if "quarantine_s" in bad:
        with pytest.raises(DriverError):
            Detector("loop://", id_quarantine_s=bad["quarantine_s"])


def check_identify_and_count(detector: Detector, server, calls: int, seed: int) -> list[str]:
    """Random ``identify``/``count``/``integration_time`` calls; each value against the truth."""
    rng = random.Random(seed)
    wrong = []
    fw = server.firmware["detector"]
    for _ in range(calls):
        kind = rng.choice(("identify", "count", "integration"))
        if kind == "identify":
            got, want = detector.identify(), IDENTITY
        elif kind == "count":
            got, want = detector.count(), fw.count
        else:
            got, want = detector.integration_time(), fw.integration
        if got != want:
            wrong.append(f"{kind}: driver returned {got!r}, truth {want!r}")
    return wrong


def test_duplicated_replies_are_never_taken_at_memory_speed(truth):
    """Every reply duplicated 0.1 s later: with ids 0-99 this returned wrong values by the hundred."""
    with Detector(truth.ports["detector"], timeout=0.5, retries=4) as detector:
        detector.set_integration_time(0.02)
        faults(truth, "detector", duplicate=1.0, duplicate_s=0.1, seed=7)
        wrong = check_identify_and_count(detector, truth, 3000, seed=1)
        assert wrong == []
        assert truth.firmware["detector"].faults.counts["duplicate"] >= 3000
        # the duplicates were seen, and skipped (how many reach the reader, rather than arriving
        # between requests, depends on the machine's load: 357 of 3000 on a loaded 2-core run)
        assert detector.stats.stale_replies > 100
        assert detector.stats.retries == 0


def test_the_quarantine_keeps_even_a_small_id_space_safe(truth):
    """100 ids, as before the fix, but quarantined: ids wrap every few ms, duplicates come 0.1 s late."""
    with Detector(truth.ports["detector"], timeout=0.5, retries=4) as detector:
        detector.ids = MessageIds(quarantine_s=0.25, count=100)
        faults(truth, "detector", duplicate=1.0, duplicate_s=0.1, delay=0.05, delay_s=0.05, seed=8)
        wrong = check_identify_and_count(detector, truth, 600, seed=2)
        assert wrong == []
        assert detector.ids.waits >= 4 and detector.stats.flushes >= 4
        assert detector.stats.stale_replies > 100


def test_a_stale_reply_waiting_on_an_idle_port_is_discarded(truth):
    """Waiting is not enough: a late reply that came in while nobody read must not be taken."""
    with MotionController(truth.ports["motion"]) as setup:
        setup.home()
    with MotionController(truth.ports["motion"], timeout=0.2, retries=0) as motion:
        motion.ids = MessageIds(quarantine_s=0.5, count=2)
        faults(truth, "motion", delay=1.0, delay_s=0.35)
        with pytest.raises(DriverTimeoutError):
            motion.positions()  # id 0: its reply (four positions) comes 0.35 s late
        faults(truth, "motion")
        assert motion.identify() == "GONIO-MC4 fw1.0"  # id 1, answered at once
        time.sleep(0.6)  # the late reply is in the port now, and id 0 is out of quarantine
        limits = motion.limits()  # id 0 again: 'get limit.min' must not take the positions
        assert limits == {"light_theta": (0.0, 1.570796), "light_phi": (0.0, 6.283185),
                          "detector_theta": (0.0, 1.570796), "detector_phi": (0.0, 6.283185)}
        # discarded unread before id 0 went out again (or, on a slow machine, skipped by id)
        assert (motion.stats.flushes, motion.stats.stale_replies) in ((1, 0), (0, 1))
