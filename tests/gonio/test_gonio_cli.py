"""The ``gonio`` command line: help, exit statuses, the demo, run/info/query/export, examples."""

from __future__ import annotations

import os
import pathlib
import runpy
import shutil
import subprocess
import sys

import numpy as np
import pytest

from gonio.cli import COMMAND_MODULES, main
from gonio_campaign_helpers import watchdog  # noqa: F401

EXAMPLES = pathlib.Path(__file__).resolve().parents[2] / "examples"


@pytest.mark.parametrize("command", ["demo", "run", "info", "query", "export"])
def test_every_command_has_help(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    assert f"usage: gonio {command}" in capsys.readouterr().out


def test_commands_are_registered(capsys):
    assert {"demo", "run", "info", "query", "export"} <= set(COMMAND_MODULES)
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert all(name in out for name in ("demo", "run", "info", "query", "export"))


def test_demo_writes_table_preview_and_summary(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--size", "3", "--no-progress"]) == 0
    out = capsys.readouterr().out
    for word in ("readings", "blind skipped", "instrument time", "wall time", "file size", "error vs truth"):
        assert word in out
    assert (tmp_path / "demo.h5").stat().st_size > 0
    from tables.exr import read_exr

    channels, attrs = read_exr(tmp_path / "demo_preview.exr")
    assert attrs["kind"] == "preview" and all(np.all(np.isfinite(v)) for v in channels.values())
    assert sorted(channels) == ["B", "G", "R", "coverage"]  # RGB gold, read one filter-wheel channel at a time
    assert f"preview         {tmp_path / 'demo_preview.exr'} (" in out
    assert main(["demo", "--out", str(tmp_path), "--size", "1"]) == 2
    assert main(["demo", "--out", str(tmp_path / "missing" / "deeper"), "--size", "3"]) == 2  # no parent
    (tmp_path / "a-file").write_text("x")
    assert main(["demo", "--out", str(tmp_path / "a-file"), "--size", "3"]) == 2


def test_demo_makes_its_output_folder(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "new"), "--size", "2", "--no-progress"]) == 0
    assert (tmp_path / "new" / "demo.h5").stat().st_size > 0


def test_run_info_query_export_on_an_example(tmp_path, capsys):
    toml = tmp_path / "grid_reduced.toml"
    shutil.copy(EXAMPLES / "grid_reduced.toml", toml)
    assert main(["run", str(toml), "--no-progress"]) == 0
    h5 = tmp_path / "grid_reduced.h5"
    assert "readings" in capsys.readouterr().out
    assert main(["run", str(toml), "--no-progress"]) == 1  # exists: needs --resume
    assert "--resume" in capsys.readouterr().err
    assert main(["info", str(h5)]) == 0
    info = capsys.readouterr().out
    assert "spherical4" in info and "readings" in info
    assert main(["query", str(h5), "--wi-deg", "33.75,0", "--wo-deg", "33.75,180"]) == 0
    out = capsys.readouterr().out
    value = float(out.split(":")[1].split()[0])
    assert "nearest measured node:" in out and "interpolated from" in out
    from gonio.campaign.file import load_campaign
    from sim.geometry import spherical_to_cartesian

    truth = load_campaign(toml).sample.eval(spherical_to_cartesian(np.radians(33.75), 0.0),
                                            spherical_to_cartesian(np.radians(33.75), np.pi))[0]
    assert value == pytest.approx(truth, rel=0.02)
    assert main(["export", str(h5), str(tmp_path / "p.exr")]) == 0
    assert main(["export", str(h5), str(tmp_path / "h.exr"), "--kind", "hemisphere", "--wi-deg", "20,0"]) == 0
    assert (tmp_path / "p.exr").exists() and (tmp_path / "h.exr").exists()
    assert main(["query", str(h5), "--wi-deg", "95,0", "--wo-deg", "0,0"]) == 2
    assert main(["query", str(h5), "--wi-deg", "10,0", "--wo-deg", "0,0", "--table", "nope"]) == 2
    assert main(["info", str(tmp_path / "missing.h5")]) == 1
    assert main(["run", str(toml), "--resume", "--no-progress"]) == 0  # everything replayed, re-gridded
    assert "replayed from the log" in capsys.readouterr().out


