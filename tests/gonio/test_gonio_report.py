"""``gonio report``: every section, the figures of ``gonio info``, embedded images, no external
URL, a table from an RGL file, damaged and foreign files, a study folder, headless Chromium."""

from __future__ import annotations

import base64
import html
import json
import pathlib
import re
import contextlib
import io
import struct
import subprocess
import zlib

import pytest

from gonio.cli import main
from gonio.report import ReportError, write_report, write_study_report
from gonio_campaign_helpers import watchdog  # noqa: F401

RGL = pathlib.Path(__file__).resolve().parents[3] / "shared" / "data" / "measured" / "rgl" / "paper_white_rgb.bsdf"
CHROMIUM = pathlib.Path("/usr/bin/chromium")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SECTIONS = ("Campaign facts", "Lobes", "Images", "Renders")


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The demo at its smallest size (2 cells per axis) and its report, through the command line."""
    out = tmp_path_factory.mktemp("demo")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert main(["demo", "--out", str(out), "--size", "2", "--no-progress"]) == 0
    command = printed.getvalue().splitlines()[-1].split(None, 1)[1]
    assert command == f"gonio report {out / 'demo.h5'} --out {out / 'demo_report.html'}"
    assert main(command.split()[1:]) == 0  # the command the demo printed
    return out / "demo.h5", out / "demo_report.html"


def images(page: str) -> list[bytes]:
    return [base64.b64decode(b) for b in re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)]


def png_size(data: bytes) -> tuple[int, int]:
    """Width and height from a PNG's IHDR chunk (checked by its CRC)."""
    assert data[:8] == PNG_MAGIC
    length, kind = struct.unpack(">I4s", data[8:16])
    assert kind == b"IHDR" and length == 13
    assert struct.unpack(">I", data[29:33])[0] == zlib.crc32(data[12:29])
    return struct.unpack(">II", data[16:24])


def check_self_contained(page: str) -> None:
    assert "http://" not in page and "https://" not in page
    text = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "data:", page)
    assert not re.search(r"//[A-Za-z0-9.-]+[./]", text)  # no protocol-relative (or any other) URL
    for attr in re.findall(r'(?:src|href)="([^"]*)"', page):
        assert attr.startswith(("data:image/png;base64,", "#")), attr[:60]
    found = images(page)
    assert found and all(min(png_size(b)) > 10 for b in found)


def fact_rows(page: str) -> list[tuple[str, str]]:
    return [(html.unescape(k), html.unescape(v)) for k, v in re.findall(r"<tr><td>(.*?)</td><td>(.*?)</td></tr>", page)]


def test_campaign_page_has_every_section_and_the_figures_of_gonio_info(demo, capsys):
    h5, out = demo
    capsys.readouterr()
    assert main(["info", str(h5)]) == 0
    info = capsys.readouterr().out.splitlines()
    page = out.read_text()
    for name in SECTIONS:
        assert f"<h2>{name}</h2>" in page
    rows = fact_rows(page)
    assert [" ".join(f"{k} {v}".split()) for k, v in rows[:len(info)]] == [" ".join(line.split()) for line in info]
    added = dict(rows[len(info):])
    assert added["plan kind"] == "half_diff"
    for key in ("wall time", "motion time", "cells measured/filled"):
        assert re.match(r"\d", added[key]), key
    assert "cosine-weighted relative RMSE" in added["error vs sample"] and "%" in added["error vs sample"]
    assert "θh x θd slice at" in page and "hemisphere seen from the incident direction" in page
    assert "relative error" in page and "1/sr" in page
    check_self_contained(page)


def test_a_table_read_from_an_rgl_file_gets_a_page(tmp_path):
    import tables
    from tables.formats.rgl import read_rgl
    from tables.param import layout_for
    from tables.table import Table

    brdf = read_rgl(RGL)
    tables.save(tmp_path / "paper.h5", {"paper": Table.from_brdf(brdf, layout_for(brdf, 4, 4, 4), name="paper")})
    out = write_report(tmp_path / "paper.h5", tmp_path / "paper.html", json.dumps({"rgl": str(RGL)}))
    page = out.read_text()
    for name in SECTIONS:
        assert f"<h2>{name}</h2>" in page
    assert "log none (a table file)" in [" ".join(" ".join(r).split()) for r in fact_rows(page)]
    assert "Truth: --truth" in page and "%" in dict(fact_rows(page))["error vs sample"]
    assert 'data-for="slices"' in page  # halfdiff3u: θh x θd slices too
    check_self_contained(page)


