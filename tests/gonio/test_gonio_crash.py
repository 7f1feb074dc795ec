"""kill -9 at 100 seeded moments of two example campaigns: every file opens, every resume
finishes with the log and the table bit-identical to an uninterrupted run (issue 18).

The moments are spread uniformly over the whole run (start-up, acquisition, gridding, the
error against truth, the EXR preview, compaction); ``bench/bench_reliability.py`` runs
the longer variant.
"""

from __future__ import annotations

import pathlib
import re

import pytest

from gonio.crashtest import kill_and_resume

EXAMPLES = pathlib.Path(__file__).resolve().parents[2] / "examples"
#: A bound per driver call far above any stall of a loaded machine: a timeout would retry a
#: reading (new noise draws), which is recovery working, not a difference from the reference.
SLOW_MACHINE = '\n[instrument]\ntimeout_s = 10.0\n'


def _campaign(tmp: pathlib.Path, example: str, sizes: dict[str, int]) -> pathlib.Path:
    text = (EXAMPLES / example).read_text()
    for key, n in sizes.items():
        text, count = re.subn(rf"^{key} = \d+", f"{key} = {n}", text, flags=re.M)
        assert count == 1, key
    assert "[instrument]" not in text
    folder = tmp / "campaign"
    folder.mkdir()
    path = folder / example
    path.write_text(text + SLOW_MACHINE)
    return path


@pytest.mark.parametrize("example, output, sizes, seed", [
    ("half_diff.toml", "half_diff.h5", {"n_theta_h": 4, "n_theta_d": 4, "n_phi_d": 4}, 18),
    ("grid_reduced.toml", "grid_reduced.h5", {}, 19),
])
def test_kill_at_50_moments_then_resume_is_bit_identical(tmp_path, example, output, sizes, seed):
    campaign = _campaign(tmp_path, example, sizes)
    report = kill_and_resume(campaign, output, "measured", moments=50, seed=seed, scratch=tmp_path / "runs")
    bad = [o for o in report.outcomes if not o.identical]
    assert not bad, bad[:5]
    phases = report.phases()
    assert phases.get("start-up", 0) and phases.get("acquisition", 0), phases
    assert phases.get("gridding", 0) + phases.get("finishing", 0) > 0, phases