BAD = """
seed = -1
[sample]
model = "microfacet"
distribution = "ggx"
alpha = -0.5
[plan]
kind = "half_diff"
n_theta_h = 0
n_phi_d = "many"
colour = "red"
[detector]
integration_time_s = -1.0
gain_range = "maximum"
[instrument.mock]
faults = { motion = { drop = 2.0 }, toaster = { drop = 0.1 } }
[output]
param = "halfdiff3"
shape = [4, 4]
"""


def test_bad_campaign_file_lists_every_problem_exits_2_writes_nothing(tmp_path, capsys):
    toml = tmp_path / "bad.toml"
    toml.write_text(BAD)
    before = sorted(os.listdir(tmp_path))
    assert main(["run", str(toml)]) == 2
    err = capsys.readouterr().err
    assert "campaign.sample: alpha must lie in" in err
    for path in ("campaign.seed", "campaign.plan.n_theta_h", "campaign.plan.n_phi_d",
                 "campaign.plan.colour", "campaign.detector.integration_time_s", "campaign.detector.gain_range",
                 "campaign.instrument.mock.faults.motion", "campaign.instrument.mock.faults.toaster",
                 "campaign.output.file", "campaign.output.shape"):
        assert path in err, f"{path} not reported:\n{err}"
    assert sorted(os.listdir(tmp_path)) == before
    toml.write_text("[plan\nkind=")
    assert main(["run", str(toml)]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    assert main(["run", str(tmp_path / "absent.toml")]) == 2


@pytest.mark.parametrize("path", sorted(EXAMPLES.glob("*.toml")), ids=lambda p: p.name)
def test_every_example_campaign_passes_the_schema(path, capsys):
    assert main(["run", "--check", str(path)]) == 0


def test_example_api_script_runs(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["run_campaign.py", str(tmp_path)])
    with pytest.raises(SystemExit) as exc:
        runpy.run_path(str(EXAMPLES / "run_campaign.py"), run_name="__main__")
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "error vs truth" in out and "f_r at the 30/30 mirror pose" in out


MOCK_EXAMPLES = [p for p in sorted(EXAMPLES.glob("*.toml")) if "ports" not in p.read_text()]


@pytest.mark.parametrize("path", MOCK_EXAMPLES, ids=lambda p: p.name)
def test_every_mock_example_runs_end_to_end(path, tmp_path, capsys):
    toml = tmp_path / path.name
    shutil.copy(path, toml)
    assert main(["run", str(toml), "--no-progress"]) == 0
    out = capsys.readouterr().out
    group = next(g for g in ("tables", "warped", "ndf", "refined") if f"/{g}/measured: " in out)
    valid = int(out.split(f"/{group}/measured: ")[1].split()[0])
    assert valid > 0 and "error vs truth" in out
    command = out.splitlines()[-1].split(None, 1)[1]  # the report command gonio run printed
    assert command == f"gonio report {tmp_path / path.with_suffix('.h5').name}"
    assert main(command.split()[1:]) == 0
    assert "<h2>Renders</h2>" in (tmp_path / f"{path.stem}_report.html").read_text()


def test_the_pearlescent_render_example_shows_the_colour_shift(tmp_path):
    out = subprocess.run([sys.executable, str(EXAMPLES / "render_pearlescent.py"), str(tmp_path), "--size", "48"],
                         capture_output=True, text=True, check=True).stdout
    rows = [line for line in out.splitlines() if "chromaticity" in line]
    blues = [float(r.split("[")[1].split("]")[0].split()[2]) for r in rows]
    assert len(blues) == 4 and blues[0] > blues[2] + 0.03  # the highlight's colour moves with the angle
    for name in ("point_light_0deg.exr", "environment.exr", "pearlescent.png"):
        assert (tmp_path / name).stat().st_size > 0
