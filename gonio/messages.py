"""The messages a plan yields to the campaign runner (the bluesky ``Msg`` anchor).

A plan is a generator.  The runner drives it with::

    gen = plan(...)
    msg = next(gen)
    while True:
        reply = execute(msg)          # None for every message except Measure
        try:
            msg = gen.send(reply)
        except StopIteration:
            break

and sends back, for a :class:`Measure`, the reading: an array-like of the channel values
(1/sr, shape ``(C,)``) or any object with such a ``value`` attribute (e.g. a
``sim.instrument`` ``Reading``); for every other message it sends ``None`` (the reply is
ignored; ``None`` for a ``Measure`` is a dry run, recorded as an unknown value).  Messages are frozen dataclasses with plain-float fields, so a plan is testable as
``list(plan(...)) == expected``.  Resuming replays the logged readings: the runner sends the
recorded reading for the ``Measure`` with the same :attr:`Measure.index` instead of measuring.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Union

import numpy as np
from numpy.typing import NDArray

from gonio.errors import PlanError
from gonio.poses import Pose


@dataclass(frozen=True, slots=True)
class Move:
    """Move the four stages to ``pose`` (concurrent axes, waits until settled)."""

    pose: Pose


@dataclass(frozen=True, slots=True)
class Measure:
    """Take a reading at ``pose`` (the stages are already there); the runner sends it back.

    Attributes
    ----------
    pose : Pose
        The pose the reading belongs to (the last :class:`Move`).
    index : int
        Sequence number of this measurement in the plan, from 0: the key under which the
        runner logs the reading and finds it again on resume.
    """

    pose: Pose
    index: int


@dataclass(frozen=True, slots=True)
class Calibrate:
    """Measure the reference standard (detector gain / lamp monitor ratio) before going on."""

    reference: str = "reference"


@dataclass(frozen=True, slots=True)
class Checkpoint:
    """End of a batch: the runner flushes its log; nothing before it is measured again.

    Attributes
    ----------
    batch : int
        Batch number, from 0.
    measured : int
        Number of :class:`Measure` messages yielded so far (the next ``Measure.index``).
    """

    batch: int
    measured: int


@dataclass(frozen=True, slots=True)
class Blind:
    """A planned pose the instrument cannot take; it is skipped (no motion) and recorded.

    Attributes
    ----------
    pose : Pose
    reason : str
        One of ``sim.instrument``'s blind reasons (``"arm_collision"``, ...).
    """

    pose: Pose
    reason: str


Message = Union[Move, Measure, Calibrate, Checkpoint, Blind]


def reading_value(reading: Any, index: int | None = None) -> NDArray[np.float64]:
    """The channel values ``(C,)`` (1/sr) of a reading sent back for a :class:`Measure`.

    ``None`` (what ``list(plan)`` or ``next(gen)`` sends: a dry run) gives ``[nan]``, an
    unknown value: plans still yield every message, adaptive ones refine nothing.

    Raises
    ------
    PlanError
        If the values are not a finite 0-d or 1-d array.
    """
    where = f"reading for Measure index {index}" if index is not None else "reading"
    if reading is None:
        return np.array([np.nan])
    value = np.atleast_1d(np.asarray(getattr(reading, "value", reading), dtype=np.float64))
    if value.ndim != 1 or not np.all(np.isfinite(value)):
        raise PlanError(f"{where} must be finite channel values of shape (C,); got {value!r}")
    return value


__all__ = ["Move", "Measure", "Calibrate", "Checkpoint", "Blind", "Message", "reading_value"]
