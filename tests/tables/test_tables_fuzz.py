"""Mutated campaign, table and measured files: every failure a typed error, none hangs (issue 18).

Before: a 100-byte prefix of a table file hung the reader for minutes (the SWMR fallback
retried each unreadable object with a doubling back-off); one flipped bit raised KeyError,
a cut file RuntimeError, ``provenance_json = "[1, 2]"`` TypeError and JSON nested 2,000
deep RecursionError.  Every case runs in a worker subprocess with a time bound.
``bench/bench_reliability.py`` runs the long variant (10,000 files of each kind).
"""

from __future__ import annotations

import os
import pathlib
import shutil

import numpy as np
import pytest

import tables
from tables.fuzz import mutants, run_cases
from tables.param import halfdiff3, spherical4
from tables.store import CampaignStore, new_batch

MEASURED = pathlib.Path(__file__).resolve().parents[3] / "shared" / "data" / "measured"


def _refined_seed(rng: np.random.Generator):
    """A small refined tree (iso3, one split round) with 3 channels."""
    from tables.refined import RefinedLayout, RefinedTable

    tree = RefinedTable.empty(RefinedLayout("iso3"), (2, 2, 2), 2, name="tree")
    for _ in range(2):
        ids = np.flatnonzero(tree.status == 0)
        tree.set_readings(ids, rng.random((len(ids), 3)), np.ones(len(ids), bool))
        if _ == 0:
            tree.refine(tree.leaves()[:4])
    return tree


def _seed_files(folder: pathlib.Path) -> list[pathlib.Path]:
    """A table file, a finished campaign with a table, and a campaign a live SWMR writer holds."""
    folder.mkdir()
    rng = np.random.default_rng(0)
    table = tables.Table(halfdiff3(6, 5, 4), rng.random((6, 5, 4, 3)), name="gold",
                         provenance={"source": "fuzz seed"})
    tables.save(folder / "table.h5", table)
    with CampaignStore.create(folder / "campaign.h5", 3, spec={"name": "fuzz"}, seed=4, chunk_rows=8) as store:
        for k in range(3):
            store.append(new_batch(5, 3, value=rng.random((5, 3)), uncertainty=rng.random((5, 3))))
        store.write_table(tables.Table(spherical4(2, 4, 2, 4), rng.random((2, 4, 2, 4, 3)), name="measured"))
        store.write_table(_refined_seed(rng), "tree")  # a /refined group too: its reader and kernel
    live = CampaignStore.create(folder / "live.h5", 1, spec={"name": "live"}, chunk_rows=4)
    live.append(new_batch(6, 1, value=rng.random((6, 1))))
    shutil.copyfile(folder / "live.h5", folder / "killed.h5")  # the bytes a kill -9 leaves
    live.close()
    return [folder / "table.h5", folder / "campaign.h5", folder / "killed.h5"]


def test_mutated_hdf5_files_raise_only_typed_errors_and_never_hang(tmp_path):
    seeds = _seed_files(tmp_path / "seeds")
    report = run_cases(seeds, timeout_s=20.0)
    assert report.outcomes == {"ok": 3}, report  # the seeds themselves read
    report = run_cases(mutants(seeds, 800, tmp_path / "mutants", seed=18), timeout_s=5.0)
    assert not report.hangs and not report.untyped, (report.hangs[:5], report.untyped[:5])
    assert report.outcomes.get("typed", 0) > 160, report.outcomes  # the damage was seen


@pytest.mark.skipif(not MEASURED.is_dir(), reason="shared measured data not present")
def test_mutated_measured_files_raise_only_typed_errors(tmp_path):
    seeds = sorted(MEASURED.glob("cornell_astm/*.astm"))[:2] + sorted(MEASURED.glob("rgl/*.bsdf"),
                                                                       key=os.path.getsize)[:1]
    assert seeds
    report = run_cases(mutants(seeds, 300, tmp_path / "mutants", seed=5), timeout_s=10.0)
    assert not report.hangs and not report.untyped, (report.hangs[:5], report.untyped[:5])
