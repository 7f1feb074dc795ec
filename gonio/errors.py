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


class CampaignFileError(UsageError):
    """A campaign file is malformed; ``problems`` lists every one with its dotted key path.

    Parameters
    ----------
    path : str
        The campaign file.
    problems : list of str
        ``"campaign.plan.n_theta_h: must be >= 1; got 0"`` and so on.
    """

    def __init__(self, path: str, problems: list[str]) -> None:
        self.path = str(path)
        self.problems = list(problems)
        lines = "\n".join(f"  {p}" for p in self.problems)
        super().__init__(f"{self.path}: {len(self.problems)} problem(s):\n{lines}")


class InstrumentError(GonioError):
    """The instrument could not do what was asked, even after the facade's recovery steps."""


class UnreachablePoseError(InstrumentError):
    """The instrument refused a pose as unreachable (a blind pose the plan did not know of)."""


class CampaignError(GonioError):
    """A campaign cannot run or resume (existing output, changed campaign file, ...)."""


class NothingMeasuredError(CampaignError):
    """A campaign ended without one usable reading (every pose blind or refused): no table."""


class NDFRecoveryError(PlanError):
    """The microfacet NDF cannot be recovered from the retro-reflection readings (no usable
    reading, or the power iteration did not converge within its iterations)."""


class NoLobeError(PlanError):
    """A warped plan was asked of a sample without a usable specular lobe (a flat NDF, e.g.
    a diffuse sample): the warp would only crowd readings where nothing varies."""


class BudgetError(PlanError):
    """The instrument-time budget is smaller than the plan's coarsest pass needs."""
