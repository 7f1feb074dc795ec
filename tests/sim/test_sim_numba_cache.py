"""numba's cache is keyed on the whole source tree, so an edited helper never leaves a
kernel that inlined it running stale machine code; a user's NUMBA_CACHE_DIR wins."""

from __future__ import annotations

import os
import subprocess
import sys

import numba

from sim import numerics


def test_the_cache_folder_is_named_by_the_sources_hash():
    folder = numerics._source_cache_dir()
    assert folder == numerics._source_cache_dir()
    assert os.path.basename(os.path.dirname(folder)) == "gonio-numba" and len(os.path.basename(folder)) == 16
    if "NUMBA_CACHE_DIR" not in os.environ or os.environ["NUMBA_CACHE_DIR"] == folder:
        assert numba.config.CACHE_DIR == folder


def test_a_users_cache_dir_wins(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", "import sim.numerics, numba; print(numba.config.CACHE_DIR)"],
                         env=env, capture_output=True, text=True, check=True).stdout.strip()
    assert out == str(tmp_path)


def test_the_source_hash_changes_with_any_edit(tmp_path):
    for package in numerics.PACKAGES:
        (tmp_path / package).mkdir()
        (tmp_path / package / "a.py").write_text("x = 1\n")
    before = numerics.source_hash(str(tmp_path))
    numerics._HASHES.clear()
    (tmp_path / "sim" / "a.py").write_text("x = 2\n")
    assert numerics.source_hash(str(tmp_path)) != before
