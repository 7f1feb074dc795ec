"""Exceptions of the acquisition layer; all derive from :class:`GonioError` (a RuntimeError)."""

from __future__ import annotations


class GonioError(RuntimeError):
    """Root of every error raised by the :mod:`gonio` package."""


class UsageError(GonioError):
    """The command line or a campaign file is malformed (exit status 2)."""


class PlanError(GonioError, ValueError):
    """A plan, grid or schedule argument is out of range; the message names it and the range."""


class SceneError(PlanError):
    """A scene table is malformed; ``problems`` lists every one with its dotted key path.

    Parameters
    ----------
    problems : list of str
        ``"scene.lights[0].position: must be a list of 3 numbers; got ..."`` and so on.
    """

    def __init__(self, problems: list[str]) -> None:
        self.problems = list(problems)
        super().__init__("; ".join(self.problems))
