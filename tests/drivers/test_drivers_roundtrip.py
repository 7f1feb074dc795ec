"""Every documented command round-trips, replies are matched by message id.

Runs against the mock by default, or against the ports named by ``GONIO_TEST_PORTS`` /
``GONIO_TEST_PORT`` (see conftest.py).  Every test first brings the devices to their
power-up state with documented commands, so it does not depend on what ran before;
comparisons with the simulated instrument's truth are made only when ``truth`` is the mock.
"""

from __future__ import annotations

import contextlib
import math
import pathlib
import re

import pytest

from drivers.detector import Detector
from drivers.errors import DriverTimeoutError, NotHomedError, RejectedError
from drivers.lamp import Lamp
from drivers.motion import AXES, MotionController
from drivers.protocol import decode_reply, decode_request
from drivers.transport import Transport

PROTOCOL_MD = pathlib.Path(__file__).resolve().parents[2] / "docs" / "protocol.md"
#: Generous: these tests check content, not timing (real hardware may be slow to answer).
TIMEOUT = 5.0


def documented_exchanges() -> list[list[tuple[bytes, bytes]]]:
    """The ``> request`` / ``< reply`` pairs of each example block of docs/protocol.md."""
    blocks = re.findall(r"```text\n(.*?)```", PROTOCOL_MD.read_text(), flags=re.S)
    out = []
    for block in blocks:
        lines = [ln for ln in block.splitlines() if ln[:2] in ("> ", "< ")]
        assert len(lines) % 2 == 0, f"unpaired example lines in {block!r}"
        pairs = [(q[2:].encode(), a[2:].encode()) for q, a in zip(lines[::2], lines[1::2])]
        assert all(q.startswith(b"/") and a.startswith(b"@") for q, a in pairs), block
        out.append(pairs)
    return out


def _is_number(token: str) -> bool:
    return re.fullmatch(r"[-+]?\d+(\.\d*)?([eE][-+]?\d+)?", token) is not None


def same_shape(got, want) -> bool:
    """Replies agree on everything but measured numbers (and BUSY, which is timing)."""
    if (got.address, got.axis, got.msg_id, got.ok, got.flags, got.checksum) != (
        want.address, want.axis, want.msg_id, want.ok, want.flags, want.checksum,
    ) or len(got.data) != len(want.data):
        return False
    for g, w in zip(got.data, want.data):
        if "=" in w:  # KEY=value reading fields: same keys, value lists of the same length
            if g.split("=")[0] != w.split("=")[0] or len(g.split(",")) != len(w.split(",")):
                return False
        elif not (_is_number(w) and _is_number(g)) and g != w:
            return False
    return True


def test_the_document_has_examples_for_every_device():
    devices = {decode_request(q).address for block in documented_exchanges() for q, _ in block}
    assert devices == {1, 2, 3}


@contextlib.contextmanager
def open_devices(ports: dict[str, str]):
    """The three drivers; devices daisy-chained on one port share its transport."""
    links: dict[str, Transport] = {}
    try:
        for url in ports.values():
            if url not in links:
                links[url] = Transport(url)
        yield (
            MotionController(links[ports["motion"]], timeout=TIMEOUT),
            Detector(links[ports["detector"]], timeout=TIMEOUT),
            Lamp(links[ports["lamp"]], timeout=TIMEOUT),
        )
    finally:
        for link in links.values():
            link.close()


@pytest.fixture
def devices(ports):
    with open_devices(ports) as trio:
        yield trio


def power_up(devices) -> None:
    """Put every device in its power-up state: controller reset, detector and lamp ``*RST``."""
    motion, detector, lamp = devices
    motion.reset()
    motion.clear_warnings()
    for device in (detector, lamp):
        device.request("*RST", check_flags=False)
        device.request("*CLS", check_flags=False)


def test_every_firmware_command_has_a_documented_example():
    from sim.brdf import Lambertian
    from sim.instrument import VirtualInstrument

    from drivers.mock import build_firmwares
    from drivers.mock.motion import GET_SETTINGS

    requests = [decode_request(q) for block in documented_exchanges() for q, _ in block]
    shown = {(r.address, r.command.upper(), " ".join(r.args[:1]).lower()) for r in requests}
    for fw in build_firmwares(VirtualInstrument(Lambertian(0.5))):
        for command in fw.handlers:
            assert any(a == fw.address and c == command for a, c, _ in shown), (fw.name, command)
    for setting in GET_SETTINGS:
        assert (1, "GET", setting) in shown, setting
    for sub in (("WARNINGS", "clear"), ("SYSTEM", "reset"), ("MOVE", "abs")):
        assert (1, *sub) in shown, sub


def prepare(devices, address: int) -> None:
    """The state the detector examples assume: homed stages, lamp on, shutter open."""
    motion, _, lamp = devices
    if address == 2:
        motion.home()
        lamp.set_output(True)
        lamp.set_shutter(True)


