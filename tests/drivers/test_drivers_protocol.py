"""Property and fuzz tests of the pure wire protocol (drivers.protocol)."""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.errors import ChecksumError, DriverError, ProtocolError
from drivers.protocol import (
    FLAGS,
    MAX_ID,
    MAX_LINE,
    REASONS,
    Reply,
    Request,
    decode_reply,
    decode_request,
    encode_reply,
    encode_request,
    format_float,
    lrc,
    parse_fields,
    parse_float,
    parse_floats,
    parse_int,
)

PRINTABLE = "".join(chr(c) for c in range(0x21, 0x7F))
token = st.text(alphabet=PRINTABLE, min_size=1, max_size=12).filter(lambda t: not t[-1:] in "\r\n")


def _no_fake_checksum(tokens):
    text = " ".join(tokens)
    return not (len(text) >= 3 and text[-3] == ":" and all(c in "0123456789ABCDEF" for c in text[-2:]))


requests = st.builds(
    Request,
    address=st.integers(0, 99),
    axis=st.integers(0, 9),
    msg_id=st.integers(0, MAX_ID),
    command=token,
    args=st.lists(token, max_size=6).map(tuple),
    checksum=st.booleans(),
).filter(lambda r: r.checksum or _no_fake_checksum((r.command, *r.args)))

replies = st.builds(
    Reply,
    address=st.integers(0, 99),
    axis=st.integers(0, 9),
    msg_id=st.one_of(st.none(), st.integers(0, MAX_ID)),
    ok=st.just(True),
    busy=st.booleans(),
    flags=st.lists(st.sampled_from(sorted(FLAGS)), max_size=3, unique=True).map(tuple),
    data=st.lists(token, max_size=6).map(tuple),
    checksum=st.booleans(),
).filter(lambda r: r.checksum or _no_fake_checksum(("--", *r.data)))


@given(requests)
def test_request_round_trip(req):
    line = encode_request(req)
    assert line.endswith(b"\r\n") and len(line) <= MAX_LINE
    assert decode_request(line) == req


@given(replies, st.booleans(), st.sampled_from(sorted(REASONS)))
def test_reply_round_trip(rep, reject, reason):
    if reject:
        rep = Reply(rep.address, rep.axis, rep.msg_id, False, rep.busy, rep.flags, (reason, *rep.data), rep.checksum)
    line = encode_reply(rep)
    back = decode_reply(line)
    assert back == rep
    assert back.reason == (reason if reject else None)


def test_known_frames():
    # A hand-checked LRC: the bytes of "1 0 7 get pos" sum to 938 = 0x3AA -> -0xAA & 0xFF = 0x56.
    assert lrc(b"1 0 7 get pos") == 0x56
    assert encode_request(Request(1, 0, 7, "get", ("pos",), True)) == b"/1 0 7 get pos:56\r\n"
    rep = decode_reply(b"@01 0 07 OK IDLE WH,WR 0 0 0 0\r\n")
    assert (rep.address, rep.msg_id, rep.ok, rep.busy, rep.flags, rep.data) == (1, 7, True, False, ("WH", "WR"), ("0",) * 4)
    assert decode_request(b"/2 0 3\n") == Request(2, 0, 3, "")
    assert decode_reply(b"@03 0 -- RJ IDLE -- TOOLONG").msg_id is None


@pytest.mark.parametrize(
    "msg_id, request_text, reply_text",
    [
        (0, "0", "00"), (7, "7", "07"), (99, "99", "99"), (100, "100", "100"),
        (12345, "12345", "12345"), (MAX_ID, "99999", "99999"),
    ],
)
def test_message_ids_on_the_wire(msg_id, request_text, reply_text):
    """Requests write the id as it is, replies with at least two digits; both read 1-5 digits."""
    assert encode_request(Request(2, 0, msg_id, "COUN?")) == f"/2 0 {request_text} COUN?\r\n".encode()
    assert encode_reply(Reply(2, 0, msg_id, True, False)) == f"@02 0 {reply_text} OK IDLE --\r\n".encode()
    for text in {request_text, reply_text, f"{msg_id:05d}"}:
        assert decode_request(f"/2 0 {text} COUN?".encode()).msg_id == msg_id
        assert decode_reply(f"@02 0 {text} OK IDLE --".encode()).msg_id == msg_id


@pytest.mark.parametrize(
    "line",
    [
        b"",
        b"\r\n",
        b"/",
        b"/1 0",
        b"/1 0 100000 get",
        b"/1 0 000001 get",
        b"/1 0 1e3 get",
        b"@01 0 100000 OK IDLE --",
        b"@01 0 -1 OK IDLE --",
        b"/1 10 1 get",
        b"/x 0 1 get",
        b"/1 0 1 get\x00pos",
        b"/1 0 1 g\xe9t",
        b"@01 0 01 OK IDLE",
        b"@01 0 01 OK WAIT --",
        b"@01 0 01 RJ IDLE --",
        b"@01 0 01 RJ IDLE -- NOSUCHREASON",
        b"@01 0 01 OK IDLE ZZ",
        b"@01 0 01 OK IDLE --:00",
        b"/" + b"a" * MAX_LINE,
    ],
)
def test_malformed_frames_raise_protocol_error(line):
    with pytest.raises(ProtocolError):
        (decode_reply if line[:1] == b"@" else decode_request)(line)


def test_checksum_mismatch_is_a_checksum_error():
    line = bytearray(encode_request(Request(1, 1, 5, "move", ("abs", "1000"), True)))
    line[10] ^= 0x01
    with pytest.raises(ChecksumError):
        decode_request(bytes(line))
    assert issubclass(ChecksumError, DriverError) and issubclass(DriverError, OSError)


