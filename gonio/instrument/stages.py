"""The four axes: the motion controller, homing, moves, and the pose the stages were sent to."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from drivers import AXES, MotionController
from drivers import errors as derr
from gonio.errors import UnreachablePoseError
from gonio.poses import Pose


class Stages:
    """The light-source and detector θ/φ stages behind one motion controller.

    Parameters
    ----------
    motion : MotionController
        The connected driver.

    Attributes
    ----------
    pose : Pose or None
        The pose of the last completed move (None before the first).
    """

    def __init__(self, motion: MotionController) -> None:
        self.motion = motion
        self.pose: Pose | None = None

    def home(self) -> None:
        """Clear latched motion faults and home all four axes (blocks until done)."""
        self.motion.clear_warnings()
        self.motion.home()

    def reset(self) -> None:
        """Reset the controller (after a driver fault) and home again."""
        self.motion.reset()
        self.home()

    def move(self, pose: Sequence[float]) -> None:
        """Move the four axes to ``pose`` (θi, φi, θo, φo, rad) and wait until settled.

        Raises
        ------
        UnreachablePoseError
            The controller refused the pose as out of range (``BADDATA``).
        """
        try:
            self.motion.move_to(dict(zip(AXES, (float(x) for x in pose))))
            self.pose = Pose.of(pose)
        except derr.RejectedError as exc:
            if exc.reason == "BADDATA":
                raise UnreachablePoseError(f"pose {tuple(np.degrees(pose).round(3))} deg refused: {exc}") from exc
            raise


__all__ = ["Stages"]
