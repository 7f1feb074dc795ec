"""Firmware robustness: any line gets silence or one well-formed reply; bad driver arguments
are refused with a typed error before anything is sent."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.detector import Detector
from drivers.errors import DriverError
from drivers.lamp import Lamp
from drivers.motion import MotionController, to_steps
from drivers.protocol import MAX_ID, Request, decode_reply, encode_request


@pytest.fixture(scope="module")
def firmwares():
    from sim.brdf import Lambertian
    from sim.instrument import VirtualInstrument

    from drivers.mock import build_firmwares

    return {fw.address: fw for fw in build_firmwares(VirtualInstrument(Lambertian(0.5)))}


WORDS = [
    "", "home", "move", "stop", "get", "warnings", "system", "*IDN?", "*RST", "*CLS", "CONF:INT", "CONF:INT?",
    "CONF:RANG", "CONF:RANG?", "INIT", "FETC?", "COUN?", "OUTP", "OUTP?", "SHUT", "SHUT?", "CHAN", "CHAN?", "MON?",
]
ARGS = st.one_of(
    st.sampled_from(["abs", "pos", "clear", "reset", "AUTO", "ON", "OFF", "OPEN", "CLOSE", "ALL", "limit.max", "accel"]),
    st.integers(-(10**12), 10**12).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(alphabet="".join(chr(c) for c in range(0x21, 0x7F)), min_size=1, max_size=8),
)


@given(
    st.sampled_from([1, 2, 3, 0, 7]),
    st.integers(0, 9),
    st.one_of(st.integers(0, 99), st.integers(0, MAX_ID)),
    st.sampled_from(WORDS),
    st.lists(ARGS, max_size=5),
    st.booleans(),
)
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_any_request_gets_silence_or_one_valid_reply(firmwares, address, axis, msg_id, word, args, checksum):
    if not word:
        args = []
    try:
        line = encode_request(Request(address, axis, msg_id, word, tuple(args), checksum))
    except DriverError:
        return  # not a frame at all (e.g. an argument ending like a checksum)
    for fw in firmwares.values():
        reply = fw.handle(line)
        if reply is None:
            assert address not in (0, fw.address)
            continue
        rep = decode_reply(reply)
        assert (rep.address, rep.axis, rep.msg_id, rep.checksum) == (fw.address, axis, msg_id, checksum)


@given(st.binary(max_size=300))
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_garbage_gets_no_reply(firmwares, data):
    for fw in firmwares.values():
        reply = fw.handle(data)
        assert reply is None or decode_reply(reply).address == fw.address


def test_bad_driver_arguments_are_refused_before_sending():
    with MotionController("loop://") as motion, Detector("loop://") as detector, Lamp("loop://") as lamp:
        for bad in ({"nope": 0.1}, {"light_theta": math.nan}, {"light_theta": "0.1"}, {"light_theta": True}):
            with pytest.raises(DriverError):
                motion.move_to(bad)
        with pytest.raises(DriverError):
            motion.home(["sideways"])
        for bad in (-1.0, 0, "0.1", True):
            with pytest.raises(DriverError):
                detector.set_integration_time(bad)
        for bad in (-1, 2.5, "max", False):
            with pytest.raises(DriverError):
                detector.set_gain_range(bad)
        for call in (lambda: lamp.set_output("yes"), lambda: lamp.set_shutter(1), lambda: lamp.set_channel(-1)):
            with pytest.raises(DriverError):
                call()
        assert motion.stats.requests == detector.stats.requests == 0
    with pytest.raises(DriverError):
        to_steps(math.inf)
    with pytest.raises(DriverError):
        MotionController("loop://", address=0)
    with pytest.raises(DriverError):
        Detector("loop://", timeout=0)


@pytest.mark.parametrize(
    "line", [b"/1 0 7 get pos \r\n", b"/ 1 0 7 get pos\r\n", b"/1 0 7  get pos\r\n", b"/1 0 7 get pos :36\r\n"]
)
def test_badly_spaced_requests_get_no_reply(firmwares, line):
    """A stray space makes a line malformed: ignored like any line that is not a request."""
    motion = firmwares[1]
    assert motion.handle(line) is None
    assert decode_reply(motion.handle(b"/1 0 7 get pos\r\n")).msg_id == 7
    assert decode_reply(motion.handle(b"/1 0 7 get pos:56\r\n")).checksum
