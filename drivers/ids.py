"""Message ids of one device: issued in turn, and quarantined after each use.

A reply is matched to its request by message id (``docs/protocol.md``, "Message ids"), so
an id must not come back into use while a reply to its previous use may still arrive:
a late or duplicated reply would then carry the id of the request outstanding and be
taken for its answer.  :class:`MessageIds` therefore never issues an id again until
``quarantine_s`` seconds have passed since it was last sent, waiting (at most
``quarantine_s``) when ids are used faster than ``count`` per ``quarantine_s``.

Waiting is not quite enough on its own: a stale reply may have reached the host while the
port sat idle and still be unread when its id is sent again.  So :meth:`MessageIds.take`
also says when input that arrived before the id's quarantine ended may be unread; the
caller then discards pending input before sending (the port holds no reply to anything
else, since there is one outstanding request per port).  Together: provided the link
never holds a reply longer than ``quarantine_s`` (from the request being sent to the reply
reaching the host), a reply whose id matches answers the request outstanding.
"""

from __future__ import annotations

import math
import time
from array import array
from typing import Callable

from drivers.errors import DriverError
from drivers.protocol import MAX_ID

#: Size of the id space of the wire protocol (ids 0-99999).
ID_COUNT = MAX_ID + 1
#: Default quarantine (s): above the longest the mock's faults hold a reply (a delayed
#: reply's duplicate, ``delay_s + duplicate_s`` <= 20 s), with room for a slow link.
ID_QUARANTINE_S = 30.0


class MessageIds:
    """Issue the message ids 0, 1, ..., ``count - 1``, 0, ... with a reuse quarantine.

    Parameters
    ----------
    quarantine_s : float
        Seconds an id stays out of use after it was last sent (0 turns the quarantine off).
    count : int
        Size of the id space; the protocol's :data:`ID_COUNT` except in tests.
    clock, sleep : callable
        Monotonic clock and sleep, in seconds (replaceable in tests).

    Attributes
    ----------
    waits : int
        How many times :meth:`take` waited for an id to leave quarantine.
    waited_s : float
        Total time spent waiting, seconds.
    """

    def __init__(
        self,
        quarantine_s: float = ID_QUARANTINE_S,
        count: int = ID_COUNT,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        number = isinstance(quarantine_s, (int, float)) and not isinstance(quarantine_s, bool)
        if not number or not 0 <= quarantine_s < math.inf:
            raise DriverError(f"id quarantine {quarantine_s!r} must be a finite number of seconds >= 0")
        if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= ID_COUNT:
            raise DriverError(f"id count {count!r} must be an integer in [1, {ID_COUNT}]")
        self.quarantine_s = float(quarantine_s)
        self.count = count
        self._clock = clock
        self._sleep = sleep
        self._sent_at = array("d", [-math.inf]) * count
        self._next = 0
        self._drained_at = -math.inf
        self.waits = 0
        self.waited_s = 0.0

    def take(self) -> tuple[int, bool]:
        """The next id, once out of quarantine, and whether pending input must be discarded.

        Returns
        -------
        msg_id : int
            The id to send.
        flush : bool
            True when a line that arrived before the id's quarantine ended may still be
            unread: the caller discards pending input before sending.
        """
        msg_id = self._next
        free_at = self._sent_at[msg_id] + self.quarantine_s
        self._wait_until(free_at)
        self._next = msg_id + 1 if msg_id + 1 < self.count else 0
        return msg_id, self._drained_at < free_at

    def sent(self, msg_id: int) -> None:
        """Record that ``msg_id`` has just been written (call after the write)."""
        self._sent_at[msg_id] = self._clock()

    def drained(self, since: float) -> None:
        """Record that every line that reached the host before ``since`` was read or discarded."""
        if since > self._drained_at:
            self._drained_at = since

    def now(self) -> float:
        """The clock the quarantine is kept with."""
        return self._clock()

    def _wait_until(self, free_at: float) -> None:
        now = self._clock()
        if now >= free_at:
            return
        self.waits += 1
        start = now
        while now < free_at:
            self._sleep(free_at - now)
            now = self._clock()
        self.waited_s += now - start
