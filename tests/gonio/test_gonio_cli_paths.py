"""The command line's own bad paths and messages (issue 17, sections 2 and 4): a clear error
naming what was wrong, never a traceback, and outputs that say what they did."""

from __future__ import annotations

import contextlib
import io
import pathlib
import runpy
import sys

import pytest

from gonio.campaign import run_campaign
from gonio.campaign.file import check_campaign
from gonio.cli import main
from gonio.errors import CampaignFileError, NothingMeasuredError
from gonio_campaign_helpers import make_campaign, to_toml, watchdog  # noqa: F401

SMALL = {"kind": "half_diff", "n_theta_h": 3, "n_theta_d": 3, "n_phi_d": 2}
EXAMPLES_DIR = pathlib.Path(__file__).resolve().parents[2] / "examples"
LAMBERT = {"model": "lambertian", "albedo": [0.8]}
BLIND = {"sample": LAMBERT, "plan": {"kind": "in_plane", "theta_i_deg": [89.9], "theta_o_deg": [0.0, 10.0]},
         "output": {"file": "blind.h5"}}


def _toml(tmp_path, doc, name="c.toml"):
    path = tmp_path / name
    path.write_text(to_toml(doc))
    return path


@pytest.fixture(scope="module")
def small_h5(tmp_path_factory):
    """A small measured campaign file (with an EXR preview) shared by the export tests."""
    tmp = tmp_path_factory.mktemp("small")
    toml = _toml(tmp, {"sample": LAMBERT, "plan": SMALL, "output": {"file": "s.h5", "exr": "s.exr"}})
    with contextlib.redirect_stdout(io.StringIO()) as out:
        assert main(["run", str(toml), "--no-progress"]) == 0
    (tmp / "summary.txt").write_text(out.getvalue())
    return tmp / "s.h5"


def test_a_missing_output_folder_is_found_by_check(tmp_path, capsys):
    toml = _toml(tmp_path, {"sample": LAMBERT, "plan": SMALL, "output": {"file": "no/c.h5", "exr": "gone/p.exr"}})
    assert main(["run", str(toml), "--check"]) == 2
    err = capsys.readouterr().err
    assert "campaign.output.file: the folder" in err and "campaign.output.exr: the folder" in err
    assert "does not exist" in err and "Traceback" not in err


def test_the_api_example_with_a_missing_folder_says_so(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["run_campaign.py", str(tmp_path / "absent")])
    with pytest.raises(SystemExit) as exc:
        runpy.run_path(str(EXAMPLES_DIR / "run_campaign.py"), run_name="__main__")
    assert exc.value.code == 2
    assert "does not exist" in capsys.readouterr().err


def test_an_all_blind_plan_is_found_by_check(tmp_path, capsys):
    assert main(["run", str(_toml(tmp_path, BLIND)), "--check"]) == 2
    err = capsys.readouterr().err
    assert "campaign.plan: every pose of the plan is blind (grazing_light 2)" in err


def test_a_run_that_measures_nothing_leaves_no_file_a_rerun_trips_on(tmp_path, monkeypatch):
    """Poses the instrument refuses at run time (not foreseeable by --check): the run says so
    and removes the calibration-only file, so the rerun starts afresh instead of refusing."""
    import numpy as np

    from gonio.errors import UnreachablePoseError
    from gonio.instrument import Gonioreflectometer
    from sim.instrument import CALIBRATION_POSES

    measure_at = Gonioreflectometer.measure_at

    def refuse(self, pose):  # the calibration is measured; every pose of the plan is refused
        if any(np.allclose(pose, c) for c in np.asarray(CALIBRATION_POSES)):
            return measure_at(self, pose)
        raise UnreachablePoseError("refused")

    campaign = make_campaign(tmp_path, plan=SMALL)
    monkeypatch.setattr(Gonioreflectometer, "measure_at", refuse)
    for _ in range(2):  # the second run is the rerun
        with pytest.raises(NothingMeasuredError, match="no usable reading.*removed"):
            run_campaign(campaign, progress=False)
        assert not campaign.output.exists()


def test_resume_without_a_file_says_it_starts_afresh(tmp_path, capsys):
    toml = _toml(tmp_path, {"sample": LAMBERT, "plan": SMALL, "output": {"file": "r.h5"}})
    assert main(["run", str(toml), "--resume", "--no-progress"]) == 0
    assert "does not exist: nothing to resume, starting afresh" in capsys.readouterr().err


