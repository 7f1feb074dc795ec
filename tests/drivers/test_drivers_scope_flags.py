"""docs/protocol.md against the mock (issue 17, section 3): controller-wide commands answer on
axis 0 only, and FO marks every reading that overflowed its range, injected or not."""

from __future__ import annotations

import pytest

from drivers.protocol import Request, decode_reply, encode_request, parse_fields


@pytest.fixture()
def ask():
    from sim.brdf import Lambertian
    from sim.instrument import VirtualInstrument

    from drivers.mock import build_firmwares

    fws = {fw.address: fw for fw in build_firmwares(VirtualInstrument(Lambertian(0.5)))}
    ids = iter(range(1, 99))

    def send(address: int, axis: int, word: str, *args: str):
        line = fws[address].handle(encode_request(Request(address, axis, next(ids), word, args, False)))
        return decode_reply(line)

    return send


@pytest.mark.parametrize("words", [("get", "device.id"), ("warnings", "clear"), ("system", "reset")])
def test_controller_wide_commands_are_refused_on_an_axis(ask, words):
    """The mock answered `get device.id` and `warnings clear` on axis 1 and 2, and `system
    reset` on axis 1 reset the whole controller; the doc gives them axis 0 only."""
    ask(1, 0, "home")
    reply = ask(1, 1, *words)
    assert not reply.ok and reply.reason == "BADAXIS"
    assert "WR" not in ask(1, 0, "").flags and "WH" not in ask(1, 0, "").flags  # nothing was reset
    assert ask(1, 0, *words).ok
    assert ask(1, 2, "warnings").ok  # reading the flags stays per axis


def test_fo_marks_a_reading_that_overflowed_a_fixed_range(ask):
    """`CONF:RANG 9` at a bright pose gave F=OVER with flags `--`; FO came only with the fault."""
    ask(1, 0, "home")
    ask(3, 0, "OUTP", "ON")
    ask(3, 0, "SHUT", "OPEN")
    assert ask(2, 0, "CONF:RANG", "9").ok
    assert "FO" in ask(2, 0, "INIT").flags
    fetched = ask(2, 0, "FETC?")
    assert "FO" in fetched.flags and "OVER" in parse_fields(fetched.data)["F"]
    assert "FO" in ask(2, 0, "").flags
    ask(2, 0, "CONF:RANG", "AUTO")
    assert "FO" not in ask(2, 0, "INIT").flags  # the next clean reading clears it
    assert "OVER" not in parse_fields(ask(2, 0, "FETC?").data)["F"]
