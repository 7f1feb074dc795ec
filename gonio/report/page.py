"""The report page: plain HTML and CSS, every image a ``data:`` URL, a few lines of JavaScript.

:func:`write_report` reads a campaign or table file (:mod:`gonio.report.facts`), draws its
figures (:mod:`gonio.report.figures`) and writes the page under a temporary name beside
``out`` before renaming it into place (:func:`tables.atomic.replace`): ``out`` is the whole
page or is not written at all.  A file the readers cannot read raises :class:`ReportError`.
:func:`write_study_report` does the same for a ``gonio study`` folder (its Pareto plots).
"""

from __future__ import annotations

import base64
import html
import os
import pathlib
from typing import Iterable

from gonio.errors import GonioError

#: The selector script: each <select data-for=ID> shows the one <img> of figure ID it names.
SCRIPT = """
document.querySelectorAll('select[data-for]').forEach(function (sel) {
  function show() {
    document.querySelectorAll('#' + sel.dataset.for + ' img').forEach(function (img, k) {
      img.hidden = String(k) !== sel.value;
    });
  }
  sel.addEventListener('change', show);
  show();
});
"""

STYLE = """
body { font-family: sans-serif; margin: 1.5em; max-width: 1150px; color: #222; }
h1 { font-size: 1.4em; } h2 { border-bottom: 1px solid #bbb; margin-top: 1.6em; }
table.facts td { padding: 0.1em 0.8em 0.1em 0; vertical-align: top; font-family: monospace; }
table.facts td:first-child { white-space: nowrap; color: #555; }
.row { display: flex; flex-wrap: wrap; gap: 0.6em; } img { max-width: 100%; }
.lobes img { width: 24%; } nav a { margin-right: 1em; } .note { color: #555; font-size: 0.9em; }
"""


class ReportError(GonioError):
    """A file could not be reported on: ``path`` is damaged, foreign or holds no table.

    Parameters
    ----------
    path : str
        The file.
    problem : str
        What is wrong with it.
    """

    def __init__(self, path: str, problem: str) -> None:
        self.path, self.problem = str(path), problem
        super().__init__(f"{self.path}: cannot report on it: {problem}")


def _img(b64: str, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{b64}">'


def _selectable(fig_id: str, items: list[tuple[str, str]], what: str) -> str:
    """A <select> over ``items`` (label, PNG), one image shown at a time."""
    options = "".join(f'<option value="{k}">{html.escape(label)}</option>' for k, (label, _) in enumerate(items))
    imgs = "".join(_img(b64, label) for label, b64 in items)
    return (f'<p><label>{html.escape(what)}: <select data-for="{fig_id}">{options}</select></label></p>'
            f'<div id="{fig_id}" class="figure">{imgs}</div>')


def _facts_table(rows: Iterable[tuple[str, str]]) -> str:
    body = "".join(f"<tr><td>{html.escape(k)}</td><td>{html.escape(v)}</td></tr>" for k, v in rows)
    return f'<table class="facts">{body}</table>'


def info_rows(lines: list[str]) -> list[tuple[str, str]]:
    """``gonio info`` lines as (key, value): the key is the line's first 16 columns."""
    return [(line[:16].strip(), line[16:].strip()) for line in lines]


def _page(title: str, sections: list[tuple[str, str, str]]) -> str:
    nav = "".join(f'<a href="#{sid}">{html.escape(name)}</a>' for sid, name, _ in sections)
    body = "".join(f'<section id="{sid}"><h2>{html.escape(name)}</h2>{content}</section>'
                   for sid, name, content in sections)
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
            f"<style>{STYLE}</style></head><body><h1>{html.escape(title)}</h1><nav>{nav}</nav>{body}"
            f"<script>{SCRIPT}</script></body></html>\n")


def write_atomic(out: str | os.PathLike, text: str) -> pathlib.Path:
    """Write ``text`` to ``out`` through a temporary file beside it and a rename."""
    from tables.atomic import replace, temp_name

    out = pathlib.Path(out)
    tmp = temp_name(str(out), "report")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
        replace(tmp, str(out))
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return out


