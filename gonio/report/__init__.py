"""``gonio report``: one self-contained HTML page per campaign file, table file or study folder.

* :mod:`gonio.report.facts`: what the file holds and cost (the lines of ``gonio info``, wall
  and motion time, cells measured and filled) and the table's error against the sample.
* :mod:`gonio.report.figures`: the matplotlib figures (lobes, θh x θd slices, hemispheres,
  sphere renders, a study's Pareto plots) as base64 PNG.
* :mod:`gonio.report.page`: the HTML (plain HTML/CSS, a few lines of JavaScript for the
  selectors, no external URL) and its atomic write.
"""

from __future__ import annotations

from gonio.report.page import ReportError, write_report, write_study_report

__all__ = ["ReportError", "write_report", "write_study_report"]
