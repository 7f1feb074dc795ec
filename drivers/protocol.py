"""Pure encode/decode of the wire protocol of ``docs/protocol.md``; no I/O.

A request is ``/AA X II command args...[:CC]`` and a reply is
``@AA X II OK|RJ BUSY|IDLE FLAGS data...[:CC]``, one ASCII line each, where ``AA`` is the
device address (0-99), ``X`` the axis (0-9, 0 = the whole device), ``II`` the message id
(0-99999, 1-5 digits; the reply echoes it with at least two digits, or ``--`` when the
device could not read it), ``FLAGS`` ``--`` or comma-separated two-letter warning flags,
and ``:CC`` an optional LRC checksum (two uppercase hex digits, the two's complement of the
byte sum of the text between the start character and the colon).

Every decoder maps *any* byte string to a frame or raises :class:`ProtocolError` (a
:class:`~drivers.errors.DriverError`); no other exception escapes.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

from drivers.errors import ChecksumError, ProtocolError

#: Longest accepted line in bytes, terminator included; devices reject longer ones.  Sized
#: for a full-precision reading of a 31-band spectral detector (about 1.5 kB); a bound, so a
#: runaway sender cannot make either side buffer without limit.
MAX_LINE = 4096

REQUEST_START = "/"
REPLY_START = "@"
NO_ID = "--"
#: Largest message id: 1-5 decimal digits on the wire (``docs/protocol.md``, "Message ids").
MAX_ID = 99_999
NO_FLAGS = "--"

#: Reason codes of ``RJ`` replies (``docs/protocol.md``, "Reason codes").
REASONS = frozenset(
    {"BADCOMMAND", "BADDATA", "BADAXIS", "AGAIN", "BUSY", "NOTHOMED", "FAULT", "NODATA", "TOOLONG"}
)
#: Warning flags (``docs/protocol.md``, "Warning flags").
FLAGS = frozenset({"FS", "FD", "WL", "WH", "WR", "FO"})

_REQUEST_START = REQUEST_START.encode("ascii")
_REPLY_START = REPLY_START.encode("ascii")
#: Every two-digit upper-case hex string, as bytes -> its value, and back.
_HEX_VALUES = {b"%02X" % i: i for i in range(256)}
_HEX_TEXT = [b"%02X" % i for i in range(256)]
#: Two-digit decimal texts of 0-99 (reply addresses).
_ID_TEXT = ["%02d" % i for i in range(100)]
_ID_DIGITS = len(str(MAX_ID))


class Request(NamedTuple):
    """One host-to-device command line.

    Parameters
    ----------
    address : int
        Device address, 0-99 (0 addresses every device on the line).
    axis : int
        Axis number, 0-9 (0 = the device as a whole).
    msg_id : int
        Message id, 0-99999, echoed by the reply.
    command : str
        The command word (``move``, ``CONF:INT?``, ...); empty for a status poll.
    args : tuple of str
        Further space-separated tokens.
    checksum : bool
        Whether the line carries (or is to carry) an LRC checksum.
    """

    address: int
    axis: int
    msg_id: int
    command: str
    args: tuple[str, ...] = ()
    checksum: bool = False


class Reply(NamedTuple):
    """One device-to-host reply line.

    Parameters
    ----------
    address, axis : int
        Echo the request's address (the device's own) and axis.
    msg_id : int or None
        The request's message id, or None when the device could not read it (``--``).
    ok : bool
        ``OK`` (True) or ``RJ`` (False); a rejection carries its reason as ``data[0]``.
    busy : bool
        ``BUSY`` (an operation is running) or ``IDLE``.
    flags : tuple of str
        Active warning flags (empty for ``--``).
    data : tuple of str
        Reply data tokens.
    checksum : bool
        Whether the line carries (or is to carry) an LRC checksum.
    """

    address: int
    axis: int
    msg_id: int | None
    ok: bool
    busy: bool
    flags: tuple[str, ...] = ()
    data: tuple[str, ...] = ()
    checksum: bool = False

    @property
    def reason(self) -> str | None:
        """The reason code of a rejection, None for ``OK``."""
        if self.ok:
            return None
        return self.data[0] if self.data else "BADCOMMAND"


def lrc(body: bytes) -> int:
    """Longitudinal redundancy check: two's complement of the byte sum, modulo 256.

    Parameters
    ----------
    body : bytes
        The text between the start character and the ``:`` of the checksum.

    Returns
    -------
    int
        The checksum, 0-255; ``(sum(body) + lrc(body)) % 256 == 0``.
    """
    return -sum(body) & 0xFF


def _words(tokens: Sequence[str], what: str) -> str:
    """The tokens joined by spaces, each checked to be non-empty printable ASCII without spaces."""
    text = " ".join(tokens)
    if text.isascii() and text.isprintable() and "" not in tokens and text.count(" ") == len(tokens) - 1:
        return text
    bad = next(t for t in tokens if not t or not t.isascii() or not t.isprintable() or " " in t)
    raise ProtocolError(f"{what} {bad!r} must be a non-empty printable ASCII token without spaces")


def _frame(start: bytes, text: str, checksum: bool) -> bytes:
    body = text.encode("ascii")
    if checksum:
        line = b"%s%s:%s\r\n" % (start, body, _HEX_TEXT[-sum(body) & 0xFF])
    elif _looks_checksummed(body):
        raise ProtocolError(f"line {body!r} would read as carrying a checksum; send it with one")
    else:
        line = b"%s%s\r\n" % (start, body)
    if len(line) > MAX_LINE:
        raise ProtocolError(f"line of {len(line)} bytes exceeds the {MAX_LINE}-byte bound")
    return line


def _bounded(value: int, low: int, high: int, what: str) -> int:
    if type(value) is not int or not low <= value <= high:  # bool and int subclasses refused
        raise ProtocolError(f"{what} {value!r} must be an integer in [{low}, {high}]")
    return value


def encode_request(req: Request) -> bytes:
    """Encode a request as one line (``\\r\\n`` terminated).

    Raises
    ------
    ProtocolError
        A field out of range, a token with spaces or non-printable characters, or a line
        longer than :data:`MAX_LINE`.
    """
    address, axis, msg_id, command, args, checksum = req
    _bounded(msg_id, 0, MAX_ID, "message id")
    head = f"{_bounded(address, 0, 99, 'address')} {_bounded(axis, 0, 9, 'axis')} {msg_id}"
    if command == "":
        if args:
            raise ProtocolError("a status poll (empty command) takes no arguments")
        return _frame(_REQUEST_START, head, checksum)
    return _frame(_REQUEST_START, f"{head} {_words((command, *args), 'token')}", checksum)


def encode_reply(rep: Reply) -> bytes:
    """Encode a reply as one line (``\\r\\n`` terminated).

    Raises
    ------
    ProtocolError
        A field out of range, an unknown flag or reason, or a malformed data token.
    """
    address, axis, msg_id, ok, busy, flags, data, checksum = rep
    _bounded(address, 0, 99, "address")
    _bounded(axis, 0, 9, "axis")
    ident = NO_ID if msg_id is None else f"{_bounded(msg_id, 0, MAX_ID, 'message id'):02d}"  # 2-5 digits
    if flags and not FLAGS.issuperset(flags):
        raise ProtocolError(f"unknown warning flags {sorted(set(flags) - FLAGS)}; known: {sorted(FLAGS)}")
    if not ok and (not data or data[0] not in REASONS):
        raise ProtocolError(f"a rejection needs a reason code first, one of {sorted(REASONS)}")
    text = (
        f"{_ID_TEXT[address]} {axis} {ident} {'OK' if ok else 'RJ'} {'BUSY' if busy else 'IDLE'} "
        f"{','.join(flags) if flags else NO_FLAGS}"
    )
    if data:
        text = f"{text} {_words(data, 'data token')}"
    return _frame(_REPLY_START, text, checksum)


def _looks_checksummed(body: bytes) -> bool:
    return body[-3:-2] == b":" and body[-2:] in _HEX_VALUES


def _split_line(line: bytes, start: bytes) -> tuple[list[str], bool]:
    """Validate the frame shell and return its tokens and whether it had a checksum.

    The body (between the start character and the checksum or terminator) must be tokens
    separated by single spaces: a leading or trailing space, or two in a row, is refused,
    so that a stray space can neither hide a checksum nor shift a token.
    """
    if not isinstance(line, bytes):
        if not isinstance(line, (bytearray, memoryview)):
            raise ProtocolError(f"a frame is bytes, not {type(line).__name__}")
        line = bytes(line)
    if len(line) > MAX_LINE:
        raise ProtocolError(f"line of {len(line)} bytes exceeds the {MAX_LINE}-byte bound")
    end = len(line)
    if line[end - 1 : end] == b"\n":
        end -= 1
    if line[end - 1 : end] == b"\r":
        end -= 1
    if line[:1] != start:
        raise ProtocolError(f"frame must start with {start!r}: {line[:20]!r}")
    given = _HEX_VALUES.get(line[end - 2 : end]) if line[end - 3 : end - 2] == b":" and end >= 4 else None
    checksum = given is not None
    body = line[1 : end - 3] if checksum else line[1:end]
    if checksum and lrc(body) != given:
        raise ChecksumError(f"checksum {given:02X} does not match {lrc(body):02X} for {body[:40]!r}")
    try:
        text = body.decode("ascii")
    except UnicodeDecodeError:
        raise ProtocolError(f"non-ASCII byte in frame {body[:40]!r}") from None
    if not text.isprintable():
        raise ProtocolError(f"control character in frame {body[:40]!r}")
    tokens = text.split(" ")
    if "" in tokens:  # an empty body, or a space at either end or next to another one
        raise ProtocolError(f"{_spacing_problem(text)} in frame {body[:40]!r}")
    return tokens, checksum


def _spacing_problem(text: str) -> str:
    """Name what breaks the single-space token grammar of a frame body."""
    if not text:
        return "empty body"
    return "leading space" if text[0] == " " else "trailing space" if text[-1] == " " else "doubled space"


#: Valid 1-2 digit decimal tokens -> value (so "7" and "07" both read 7).
_SMALL_INTS = {**{str(i): i for i in range(100)}, **{"%02d" % i: i for i in range(10)}}


def _small_int(token: str, low: int, high: int, what: str) -> int:
    value = _SMALL_INTS.get(token)
    if value is None:
        raise ProtocolError(f"{what} {token!r} must be 1-2 decimal digits")
    if not low <= value <= high:
        raise ProtocolError(f"{what} {value} outside [{low}, {high}]")
    return value


def _message_id(token: str) -> int:
    """A message id token: 1-5 decimal digits (leading zeros allowed)."""
    value = _SMALL_INTS.get(token)  # 1-2 digits: one dict lookup; longer: a digit check
    if value is not None:
        return value
    if len(token) <= _ID_DIGITS and token.isdigit() and token.isascii():
        return int(token)
    raise ProtocolError(f"message id {token!r} must be 1-{_ID_DIGITS} decimal digits")


def decode_request(line: bytes) -> Request:
    """Decode one request line (terminator optional).

    Raises
    ------
    ProtocolError
        Anything that is not a request of ``docs/protocol.md``; :class:`ChecksumError` for
        a checksum mismatch.
    """
    tokens, checksum = _split_line(line, _REQUEST_START)
    if len(tokens) < 3:
        raise ProtocolError(f"a request needs address, axis and message id, got {tokens}")
    return Request(
        _small_int(tokens[0], 0, 99, "address"),
        _small_int(tokens[1], 0, 9, "axis"),
        _message_id(tokens[2]),
        tokens[3] if len(tokens) > 3 else "",
        tuple(tokens[4:]),
        checksum,
    )


_OK = {"OK": True, "RJ": False}
_BUSY = {"BUSY": True, "IDLE": False}


def _choice(token: str, words: dict[str, bool]) -> bool:
    value = words.get(token)
    if value is None:
        raise ProtocolError(f"expected one of {sorted(words)}, got {token!r}")
    return value


def _decode_flags(token: str) -> tuple[str, ...]:
    if token == NO_FLAGS:
        return ()
    flags = tuple(token.split(","))
    if not FLAGS.issuperset(flags):
        raise ProtocolError(f"unknown warning flags {sorted(set(flags) - FLAGS)} in {token!r}")
    return flags


def decode_reply(line: bytes) -> Reply:
    """Decode one reply line (terminator optional).

    Raises
    ------
    ProtocolError
        Anything that is not a reply of ``docs/protocol.md``; :class:`ChecksumError` for a
        checksum mismatch.
    """
    tokens, checksum = _split_line(line, _REPLY_START)
    if len(tokens) < 6:
        raise ProtocolError(f"a reply needs address, axis, id, OK/RJ, BUSY/IDLE and flags, got {tokens}")
    ok = _choice(tokens[3], _OK)
    data = tuple(tokens[6:])
    if not ok and (not data or data[0] not in REASONS):
        raise ProtocolError(f"rejection without a known reason code: {tokens}")
    return Reply(
        _small_int(tokens[0], 0, 99, "address"),
        _small_int(tokens[1], 0, 9, "axis"),
        None if tokens[2] == NO_ID else _message_id(tokens[2]),
        ok,
        _choice(tokens[4], _BUSY),
        _decode_flags(tokens[5]),
        data,
        checksum,
    )


def parse_int(token: str, what: str = "value") -> int:
    """Parse a decimal integer data token (optional sign), else :class:`ProtocolError`."""
    if token.isdigit() and token.isascii() and len(token) <= 18:  # the common case
        return int(token)
    digits = token[1:] if token[:1] in ("-", "+") else token
    if not (digits.isascii() and digits.isdigit()) or len(digits) > 18:
        raise ProtocolError(f"{what} {token!r} is not a decimal integer")
    return int(token)


def parse_float(token: str, what: str = "value") -> float:
    """Parse a finite decimal float data token, else :class:`ProtocolError`."""
    try:
        value = float(token)
    except (ValueError, TypeError):
        raise ProtocolError(f"{what} {token!r} is not a decimal number") from None
    # float() also takes "1_0", " 1", "inf", "nan" and non-ASCII digits: refuse those
    if value - value != 0.0 or "_" in token or not token.isascii() or token.strip() != token:
        raise ProtocolError(f"{what} {token!r} is not a finite decimal number")
    return value


def parse_floats(text: str, what: str = "value") -> tuple[float, ...]:
    """Parse a comma-separated list of finite decimal floats (one check for the whole list)."""
    if not text.isascii() or "_" in text or " " in text or not text.isprintable():
        raise ProtocolError(f"{what} {text!r} is not a list of decimal numbers")
    try:
        values = tuple(map(float, text.split(",")))
    except ValueError:
        raise ProtocolError(f"{what} {text!r} is not a list of decimal numbers") from None
    if not all(map(math.isfinite, values)):
        raise ProtocolError(f"{what} {text!r} holds a non-finite number")
    return values


def format_float(value: float) -> str:
    """Format a float so that :func:`parse_float` gives back exactly the same value."""
    return repr(float(value))


def parse_fields(tokens: Sequence[str]) -> dict[str, str]:
    """Parse ``KEY=value`` data tokens (detector readings) into a dict.

    Raises
    ------
    ProtocolError
        A token without ``=``, an empty key, or a repeated key.
    """
    fields: dict[str, str] = {}
    for token in tokens:
        key, sep, value = token.partition("=")
        if not sep or not key or key in fields:
            raise ProtocolError(f"data token {token!r} is not a new KEY=value pair")
        fields[key] = value
    return fields
