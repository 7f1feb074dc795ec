"""The study log (gonio.study.log): exact rows, a last line cut short, damage, another spec, one writer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gonio.study.log import LOG_NAME, StudyLog, spec_digest
from gonio.study.spec import StudyError

SPEC = {"sample": "gold-ggx", "out": "somewhere", "seed": 0, "integration_s": [0.01, 0.1]}
KEYS = ["0000:a", "0001:b", "0002:c"]
ROWS = [{"plan": "full", "readings": 44, "cos_rel_rmse": 0.1 + 0.2, "bytes": np.int64(666),
         "psnr_db": float("nan"), "max_rel_error": float("inf"), "log_rmse": np.float64(1 / 3)}]


def test_rows_come_back_exactly_and_a_moved_folder_is_the_same_study(tmp_path):
    with StudyLog(tmp_path / "out", SPEC, KEYS) as log:
        log.append("0001:b", ROWS)
    back = StudyLog(tmp_path / "out", {**SPEC, "out": "elsewhere"}, KEYS).finished["0001:b"][0]
    assert back["cos_rel_rmse"] == 0.1 + 0.2 and back["log_rmse"] == 1 / 3 and back["bytes"] == 666
    assert type(back["bytes"]) is int and math.isnan(back["psnr_db"]) and back["max_rel_error"] == math.inf
    assert spec_digest(SPEC) == spec_digest({**SPEC, "out": "elsewhere"}) != spec_digest({**SPEC, "seed": 1})


def test_nothing_is_written_until_the_first_append(tmp_path):
    StudyLog(tmp_path / "out", SPEC, KEYS).close()
    assert not (tmp_path / "out").exists()


def test_a_last_line_cut_short_is_dropped_and_overwritten(tmp_path):
    with StudyLog(tmp_path, SPEC, KEYS) as log:
        log.append("0000:a", ROWS)
    path = tmp_path / LOG_NAME
    whole = path.read_bytes()
    path.write_bytes(whole + b'{"key":"0001:b","rows":[{"pl')
    log = StudyLog(tmp_path, SPEC, KEYS)
    assert list(log.finished) == ["0000:a"]
    log.append("0002:c", ROWS)
    log.close()
    assert path.read_bytes().startswith(whole) and len(path.read_bytes().splitlines()) == 3
    assert list(StudyLog(tmp_path, SPEC, KEYS).finished) == ["0000:a", "0002:c"]


def test_a_header_cut_short_starts_afresh(tmp_path):
    (tmp_path / LOG_NAME).write_bytes(b'{"study_log":1,"spec_sha')
    log = StudyLog(tmp_path, SPEC, KEYS)
    assert log.finished == {}
    log.append("0000:a", ROWS)
    log.close()
    assert list(StudyLog(tmp_path, SPEC, KEYS).finished) == ["0000:a"]


def test_damage_before_the_last_line_another_spec_or_a_foreign_key_is_an_error(tmp_path):
    with StudyLog(tmp_path, SPEC, KEYS) as log:
        log.append("0000:a", ROWS)
        log.append("0001:b", ROWS)
    path = tmp_path / LOG_NAME
    lines = path.read_bytes().splitlines(keepends=True)
    path.write_bytes(lines[0] + b"garbage\n" + lines[2])
    with pytest.raises(StudyError, match=rf"{LOG_NAME}: line 2 is not a study log record"):
        StudyLog(tmp_path, SPEC, KEYS)
    path.write_bytes(b"".join(lines))
    with pytest.raises(StudyError, match=rf"{tmp_path}: holds an unfinished study of another spec "
                                         rf"\({LOG_NAME} differs in integration_s, seed\)"):
        StudyLog(tmp_path, {**SPEC, "seed": 3, "integration_s": [1.0]}, KEYS)
    with pytest.raises(StudyError, match=r"line 2 records '0000:a', not an acquisition of this study"):
        StudyLog(tmp_path, SPEC, KEYS[1:])


def test_one_writer_at_a_time(tmp_path):
    first = StudyLog(tmp_path, SPEC, KEYS)
    first.append("0000:a", ROWS)
    second = StudyLog(tmp_path, SPEC, KEYS)
    with pytest.raises(StudyError, match="another process is writing this study"):
        second.append("0001:b", ROWS)
    first.remove()
    assert not (tmp_path / LOG_NAME).exists()
