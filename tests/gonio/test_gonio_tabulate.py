"""gonio tabulate: serial, a local Dask cluster and a cluster that loses a worker give the
same table bit for bit as Table.from_brdf; a killed run resumes; bad input is refused."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import tables
from gonio.cli import main
from gonio.cluster import ClusterError, dask_client, task_seed
from gonio.tabulate import TabulateError, layout_param, tabulate
from sim.brdf import from_spec

GOLD = {"model": "microfacet", "distribution": "ggx", "alpha": 0.3, "fresnel": {"conductor": {"material": "Au"}}}


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2) as c:
        yield c


def _values(path, name="tabulated"):
    with tables.open(path, lazy=False) as f:
        return np.asarray(f[name].values), f[name].mask.copy()


@pytest.mark.parametrize("layout,res,shape", [("spherical4", 15, (6, 24, 6, 24)), ("halfdiff4", 15, (6, 24, 6, 24)),
                                              ("halfdiff3u", 3, (30, 30, 120)), ("halfdiff3", 1, (90, 90, 180))])
def test_layouts_and_their_node_counts(layout, res, shape):
    assert layout_param(layout, res).shape == shape


@pytest.mark.parametrize("layout,res,match", [("spherical5", 2, "layout"), ("spherical4", 7, "divide 90"),
                                              ("spherical4", 0.1, "resolution"), ("spherical4", float("nan"), "resolution"),
                                              ("spherical4", True, "resolution")])
def test_bad_layouts_and_resolutions_are_refused(layout, res, match):
    with pytest.raises(TabulateError, match=match):
        layout_param(layout, res)


def test_serial_equals_table_from_brdf(tmp_path):
    r = tabulate(GOLD, "spherical4", 10, tmp_path / "s.h5", serial=True, progress=False)
    values, mask = _values(r.path)
    ref = tables.Table.from_brdf(from_spec(GOLD), layout_param("spherical4", 10))
    np.testing.assert_array_equal(values, ref.values)
    np.testing.assert_array_equal(mask, ref.mask)
    assert (r.chunks, r.computed, r.shape) == (9, 9, (9, 36, 9, 36, 3))


def test_cluster_equals_serial_bit_for_bit(tmp_path, client):
    serial = tabulate(GOLD, "halfdiff4", 10, tmp_path / "s.h5", serial=True, progress=False)
    dist = tabulate(GOLD, "halfdiff4", 10, tmp_path / "d.h5", scheduler=client, window=3, progress=False)
    assert "2 worker" in dist.cluster
    for a, b in zip(_values(serial.path), _values(dist.path)):
        np.testing.assert_array_equal(a, b)


def test_a_worker_killed_mid_run_changes_nothing(tmp_path, client, monkeypatch):
    """A Monte Carlo ground truth; one worker is SIGKILLed after the first chunk lands."""
    from tables.h5build import GridBuild

    spec = {"model": "microsurface", "rms_slope": 0.3, "size": 64, "rays": 256}
    serial = tabulate(spec, "spherical4", 15, tmp_path / "s.h5", serial=True, progress=False)
    pids = list(client.run(os.getpid).values())
    real, killed = GridBuild.write, []

    def write_then_kill(self, k, values, mask):
        real(self, k, values, mask)
        if not killed:
            os.kill(pids[0], signal.SIGKILL)
            killed.append(pids[0])

    monkeypatch.setattr(GridBuild, "write", write_then_kill)
    dist = tabulate(spec, "spherical4", 15, tmp_path / "d.h5", scheduler=client, window=2, progress=False)
    assert killed
    for a, b in zip(_values(serial.path), _values(dist.path)):
        np.testing.assert_array_equal(a, b)


def test_kill_9_resumes_from_the_chunks_written(tmp_path, capsys):
    out = tmp_path / "k.h5"
    cmd = [sys.executable, "-m", "gonio.cli", "tabulate", "gold-ggx", "--layout", "spherical4", "--resolution", "3",
           "--out", str(out), "--serial", "--quiet", "--filter", "gzip9"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    partial = str(out) + ".partial"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (os.path.exists(partial) and os.path.getsize(partial) > 2 << 20):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not out.exists() and os.path.exists(partial)
    assert main(cmd[3:]) == 0
    computed, _, total = capsys.readouterr().out.split(": ")[1].split(" chunks")[0].split()[:3]
    assert 0 < int(computed) < int(total) == 60  # only the chunks the killed run had not written
    ref = tables.Table.from_brdf(from_spec({"model": "microfacet", "distribution": "ggx", "alpha": 0.2,
                                            "fresnel": {"conductor": {"material": "Au"}}}), layout_param("spherical4", 3))
    values, mask = _values(out)
    np.testing.assert_array_equal(values, ref.values)
    np.testing.assert_array_equal(mask, ref.mask)
    assert not os.path.exists(partial)


def test_unreachable_scheduler_fails_fast_and_writes_nothing(tmp_path):
    start = time.monotonic()
    with pytest.raises(ClusterError, match="127.0.0.1:1"):
        tabulate(GOLD, "spherical4", 15, tmp_path / "x.h5", scheduler="tcp://127.0.0.1:1", progress=False)
    assert time.monotonic() - start < 15
    assert os.listdir(tmp_path) == []


def test_a_fold_the_sample_does_not_declare_is_refused(tmp_path, capsys):
    assert main(["tabulate", "colodur_napoli_4f_rgb", "--layout", "halfdiff3", "--resolution", "15",
                 "--out", str(tmp_path / "x.h5"), "--serial"]) == 2
    assert "reciprocal" in capsys.readouterr().err
    assert os.listdir(tmp_path) == []


def test_task_seeds_depend_on_the_key_only():
    assert task_seed(1, "a") == task_seed(1, "a")
    assert len({task_seed(1, "a"), task_seed(1, "b"), task_seed(2, "a")}) == 3
    assert 0 <= task_seed(7, "x") < 2**63


def test_workers_out_of_range_are_refused():
    with pytest.raises(ClusterError, match="workers"):
        with dask_client(workers=0):
            pass
    with pytest.raises(ClusterError, match="own workers"):
        with dask_client("tcp://127.0.0.1:1", workers=2):
            pass


def test_warped_layout_equals_warped_table_from_brdf(tmp_path, client):
    from gonio.tabulate import warped_grid
    from tables.h5warped import load_warped
    from tables.warped import WarpedTable

    serial = tabulate(GOLD, "warped", 15, tmp_path / "s.h5", square=8, serial=True, progress=False)
    dist = tabulate(GOLD, "warped", 15, tmp_path / "d.h5", square=8, scheduler=client, progress=False)
    brdf = from_spec(GOLD)
    grid = warped_grid(brdf, 15, 8)
    ref = WarpedTable.from_brdf(brdf, theta_i=grid.theta_i, phi_i=grid.phi_i, resolution=8)
    for path in (serial.path, dist.path):
        np.testing.assert_array_equal(load_warped(path).values, ref.values)
    assert serial.shape == (1, 7, 8, 8, 3)


@pytest.mark.parametrize("square,match", [(2, "square"), (1000, "square"), (8.5, "square")])
def test_warped_layout_bad_square_is_refused(tmp_path, square, match):
    with pytest.raises(TabulateError, match=match):
        tabulate(GOLD, "warped", 15, tmp_path / "x.h5", square=square, serial=True, progress=False)
    assert os.listdir(tmp_path) == []


def test_the_build_key_follows_the_measured_file(tmp_path):
    from gonio.tabulate import build_key

    f = tmp_path / "x.bsdf"
    f.write_bytes(b"one")
    spec = {"rgl": str(f)}
    a = build_key(spec, "halfdiff3u", 5, "float32", "t")
    os.utime(f, ns=(1, 1))
    assert build_key(spec, "halfdiff3u", 5, "float32", "t") != a


def test_warped_refuses_grid_only_options(tmp_path, capsys):
    assert main(["tabulate", "gold-ggx", "--layout", "warped", "--resolution", "15", "--out", str(tmp_path / "x.h5"),
                 "--serial", "--dtype", "float64"]) == 2
    assert "apply to the grid layouts" in capsys.readouterr().err
    with pytest.raises(TabulateError, match="divide 90"):
        tabulate(GOLD, "warped", 7, tmp_path / "x.h5", serial=True, progress=False)


def test_a_beam_grid_is_traced_one_task_per_beam_and_equals_serial(tmp_path, client):
    spec = {"model": "microsurface", "rms_slope": 0.3, "size": 64, "rays": 1024, "incidence_nodes": 4}
    serial = tabulate(spec, "halfdiff3u", 15, tmp_path / "s.h5", serial=True, progress=False)
    dist = tabulate(spec, "halfdiff3u", 15, tmp_path / "d.h5", scheduler=client, progress=False)
    for a, b in zip(_values(serial.path), _values(dist.path)):
        np.testing.assert_array_equal(a, b)
