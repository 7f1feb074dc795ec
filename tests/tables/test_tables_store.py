"""HDF5 campaign store: log round trip, SWMR follower, SIGKILL mid-write, tables, hostile files."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tables
from sim.brdf import Distribution, Lambertian, Microfacet
from sim.fresnel import Fresnel
from sim.geometry import spherical_to_cartesian
from tables import CampaignReader, CampaignStore, StoreError, Table, halfdiff3, new_batch, spherical4
from tables.store import FLAG_SATURATED, verified_prefix

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

WRITER = textwrap.dedent("""
    import sys, time
    import numpy as np
    from tables import CampaignStore, new_batch
    path, batch, n_batches, pause = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
    store = CampaignStore.create(path, 3, spec={"campaign": "kill-test"}, seed=7, chunk_rows=256)
    for b in range(n_batches):
        seq = np.arange(b * batch, (b + 1) * batch)
        rows = new_batch(batch, 3, commanded=np.c_[seq, seq, seq, seq] * 1e-3, actual=np.c_[seq, seq, seq, seq] * 1e-3,
                         value=np.c_[seq, seq + 0.5, seq + 0.25], uncertainty=1e-3, t_instrument=seq * 0.1)
        store.append(rows)
        print("FLUSHED", len(store), flush=True)
        time.sleep(pause)
    store.close()