def build_page(path: str, truth: str | None = None) -> str:
    """The report page of a campaign or table file, as text.

    Raises
    ------
    ReportError
        The file is missing, damaged, not HDF5 or of an unknown kind.
    UsageError
        ``truth`` is not a sample spec.  (A file that holds no BRDF table, such as a
        ``retro_ndf`` campaign's, gets a page of its facts.)
    """
    from gonio.errors import UsageError
    from gonio.report import facts as facts_mod
    from gonio.report import figures
    from tables.errors import TableError

    if not os.path.exists(path):
        raise ReportError(path, "no such file")
    try:
        facts = facts_mod.load(path, truth)
    except UsageError:
        raise
    except (TableError, GonioError, OSError, ValueError, KeyError) as exc:
        raise ReportError(path, f"{type(exc).__name__}: {exc}") from exc
    table, truth_brdf = facts.table, facts.truth
    truth_note = f"<p class='note'>Truth: {html.escape(facts.truth_label)}.</p>"
    facts_html = ("<p class='note'>The lines of <code>gonio info</code>:</p>" + _facts_table(info_rows(facts.info))
                  + "<p class='note'>And what the report adds:</p>" + _facts_table(facts.rows) + truth_note)
    if table is None:
        none = "<p class='note'>Nothing to draw: the file holds no BRDF table.</p>"
        return _page(f"gonio report: {os.path.basename(path)}",
                     [("campaign", "Campaign facts", facts_html), ("lobes", "Lobes", none),
                      ("images", "Images", none), ("renders", "Renders", none)])
    lobes = "".join(_img(b64, f"lobe at θi = {deg:g}°")
                    for deg, b64 in zip(figures.THETA_I_DEG, figures.lobes(table, truth_brdf, facts.readings)))
    slices = figures.halfdiff_slices(table)
    images = (_selectable("slices", slices, "θh x θd slice at") if slices else
              f"<p class='note'>No θh x θd slice: the table's layout is "
              f"{html.escape(str(getattr(getattr(table, 'param', None), 'kind', type(table).__name__)))}.</p>")
    images = (f"<div class='row'><div>{images}</div><div>"
              f"{_selectable('hemis', figures.hemispheres(table), 'hemisphere seen from the incident direction')}"
              "</div></div>")
    panels = "table, truth and their relative error |table - truth| / truth" if truth_brdf is not None else \
        "table (no truth known: no error image)"
    renders = "".join(f"<figure>{_img(b64, label)}<figcaption>{html.escape(label)}: {panels}</figcaption></figure>"
                      for label, b64 in figures.renders(table, truth_brdf))
    sections = [
        ("campaign", "Campaign facts", facts_html),
        ("lobes", "Lobes",
         f"<p class='note'>f_r·cosθo (1/sr) in the plane of incidence of table {html.escape(facts.table_name)} "
         "(mean over channels). The light is on the left (θo > 0, φo = 0°); the mirror direction is on the "
         "right (θo < 0 is φo = 180°).</p>"
         f"<div class='row lobes'>{lobes}</div>"),
        ("images", "Images", images),
        ("renders", "Renders",
         "<p class='note'>A unit sphere seen from +z under a point light at (2, 2, 3) and under the procedural "
         "sky of tables.render.default_environment; table and truth share one exposure.</p>" + renders),
    ]
    return _page(f"gonio report: {os.path.basename(path)}", sections)


def write_report(path: str | os.PathLike, out: str | os.PathLike | None = None,
                 truth: str | None = None) -> pathlib.Path:
    """Write the report of ``path`` to ``out`` (default: ``<path stem>_report.html`` beside it).

    A folder holding ``study.csv`` gets its study page (:func:`write_study_report`).
    """
    p = os.fspath(path)
    if os.path.isdir(p):
        if not os.path.exists(os.path.join(p, "study.csv")):
            raise ReportError(p, "a folder, but not a gonio study folder (no study.csv)")
        return write_study_report(pathlib.Path(p), out)
    target = out if out is not None else os.path.splitext(p)[0] + "_report.html"
    if os.path.exists(target) and os.path.exists(p) and os.path.samefile(target, p):
        from gonio.errors import UsageError

        raise UsageError(f"--out {target}: is the file to report on; name another file")
    return write_atomic(target, build_page(p, truth))


def write_study_report(folder: pathlib.Path, out: str | os.PathLike | None = None) -> pathlib.Path:
    """``report.html`` of a ``gonio study`` folder: its Pareto plots and its Markdown table."""
    folder = pathlib.Path(folder)
    figs = []
    for name in ("error_vs_instrument_time.png", "error_vs_bytes.png"):
        if (folder / name).exists():
            figs.append(_img(base64.b64encode((folder / name).read_bytes()).decode("ascii"), name))
    md = folder / "study.md"
    table = f"<pre>{html.escape(md.read_text())}</pre>" if md.exists() else ""
    page = _page(f"gonio study report: {folder.name}",
                 [("cost", "Cost: Pareto plots", f"<div class='row'>{''.join(figs)}</div>"),
                  ("study", "Study table", table)])
    return write_atomic(out if out is not None else folder / "report.html", page)
