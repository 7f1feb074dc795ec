"""Soak: 5,000 driver commands over lossy links, every accepted value checked against truth.

Every device corrupts 1% of the lines it receives and sends and drops 1% of its replies.
The drivers must finish every command (retrying or verifying) and each value they return
must equal what the simulated instrument really holds.
"""

from __future__ import annotations

import random
import time

import pytest

from drivers.detector import Detector
from drivers.lamp import Lamp
from drivers.mock import FaultConfig
from drivers.motion import AXES, MotionController

COMMANDS = 5000
LOSSY = dict(corrupt=0.01, drop=0.01)
DEG = 3.141592653589793 / 180.0


@pytest.fixture
def truth(mock_only):
    """Fault injection needs the mock: these tests skip on real hardware."""
    return mock_only


def random_pose(rng: random.Random) -> dict[str, float]:
    """A reachable pose: both arms 20-60° up, the detector on the far side."""
    return {
        "light_theta": rng.uniform(20, 60) * DEG,
        "light_phi": rng.uniform(0, 90) * DEG,
        "detector_theta": rng.uniform(20, 60) * DEG,
        "detector_phi": rng.uniform(180, 270) * DEG,
    }


class Soak:
    """Runs one random command and checks its result against the instrument's truth."""

    def __init__(self, server, motion, detector, lamp, seed=0):
        self.server, self.motion, self.detector, self.lamp = server, motion, detector, lamp
        self.rng = random.Random(seed)
        self.integration = 0.01
        self.checked = 0

    def truth_steps(self):
        with self.server.lock:
            return {a: round(p * 1e6) for a, p in self.server.instrument.positions().items()}

    def positions(self):
        got = self.motion.positions()
        assert {a: round(v * 1e6) for a, v in got.items()} == self.truth_steps()

    def move(self):
        target = random_pose(self.rng)
        self.motion.move_to(target)
        got = self.motion.positions()
        assert {a: round(v * 1e6) for a, v in got.items()} == self.truth_steps()
        for axis in AXES:
            assert got[axis] == pytest.approx(target[axis], abs=2e-3)

    def status(self):
        state = self.motion.status()
        with self.server.lock:
            assert state.homed == all(self.server.instrument.homed.values())

    def integration_time(self):
        if self.rng.random() < 0.5:
            self.integration = self.rng.choice([0.005, 0.01, 0.02])
            self.detector.set_integration_time(self.integration)
        assert self.detector.integration_time() == self.integration
        with self.server.lock:
            assert self.server.firmware["detector"].integration == self.integration

    def fetch(self):
        reading = self.detector.fetch()
        with self.server.lock:
            real = self.server.firmware["detector"].truth[reading.count]
        assert reading.value == tuple(real.value) and reading.pose == tuple(real.pose)

    def read(self):
        before = self.detector.count()
        reading = self.detector.read()
        assert reading.count == before + 1
        with self.server.lock:
            fw = self.server.firmware["detector"]
            real = fw.truth[reading.count]
            assert fw.count == reading.count  # no trigger was repeated
        assert reading.value == tuple(real.value) and reading.uncertainty == tuple(real.uncertainty)
        assert real.integration_time == self.integration

    def lamp_state(self):
        with self.server.lock:
            state = dict(self.server.firmware["lamp"].state)
        assert self.lamp.output() == state["output"] and self.lamp.shutter_open() == state["shutter"]

    def step(self):
        op = self.rng.choices(
            [self.positions, self.move, self.status, self.integration_time, self.fetch, self.read, self.lamp_state],
            weights=[40, 10, 15, 12, 12, 3, 8],
        )[0]
        op()
        self.checked += 1


@pytest.mark.slow
def test_soak_5000_commands_over_lossy_links(truth):
    options = dict(timeout=0.05, retries=4)
    with MotionController(truth.ports["motion"], **options) as motion, Detector(
        truth.ports["detector"], **options
    ) as detector, Lamp(truth.ports["lamp"], **options) as lamp:
        motion.home()
        lamp.set_output(True)
        lamp.set_shutter(True)
        detector.set_integration_time(0.01)
        detector.read()
        with truth.lock:
            for seed, name in enumerate(("motion", "detector", "lamp")):
                truth.firmware[name].faults.configure(FaultConfig(seed=seed + 10, **LOSSY))
        soak = Soak(truth, motion, detector, lamp)
        start = time.monotonic()
        requests = 0
        while requests < COMMANDS:
            soak.step()
            requests = sum(d.stats.requests for d in (motion, detector, lamp))
        elapsed = time.monotonic() - start
        counts = {n: truth.firmware[n].faults.counts for n in ("motion", "detector", "lamp")}
        assert sum(c["corrupt"] for c in counts.values()) > 40
        assert sum(c["drop"] for c in counts.values()) > 20
        retries = sum(d.stats.retries for d in (motion, detector, lamp))
        assert retries > 40
        print(f"soak: {requests} commands, {soak.checked} checked ops, {retries} retries in {elapsed:.1f} s")