""")


def _expected_ok(rows):
    seq = np.arange(rows.shape[0])
    np.testing.assert_array_equal(rows["seq"], seq)
    np.testing.assert_array_equal(rows["value"], np.c_[seq, seq + 0.5, seq + 0.25])
    np.testing.assert_array_equal(rows["t_instrument"], seq * 0.1)


def _spawn(tmp_path, path, batch, n_batches, pause):
    script = tmp_path / "writer.py"
    script.write_text(WRITER)
    env = dict(os.environ, PYTHONPATH=ROOT)
    return subprocess.Popen([sys.executable, str(script), str(path), str(batch), str(n_batches), str(pause)],
                            stdout=subprocess.PIPE, text=True, env=env, cwd=ROOT)


def test_log_round_trip_resume_and_spec(tmp_path):
    path = tmp_path / "c.h5"
    with CampaignStore.create(path, 2, spec={"sample": {"model": "lambertian"}}, seed=3) as s:
        assert s.append(new_batch(5, 2, value=np.ones((5, 2)), flags=FLAG_SATURATED, range=2)) == 0
        assert s.append(new_batch(3, 2)) == 5
        assert len(s) == 8
    with pytest.raises(StoreError, match="exists"):
        CampaignStore.create(path, 2)
    with CampaignStore.open(path) as s:
        rows = s.readings()
        assert rows["seq"].tolist() == list(range(8)) and rows["batch"].tolist() == [0] * 5 + [1] * 3
        assert np.all(rows["flags"][:5] == FLAG_SATURATED) and np.all(rows["range"][:5] == 2)
        assert s.spec == {"sample": {"model": "lambertian"}}
        s.append(new_batch(1, 2))
        assert s.readings()["batch"][-1] == 2
    with pytest.raises(StoreError, match="column"):
        new_batch(1, 2, colour=1)


def test_compact_keeps_everything_and_shrinks(tmp_path):
    path = tmp_path / "c.h5"
    with CampaignStore.create(path, 3, spec={"k": 1}, chunk_rows=64) as s:
        for i in range(200):
            s.append(new_batch(1, 3, value=[[i, i, i]]))
        s.write_table(Table.from_brdf(Lambertian(0.3), halfdiff3(4, 4, 8), name="lam"))
    before = os.path.getsize(path)
    tables.store.compact(path)
    assert os.path.getsize(path) < before
    with CampaignStore.open(path) as s:
        assert len(s) == 200 and s.spec == {"k": 1}
        np.testing.assert_array_equal(s.readings()["value"][:, 0], np.arange(200.0))
    with tables.open(path) as f:
        assert list(f) == ["lam"]
    with open(f"{path}.lock", "w") as fh:
        fh.write(str(os.getppid()))
    with pytest.raises(StoreError, match="live writer"):
        tables.store.compact(path)


def test_second_live_writer_is_refused(tmp_path):
    path = tmp_path / "c.h5"
    s = CampaignStore.create(path, 1)
    lock = f"{path}.lock"
    with open(lock, "w") as fh:
        fh.write(str(os.getppid()))  # a live process that is not us
    with pytest.raises(StoreError, match="live writer"):
        CampaignStore.open(path)
    s.close()


def test_verified_prefix_drops_torn_batches():
    rows = np.zeros(10, dtype=tables.reading_dtype(1))
    rows["seq"] = np.arange(10)
    rows["batch"] = [0, 0, 0, 1, 1, 1, 2, 2, 2, 2]
    rows["batch_rows"] = [3, 3, 3, 3, 3, 3, 4, 4, 4, 4]
    assert verified_prefix(rows) == 10
    assert verified_prefix(rows[:8]) == 6
    torn = rows.copy()
    torn["seq"][4] = 0
    assert verified_prefix(torn) == 3


@pytest.mark.slow
@pytest.mark.parametrize("delay", [0.0, 0.013, 0.037])
def test_sigkill_mid_write_loses_at_most_the_unflushed_batch(tmp_path, delay):
    path = tmp_path / "kill.h5"
    batch = 3000
    proc = _spawn(tmp_path, path, batch, 10_000, 0.0)
    flushed = 0
    for line in proc.stdout:
        flushed = int(line.split()[1])
        if flushed >= 3 * batch:
            break
    assert flushed >= 3 * batch, f"the writer stopped early (rc={proc.poll()})"
    time.sleep(delay)
    proc.send_signal(signal.SIGKILL)
    rest = proc.stdout.read()
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    for line in rest.split("\n"):
        if line.startswith("FLUSHED"):
            flushed = int(line.split()[1])
    with pytest.raises(OSError, match="already open for write"):
        h5py.File(path, "r")  # the killed writer left the file marked open...
    with CampaignReader(path) as reader:  # ...yet a SWMR reader sees every flushed batch
        assert reader.readings().shape[0] >= flushed
    with CampaignStore.open(path) as s:  # recovers the file left open for SWMR writing
        rows = s.readings()
        assert flushed <= rows.shape[0] <= flushed + batch
        _expected_ok(rows)
        s.append(new_batch(1, 3))  # the recovered file takes appends again
    with h5py.File(path, "r") as f:  # and is an ordinary HDF5 file again
        assert f["log/readings"].shape[0] == rows.shape[0] + 1


@pytest.mark.slow
def test_swmr_reader_follows_a_live_writer(tmp_path):
    path = tmp_path / "live.h5"
    proc = _spawn(tmp_path, path, 50, 25, 0.02)
    first = proc.stdout.readline()
    assert first.startswith("FLUSHED")
    seen = []
    with CampaignReader(path) as reader:
        while proc.poll() is None:
            seen.append(reader.refresh())
            _expected_ok(reader.readings())
            time.sleep(0.01)
        seen.append(reader.refresh())
    proc.wait()
    assert proc.returncode == 0
    # monotone, complete, and at least one read while the writer was mid-way (SWMR)
    assert seen == sorted(seen) and seen[-1] == 50 * 25 and any(0 < n < 50 * 25 for n in seen)


@pytest.fixture(scope="module")
def gold_table():
    gold = Microfacet(Distribution("ggx", 0.3, 0.3), Fresnel.metal("Au"))
    t = Table.from_brdf(gold, halfdiff3(30, 30, 60), provenance={"model": "ggx gold", "seed": 1})
    mask = t.mask.copy()
    mask[3, 4, 5] = False
    return Table(t.param, t.values, mask, uncertainty=0.01 * t.values, name="gold", provenance=t.provenance)


@pytest.mark.parametrize("name", sorted(tables.FILTERS))
def test_table_round_trip_with_every_filter(tmp_path, gold_table, name):
    path = tmp_path / f"t_{name}.h5"
    tables.save(path, gold_table, filter=name)
    with tables.open(path) as f:
        back = f["gold"]
        np.testing.assert_array_equal(back.values, gold_table.values)
        np.testing.assert_array_equal(back.mask, gold_table.mask)
        np.testing.assert_array_equal(back.uncertainty, gold_table.uncertainty)
        assert back.provenance["model"] == "ggx gold" and back.param.kind == "halfdiff3"
        assert [a.warp for a in back.param.axes] == ["sqrt", "identity", "identity"]
    with h5py.File(path, "r") as f:
        ds = f["tables/gold/values"]
        assert ds.chunks == (1, 30, 60, 3) and ds.fletcher32


def test_lazy_table_equals_eager_and_reads_only_needed_slabs(tmp_path, gold_table):
    path = tmp_path / "lazy.h5"
    with CampaignStore.create(path, 3, spec={"sample": {"model": "microfacet"}}, seed=11) as s:
        s.write_table(gold_table)
    rng = np.random.default_rng(0)
    th = rng.uniform(0.05, 0.3, 300)
    wi = spherical_to_cartesian(th, rng.uniform(0, 6.28, 300))
    wo = spherical_to_cartesian(th, rng.uniform(0, 6.28, 300))
    with tables.open(path, lazy=True) as f:
        lazy = f["gold"]
        assert lazy.is_lazy
        assert lazy.provenance["campaign_spec"] == {"sample": {"model": "microfacet"}}
        assert lazy.provenance["seed"] == 11 and lazy.provenance["model"] == "ggx gold"
        # a float32 table: lazy (two-slab sub-grid) and eager blends agree to float32 rounding
        for method in ("linear", "nearest"):
            np.testing.assert_allclose(lazy.with_method(method).eval(wi, wo),
                                       gold_table.with_method(method).eval(wi, wo), rtol=1e-6, atol=1e-15)
        assert 0 < lazy.values.slabs_read < 30  # θh stays small for these pairs
        np.testing.assert_allclose(lazy.slice(theta_h=0.5), gold_table.slice(theta_h=0.5), rtol=1e-6)


def test_spherical4_round_trip_and_chunks(tmp_path):
    t = Table.from_brdf(Lambertian([0.1, 0.2, 0.3]), spherical4(6, 12, 6, 12), name="lam")
    tables.save(tmp_path / "s.h5", {"lam": t})
    with tables.open(tmp_path / "s.h5") as f:
        assert list(f) == ["lam"] and len(f) == 1
        np.testing.assert_array_equal(f["lam"].values, t.values)
    with h5py.File(tmp_path / "s.h5") as f:
        assert f["tables/lam/values"].chunks == (1, 12, 6, 12, 3)


def test_hostile_table_files(tmp_path, gold_table):
    path = tmp_path / "h.h5"
    tables.save(path, gold_table)
    cases = {
        "parameterization": lambda f: f["tables/gold"].attrs.__setitem__("parameterization", "torus7"),
        "values": lambda f: (f["tables/gold"].__delitem__("values"),
                             f["tables/gold"].create_dataset("values", data=np.zeros((2, 2)))),
        "mask": lambda f: (f["tables/gold"].__delitem__("mask"),
                           f["tables/gold"].create_dataset("mask", data=np.zeros((3, 3), np.uint8))),
        "axes": lambda f: f["tables/gold/axes/0"].attrs.__setitem__("name", "theta_x"),
        "provenance_json": lambda f: f["tables/gold"].attrs.__setitem__("provenance_json", "{nope"),
    }
    for where, damage in cases.items():
        tables.save(path, gold_table)
        with h5py.File(path, "a") as f:
            damage(f)
        with tables.open(path) as tf:
            with pytest.raises(StoreError, match=where):
                tf["gold"]
    with h5py.File(path, "w") as f:
        f.attrs["format"] = "something-else"
    with pytest.raises(StoreError, match="format"):
        tables.open(path)
    with pytest.raises(StoreError, match="extension"):
        tables.open(tmp_path / "x.csv")
    with pytest.raises(StoreError, match="no such table"):
        tables.save(path, gold_table)
        with tables.open(path) as tf:
            tf["silver"]


@settings(max_examples=15, deadline=None)
@given(st.lists(st.integers(1, 40), min_size=1, max_size=6), st.integers(1, 4))
def test_any_batch_sequence_round_trips(tmp_path_factory, sizes, channels):
    path = tmp_path_factory.mktemp("prop") / "c.h5"
    with CampaignStore.create(path, channels, chunk_rows=16) as s:
        total = 0
        for k, n in enumerate(sizes):
            assert s.append(new_batch(n, channels, value=np.full((n, channels), float(k)))) == total
            total += n
    with CampaignReader(path) as r:
        rows = r.readings()
    assert rows.shape[0] == total and verified_prefix(rows) == total
    np.testing.assert_array_equal(rows["batch"], np.repeat(np.arange(len(sizes)), sizes))
    np.testing.assert_array_equal(rows["value"][:, 0], np.repeat(np.arange(len(sizes), dtype=float), sizes))


def test_open_while_another_process_writes_leaves_the_file_and_its_writer_alone(tmp_path):
    """A refused resume must not recover-copy a file a live writer holds (its rows would be lost)."""
    path = tmp_path / "live.h5"
    proc = _spawn(tmp_path, path, 4, 6, 0.3)
    try:
        assert proc.stdout.readline().startswith("FLUSHED")  # the writer holds the file now
        inode = os.stat(path).st_ino
        with pytest.raises(StoreError, match="live writer"):
            CampaignStore.open(path)
        assert os.stat(path).st_ino == inode  # not replaced
        assert proc.wait(timeout=60) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    with CampaignReader(path) as reader:
        rows = reader.readings()
    assert rows.shape[0] == 24  # every batch the writer flushed after the refused open is there
    _expected_ok(rows)


def test_append_refuses_a_batch_with_another_channel_count(tmp_path):
    store = CampaignStore.create(tmp_path / "c3.h5", 3)
    try:
        store.append(new_batch(2, 3, value=np.ones((2, 3))))
        for channels in (1, 5):
            with pytest.raises(StoreError, match="channels"):
                store.append(new_batch(2, channels, value=np.full((2, channels), 7.0)))
        assert len(store) == 2
        np.testing.assert_array_equal(store.readings()["value"], np.ones((2, 3)))
    finally:
        store.close()


def test_second_writer_in_the_same_process_gets_a_store_error_and_changes_nothing(tmp_path):
    path = tmp_path / "same.h5"
    first = CampaignStore.create(path, 1)
    try:
        first.append(new_batch(2, 1, value=[[1.0], [2.0]]))
        inode = os.stat(path).st_ino
        with pytest.raises(StoreError, match="cannot open for writing"):
            CampaignStore.open(path)
        assert os.stat(path).st_ino == inode
        first.append(new_batch(1, 1, value=[[3.0]]))
        np.testing.assert_array_equal(first.readings()["value"][:, 0], [1.0, 2.0, 3.0])
    finally:
        first.close()
