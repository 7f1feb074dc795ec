"""Seeded fault injection for the mock firmware, configured per device.

Line faults act on the bytes of a link: a received request or a sent reply has one byte
corrupted (``corrupt``), a reply is dropped (``drop``), sent twice (``duplicate``) or sent
late (``delay``, by ``delay_s``).  Device faults act on the firmware: a transient refusal
``RJ AGAIN`` with nothing executed (``again``, drawn per command), a reset that forgets
homing and settings (``reset``, drawn per command), a stall or a limit-switch hit during a
move (``stall``, ``limit``, drawn per move), a saturated detector reading (``saturate``,
drawn per trigger).  Every probability is in [0, 1]; draws come from one
:class:`random.Random` seeded per device, so a run is reproducible.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, fields

from drivers.errors import DriverError

_PROBABILITIES = ("corrupt", "drop", "duplicate", "delay", "again", "reset", "stall", "limit", "saturate")


@dataclass
class FaultConfig:
    """Probabilities of each fault for one device (all 0 by default).

    Parameters
    ----------
    corrupt, drop, duplicate, delay : float
        Per line: corrupt one byte of a received request or a sent reply; drop, duplicate
        or delay a reply.
    again, reset, stall, limit, saturate : float
        Per command (again: answer ``RJ AGAIN`` without executing; reset), per move
        (stall, limit), per detector trigger (saturate).
    delay_s : float
        How late a delayed reply is sent, in wall seconds.
    duplicate_s : float
        How long after the original a duplicated reply follows, in wall seconds.
    seed : int
        Seed of this device's fault stream.
    """

    corrupt: float = 0.0
    drop: float = 0.0
    duplicate: float = 0.0
    delay: float = 0.0
    again: float = 0.0
    reset: float = 0.0
    stall: float = 0.0
    limit: float = 0.0
    saturate: float = 0.0
    delay_s: float = 0.05
    duplicate_s: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in _PROBABILITIES:
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
                raise DriverError(f"fault probability {name}={value!r} must be in [0, 1]")
        for name in ("delay_s", "duplicate_s"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not 0.0 <= value <= 10.0:
                raise DriverError(f"fault {name}={value!r} must be in [0, 10] seconds")

    @classmethod
    def from_dict(cls, spec: dict[str, float]) -> "FaultConfig":
        """Build from a plain dict, naming any unknown key."""
        known = {f.name for f in fields(cls)}
        unknown = set(spec) - known
        if unknown:
            raise DriverError(f"unknown fault keys {sorted(unknown)}; known: {sorted(known)}")
        return cls(**spec)


class FaultInjector:
    """Draws faults from a :class:`FaultConfig` with its own seeded generator.

    Parameters
    ----------
    config : FaultConfig
        The probabilities; may be replaced later with :meth:`configure`.
    """

    def __init__(self, config: FaultConfig | None = None) -> None:
        self.configure(config or FaultConfig())
        #: How many times each fault fired.
        self.counts = {name: 0 for name in _PROBABILITIES}

    def configure(self, config: FaultConfig) -> None:
        """Replace the probabilities and reseed the generator from ``config.seed``."""
        self.config = config
        self._rng = random.Random(config.seed)
        self._line_faults = any(getattr(config, n) > 0.0 for n in ("corrupt", "drop", "duplicate", "delay"))

    def fires(self, name: str) -> bool:
        """Draw whether fault ``name`` happens now (no draw when its probability is 0)."""
        p = getattr(self.config, name)
        if p <= 0.0:
            return False
        hit = p >= 1.0 or self._rng.random() < p
        if hit:
            self.counts[name] += 1
        return hit

    def corrupt(self, line: bytes) -> bytes:
        """Return ``line`` with one byte changed when ``corrupt`` fires, else unchanged."""
        if not self._line_faults or not line or not self.fires("corrupt"):
            return line
        index = self._rng.randrange(len(line))
        flipped = line[index] ^ (1 << self._rng.randrange(8))
        return line[:index] + bytes([flipped]) + line[index + 1 :]

    def outgoing(self, line: bytes) -> list[tuple[float, bytes]]:
        """The (delay in seconds, bytes) sends that a reply turns into."""
        if not self._line_faults:
            return [(0.0, line)]
        if self.fires("drop"):
            return []
        line = self.corrupt(line)
        delay = self.config.delay_s if self.fires("delay") else 0.0
        sends = [(delay, line)]
        if self.fires("duplicate"):
            sends.append((delay + self.config.duplicate_s, line))
        return sends