def test_documented_exchanges_replay(devices):
    power_up(devices)
    for block in documented_exchanges():
        address = decode_request(block[0][0]).address
        prepare(devices, address)
        link = devices[address - 1].transport
        for request, expected in block:
            decode_request(request)  # the example itself is a valid frame
            link.write(request + b"\r\n")
            try:
                got = decode_reply(link.read_line(TIMEOUT))
            except DriverTimeoutError as exc:
                raise AssertionError(f"no reply to the documented {request!r}") from exc
            want = decode_reply(expected)
            assert same_shape(got, want), f"{request!r}: got {got}, documented {expected!r}"


def test_motion_commands(devices, truth):
    power_up(devices)
    motion = devices[0]
    assert motion.identify().startswith("GONIO-MC4")
    assert not motion.status().homed
    with pytest.raises(NotHomedError):
        motion.positions()
    with pytest.raises(NotHomedError):
        motion.move_to({"light_theta": 0.1})
    motion.home()
    assert motion.status().homed and not motion.status().busy
    limits = motion.limits()
    assert limits["light_theta"] == pytest.approx((0.0, math.pi / 2), abs=1e-6)
    target = {"light_theta": 0.7, "light_phi": 1.2, "detector_theta": 0.4, "detector_phi": 4.0}
    motion.move_to(target)
    got = motion.positions()
    for axis in AXES:
        assert got[axis] == pytest.approx(target[axis], abs=1e-3)
    if truth is not None:
        with truth.lock:
            real = truth.instrument.positions()
        assert all(got[axis] == pytest.approx(real[axis], abs=0.5e-6) for axis in AXES)
    motion.move_to({"light_theta": 0.2})
    assert motion.positions()["light_theta"] == pytest.approx(0.2, abs=1e-3)
    with pytest.raises(RejectedError) as err:
        motion.move_to({"light_theta": 2.0})
    assert err.value.reason == "BADDATA"
    motion.stop()
    assert motion.warnings() == ()
    assert motion.clear_warnings() == ()
    motion.reset()
    assert not motion.status().homed
    assert set(motion.clear_warnings()) == {"WH", "WR"}


def test_detector_commands(devices, truth):
    power_up(devices)
    motion, detector, lamp = devices
    motion.home()
    lamp.set_output(True)
    lamp.set_shutter(True)
    assert detector.identify().startswith("GONIO,DET-1")
    detector.set_integration_time(0.02)
    assert detector.integration_time() == 0.02
    detector.set_gain_range(5)
    assert detector.gain_range() == 5
    detector.set_gain_range("auto")
    assert detector.gain_range() == "auto"
    before = detector.count()
    reading = detector.read()
    assert reading.count == before + 1 == detector.count()
    assert all(v > 0 for v in reading.value) and all(u > 0 for u in reading.uncertainty)
    if truth is not None:
        with truth.lock:
            real = truth.firmware["detector"].truth[reading.count]
        assert reading.value == tuple(real.value) and reading.uncertainty == tuple(real.uncertainty)
        assert reading.pose == tuple(real.pose) and reading.gain_range == tuple(real.gain_range)
    assert detector.fetch() == reading
    with pytest.raises(RejectedError) as err:
        detector.call("CONF:RANG", 99)
    assert err.value.reason == "BADDATA"
    detector.reset()
    assert detector.count() == 0 and detector.gain_range() == "auto"


def test_lamp_commands(devices):
    power_up(devices)
    lamp = devices[2]
    assert lamp.identify().startswith("GONIO,QTH")
    lamp.set_output(True)
    assert lamp.output()
    lamp.set_shutter(True)
    assert lamp.shutter_open()
    lamp.set_channel(0)
    assert lamp.channel() == 0
    monitor = lamp.monitor()
    assert len(monitor) >= 1 and all(m > 0 for m in monitor)
    lamp.set_shutter(False)
    lamp.set_output(False)
    assert not lamp.output() and not lamp.shutter_open()
    with pytest.raises(RejectedError):
        lamp.set_channel(99)
    lamp.reset()
    lamp.clear()


def test_replies_are_matched_by_message_id(ports, mock_only):
    """Late duplicates land in later exchanges and are skipped by id, never taken."""
    from drivers.mock import FaultConfig

    mock_only.firmware["motion"].faults.configure(FaultConfig(duplicate=1.0, duplicate_s=0.002))
    with MotionController(ports["motion"], timeout=TIMEOUT) as motion:
        motion.home()
        for _ in range(200):
            assert len(motion.positions()) == 4
            assert motion.identify() == "GONIO-MC4 fw1.0"
        assert motion.stats.stale_replies >= 1
        assert motion.stats.retries == 0