def test_the_pause_message_names_the_campaign_file(tmp_path):
    import threading

    campaign = make_campaign(tmp_path, "paused", plan=SMALL)
    stop = threading.Event()
    stop.set()
    summary = run_campaign(campaign, progress=False, stop=stop)
    assert summary.paused and f"gonio run {tmp_path / 'paused.toml'} --resume" in summary.format()


def test_messages_of_the_schema_and_a_bad_sample(tmp_path, capsys):
    doc = {"seed": "x", "sample": {"model": "lambertian", "albedo": [2.0]}, "plan": SMALL,
           "detector": {"read": "sequential"}, "output": {"file": "b.h5"}}
    with pytest.raises(CampaignFileError) as exc:
        check_campaign(doc, tmp_path / "b.toml")
    text = str(exc.value)
    assert "must be an integer" in text and "a integer" not in text
    assert "campaign.sample" in text and "detector.channels" not in text  # the sample's problem, once


def test_the_run_summary_and_info_name_the_preview_and_the_sample(small_h5, capsys):
    out = (small_h5.parent / "summary.txt").read_text()
    assert f"preview         {small_h5.parent / 's.exr'} (" in out
    assert main(["info", str(small_h5)]) == 0
    info = capsys.readouterr().out
    assert 'sample          {"albedo": [0.8], "model": "lambertian"}' in info
    assert f"preview         {small_h5.parent / 's.exr'} (present)" in info


@pytest.mark.parametrize("out,words", [("no/x.exr", "does not exist"), ("x.png", "unknown output format")])
def test_export_refuses_a_missing_folder_and_an_unknown_format(small_h5, capsys, out, words):
    assert main(["export", str(small_h5), str(small_h5.parent / out)]) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err
    assert not (small_h5.parent / out).exists()


def test_export_hemisphere_states_its_light_direction(small_h5, capsys):
    out = str(small_h5.parent / "h.exr")
    assert main(["export", str(small_h5), out, "--kind", "hemisphere"]) == 0
    assert "hemisphere for θi = 30°, φi = 0° (the default)" in capsys.readouterr().out
    assert main(["export", str(small_h5), out, "--kind", "hemisphere", "--wi-deg", "-30,0"]) == 0
    captured = capsys.readouterr()
    assert "θi = 30°, φi = 180°" in captured.out and "taken as θ = 30°, φ = 180°" in captured.err
    assert main(["export", str(small_h5), out, "--kind", "hemisphere", "--wi-deg", "30,720"]) == 0
    assert "θi = 30°, φi = 0°" in capsys.readouterr().out
    assert main(["export", str(small_h5), out, "--kind", "hemisphere", "--wi-deg", "-95,0"]) == 2
    assert "[-90, 90]" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["export", "--help"])
    assert "default 30,0" in capsys.readouterr().out


def test_export_reports_filled_pixels_and_writes_a_coverage_channel(small_h5, capsys):
    from tables.exr import read_exr

    out = small_h5.parent / "slices.exr"
    assert main(["export", str(small_h5), str(out), "--kind", "slices"]) == 0
    text = capsys.readouterr().out
    assert "pixels filled from the nearest measured cell" in text or "every pixel from measured cells" in text
    assert any(name.endswith(".coverage") for name in read_exr(out)[0])


def test_merl_export_resamples_onto_the_merl_grid(small_h5, tmp_path, capsys):
    """A 3x3x2 table written as MERL held 3x3x2 cells, which MERL readers reject."""
    import numpy as np

    from tables.formats.merl import MERL_SHAPE

    rgb = tmp_path / "rgb.h5"  # MERL is RGB: a 3-channel table
    toml = _toml(tmp_path, {"sample": {"model": "lambertian", "albedo": [0.8, 0.5, 0.2]}, "plan": SMALL,
                            "output": {"file": "rgb.h5"}})
    assert main(["run", str(toml), "--no-progress"]) == 0
    capsys.readouterr()
    out = tmp_path / "m.binary"
    assert main(["export", str(rgb), str(out)]) == 0
    assert "resampled from 3x3x2 onto MERL's 90x90x180 grid" in capsys.readouterr().out
    header = np.fromfile(out, dtype="<i4", count=3)
    assert tuple(header) == MERL_SHAPE and out.stat().st_size == 12 + 8 * 3 * int(np.prod(MERL_SHAPE))
