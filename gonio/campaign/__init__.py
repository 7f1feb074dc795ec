"""Campaigns: the campaign file, its plan, the runner, the log, the summary.

Modules:

* :mod:`gonio.campaign.file` - the campaign file (TOML): schema, validation, :class:`Campaign`;
* :mod:`gonio.campaign.plan` - what a checked campaign measures and how readings become a table;
* :mod:`gonio.campaign.runner` - :func:`run_campaign`: the plan on the instrument, pause, resume;
* :mod:`gonio.campaign.log` - the measurement log: append as readings arrive, replay on resume;
* :mod:`gonio.campaign.summary` - the printed :class:`Summary` and the end-of-campaign steps;
* :mod:`gonio.campaign.warped` and :mod:`gonio.campaign.warped_finish` - the ``retro_ndf``
  and ``warped`` plan kinds: keys, checks, plan, and their end of campaign.

Imports: ``sim``, ``drivers`` and ``tables``, and of ``gonio`` the rooms a campaign is built
on (:mod:`gonio.instrument`, :mod:`gonio.mockrig`, :mod:`gonio.plans`, :mod:`gonio.schedule`,
:mod:`gonio.samples`, :mod:`gonio.scene`, :mod:`gonio.schema`, :mod:`gonio.messages`,
:mod:`gonio.poses`, :mod:`gonio.errors`).  Never :mod:`gonio.study` or :mod:`gonio.commands`,
which build on campaigns.  This package re-exports the runner's public names.
"""

from gonio.campaign.runner import (
    Connection, Paused, Session, Summary, connected, count_measures, operator_exchange, run_campaign, sigint_pauses,
)

__all__ = ["Summary", "Paused", "Connection", "run_campaign", "count_measures", "connected", "sigint_pauses", "Session",
           "operator_exchange"]