@pytest.mark.parametrize("damage", ["truncated", "foreign", "text"])
def test_a_damaged_or_foreign_file_is_a_clear_error_and_writes_nothing(demo, tmp_path, damage, capsys):
    h5, _ = demo
    bad = tmp_path / ("bad.txt" if damage == "text" else "bad.h5")
    if damage == "truncated":
        bad.write_bytes(h5.read_bytes()[: h5.stat().st_size // 3])
    else:
        bad.write_text("not an HDF5 file\n")
    out = tmp_path / "page.html"
    with pytest.raises(ReportError, match=re.escape(str(bad))):
        write_report(bad, out)
    assert main(["report", str(bad), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert str(bad) in err and "cannot report on it" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == [bad.name]  # no page, no temporary file


def test_bad_truth_is_a_usage_error(demo, tmp_path, capsys):
    h5, _ = demo
    assert main(["report", str(h5), "--out", str(tmp_path / "p.html"), "--truth", "{not json"]) == 2
    assert "--truth" in capsys.readouterr().err and not (tmp_path / "p.html").exists()
    assert main(["report", str(h5), "--out", str(tmp_path / "p.html"), "--truth", '{"model": "toaster"}']) == 2
    assert "--truth: " in capsys.readouterr().err and not (tmp_path / "p.html").exists()
    size = h5.stat().st_size
    assert main(["report", str(h5), "--out", str(h5)]) == 2  # never over the file itself
    assert "is the file to report on" in capsys.readouterr().err and h5.stat().st_size == size


def test_a_study_folder_gets_its_pareto_page(tmp_path):
    from gonio.study import run_study
    from gonio_study_helpers import tiny_spec

    run_study(tiny_spec(tmp_path))
    page = (tmp_path / "report.html").read_text()  # written by gonio study itself
    assert "Cost: Pareto plots" in page and len(images(page)) == 2
    check_self_contained(page)
    again = write_study_report(tmp_path, tmp_path / "again.html").read_text()
    assert again == page


@pytest.mark.skipif(not CHROMIUM.exists(), reason="headless browser check needs /usr/bin/chromium "
                                                  "(Debian package chromium); it is not installed")
def test_the_page_renders_in_headless_chromium_without_javascript_errors(demo, tmp_path):
    _, page = demo
    shot = tmp_path / "shot.png"
    base = [str(CHROMIUM), "--headless=new", "--no-sandbox", "--disable-gpu", f"--user-data-dir={tmp_path / 'p'}"]
    subprocess.run(base + [f"--screenshot={shot}", "--window-size=1200,2000", page.as_uri()],
                   capture_output=True, timeout=120, check=True)
    data = shot.read_bytes()
    assert png_size(data) == (1200, 2000)
    assert len(set(_rows(data))) > 10  # not one colour: many distinct pixel rows
    dom = subprocess.run(base + ["--enable-logging=stderr", "--v=0", "--dump-dom", page.as_uri()],
                         capture_output=True, text=True, timeout=120, check=True)
    console = [line for line in dom.stderr.splitlines() if ":CONSOLE" in line]
    assert not [line for line in console if "Uncaught" in line or "Error" in line], console
    assert "hidden" in dom.stdout and 'data-for="hemis"' in dom.stdout  # the selector script ran


def _rows(png: bytes) -> list[bytes]:
    """The decompressed scanlines of an 8-bit PNG (filter bytes included), enough to tell
    a blank image (every row the same) from a page."""
    pos, idat = 8, b""
    while pos < len(png):
        length, kind = struct.unpack(">I4s", png[pos:pos + 8])
        if kind == b"IDAT":
            idat += png[pos + 8:pos + 8 + length]
        pos += 12 + length
    width, _ = png_size(png)
    channels = {2: 3, 6: 4, 0: 1}[png[25]]
    raw = zlib.decompress(idat)
    stride = 1 + width * channels
    return [raw[k:k + stride] for k in range(0, len(raw), stride)]


def test_chromium_detects_a_javascript_error(tmp_path):
    """The console check above sees an error when there is one (else it would prove nothing)."""
    if not CHROMIUM.exists():
        pytest.skip("needs /usr/bin/chromium (Debian package chromium); it is not installed")
    bad = tmp_path / "bad.html"
    bad.write_text("<html><body>x<script>nosuchfunction();</script></body></html>")
    run = subprocess.run([str(CHROMIUM), "--headless=new", "--no-sandbox", "--disable-gpu",
                          f"--user-data-dir={tmp_path / 'p'}", "--enable-logging=stderr", "--v=0", "--dump-dom",
                          bad.as_uri()], capture_output=True, text=True, timeout=120, check=True)
    assert any(":CONSOLE" in line and "Uncaught" in line for line in run.stderr.splitlines())


def test_a_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ReportError, match="missing.h5: cannot report on it: no such file"):
        write_report(tmp_path / "missing.h5", tmp_path / "p.html")
    assert not (tmp_path / "p.html").exists()