@pytest.mark.parametrize(
    "req",
    [
        Request(100, 0, 1, "get"),
        Request(1, -1, 1, "get"),
        Request(1, 0, MAX_ID + 1, "get"),
        Request(1, 0, -1, "get"),
        Request(1, 0, 1, "bad token"),
        Request(1, 0, 1, "get", ("x:AB",)),
        Request(1, 0, 1, "", ("pos",)),
        Request(1, 0, 1, "get", ("a" * (MAX_LINE + 1),)),
    ],
)
def test_bad_requests_are_refused_by_the_encoder(req):
    with pytest.raises(ProtocolError):
        encode_request(req)


@given(st.binary(max_size=2 * MAX_LINE))
@settings(max_examples=800, deadline=None)  # no per-example deadline: CI machines are shared
def test_any_bytes_decode_or_raise_protocol_error(data):
    for decode in (decode_request, decode_reply):
        try:
            decode(data)
        except ProtocolError:
            pass


@given(requests, replies, st.data())
@settings(max_examples=300, deadline=None)
def test_mutated_frames_decode_or_raise_protocol_error(req, rep, data):
    for line in (encode_request(req), encode_reply(rep)):
        mutated = bytearray(line)
        for _ in range(data.draw(st.integers(1, 4))):
            op = data.draw(st.sampled_from(["flip", "insert", "delete"]))
            i = data.draw(st.integers(0, max(len(mutated) - 1, 0)))
            if op == "flip" and mutated:
                mutated[i] ^= 1 << data.draw(st.integers(0, 7))
            elif op == "insert":
                mutated.insert(i, data.draw(st.integers(0, 255)))
            elif mutated:
                del mutated[i]
        for decode in (decode_request, decode_reply):
            try:
                decode(bytes(mutated))
            except ProtocolError:
                pass


def test_single_byte_errors_in_checksummed_frames_never_pass():
    rng = random.Random(4)
    frame = encode_reply(Reply(1, 0, 42, True, False, (), ("123456", "-98"), True))
    for _ in range(5000):
        line = bytearray(frame)
        i = rng.randrange(len(line) - 2)  # keep the terminator so it stays one frame
        line[i] ^= 1 << rng.randrange(8)
        try:
            back = decode_reply(bytes(line))
        except ProtocolError:
            continue
        assert not back.checksum, f"corrupted {bytes(line)!r} passed its checksum"


@given(st.floats(allow_nan=False, allow_infinity=False))
@settings(deadline=None)
def test_float_formatting_is_exact(x):
    assert parse_float(format_float(x)) == x


@pytest.mark.parametrize("bad", ["", "nan", "inf", "1_0", " 1", "0x10", "1e999", "abc"])
def test_parse_float_rejects(bad):
    with pytest.raises(ProtocolError):
        parse_float(bad)


@pytest.mark.parametrize("bad", ["", "-", "1.0", "١٢", "12a", "9" * 19])
def test_parse_int_rejects(bad):
    with pytest.raises(ProtocolError):
        parse_int(bad)


def test_parse_fields():
    assert parse_fields(["N=3", "V=1.0,2.0"]) == {"N": "3", "V": "1.0,2.0"}
    for bad in (["N"], ["=3"], ["N=1", "N=2"]):
        with pytest.raises(ProtocolError):
            parse_fields(bad)


@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=5))
@settings(deadline=None)
def test_float_lists_round_trip(values):
    assert parse_floats(",".join(format_float(v) for v in values)) == tuple(values)


@pytest.mark.parametrize("bad", ["", "1,,2", "1,nan", "inf", "1_0", "1, 2", "0x1", "1;2", "1,\x002"])
def test_parse_floats_rejects(bad):
    with pytest.raises(ProtocolError):
        parse_floats(bad)


def _with_checksum(start: bytes, body: bytes) -> bytes:
    """``start + body`` with the body's correct LRC appended (so only the spacing is wrong)."""
    return b"%s%s:%02X" % (start, body, lrc(body))


SPACING = {
    "trailing space": (b"1 0 7 get pos ", b"01 0 07 OK IDLE -- 0 "),
    "leading space": (b" 1 0 7 get pos", b" 01 0 07 OK IDLE -- 0"),
    "doubled space": (b"1 0 7  get pos", b"01 0 07 OK  IDLE -- 0"),
}


@pytest.mark.parametrize("checksum", [False, True], ids=["plain", "checksummed"])
@pytest.mark.parametrize("direction", ["request", "reply"])
@pytest.mark.parametrize("problem", sorted(SPACING))
def test_badly_spaced_frames_are_refused(problem, direction, checksum):
    body = SPACING[problem][direction == "reply"]
    start, decode = (b"/", decode_request) if direction == "request" else (b"@", decode_reply)
    line = _with_checksum(start, body) if checksum else start + body
    for terminated in (line, line + b"\r\n"):
        with pytest.raises(ProtocolError, match=problem):
            decode(terminated)
    assert decode(start + b" ".join(body.split())) is not None  # single spaces: a valid frame


@pytest.mark.parametrize("line", [b"/1 0 7 get pos:57 ", b"/1 0 7 get pos :36", b"@01 0 07 OK IDLE --:00 "])
def test_a_space_around_the_checksum_never_turns_it_off(line):
    with pytest.raises(ProtocolError):
        decode_request(line) if line[:1] == b"/" else decode_reply(line)
