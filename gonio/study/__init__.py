"""Studies: error against cost for every way of acquiring, storing and querying a BRDF.

Modules:

* :mod:`gonio.study.runner` - :func:`run_study`: runs a study's acquisitions (in this
  process, or one Dask task each), logs them as they finish, writes the artefacts;
* :mod:`gonio.study.sweep` - the sweep over acquisitions, codecs and interpolation
  methods, and the points it records;
* :mod:`gonio.study.distributed` - the Dask task of one acquisition, and the results as they
  finish;
* :mod:`gonio.study.log` - the log of finished acquisitions that an interrupted study
  resumes from;
* :mod:`gonio.study.acquire` - one simulated acquisition: a plan on the virtual instrument,
  gridded to a table;
* :mod:`gonio.study.spec` - the study spec, its presets, validation;
* :mod:`gonio.study.plots` - the artefacts (CSV, Markdown, Pareto plots); also
  ``python -m gonio.study.plots`` to compare studies.

Imports: ``sim`` and ``tables``, and of ``gonio`` :mod:`gonio.campaign` (the ``[plan]`` of a
campaign file and its gridding), :mod:`gonio.schedule`, :mod:`gonio.mockrig`,
:mod:`gonio.samples`, :mod:`gonio.scene`, :mod:`gonio.schema`, :mod:`gonio.messages`,
:mod:`gonio.poses`, :mod:`gonio.cluster` and :mod:`gonio.errors`.  Never :mod:`gonio.commands`.
This package re-exports the sweep's public names (matplotlib is imported only when artefacts
are written, Dask only when a study runs on it).
"""

from gonio.study.runner import run_study
from gonio.study.sweep import StudyResult, campaign_plan, codec_label, study_points, time_queries

__all__ = ["StudyResult", "run_study", "study_points", "campaign_plan", "codec_label", "time_queries"]
