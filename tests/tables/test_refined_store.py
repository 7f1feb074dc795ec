"""/refined/<name> in HDF5 (bit-identical round trips, damaged files) and the refined layouts' coordinates."""

from __future__ import annotations

import json
import math

import h5py
import numpy as np
import pytest

from gonio.poses import directions
from tables import StoreError
from tables.refined.store import load_refined, read_refined_group, write_refined_group
from tables.metrics import sample_pairs
from tables.refined import RefinedTable
from tables.refined.layout import LAYOUT_NAMES, METRIC_THETA_MAX, TWO_PI, RefinedLayout
from tables.store import CampaignStore
from refined_helpers import BASES, FIELDS, random_values, built, tables_by_layout  # noqa: F401 (tables_by_layout is a fixture)


# ------------------------------------------------------------------------ 7: HDF5
def assert_same(a: RefinedTable, b: RefinedTable) -> None:
    for k in FIELDS:
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype and np.array_equal(x, y), k
    assert a.layout == b.layout and a.base == b.base and a.max_level == b.max_level and a.name == b.name
    assert a.wavelengths_nm == b.wavelengths_nm and a.description == b.description
    wi, wo = sample_pairs(2000, seed=13, theta_max=0.5 * math.pi)
    assert np.array_equal(a.eval(wi, wo), b.eval(wi, wo))


@pytest.mark.parametrize("name", LAYOUT_NAMES)
def test_hdf5_round_trip_is_bit_identical(tables_by_layout, tmp_path, name):
    table = tables_by_layout[name]
    assert table.counts()["filled"] > 0 and table.counts()["depth"] >= 2
    path = tmp_path / "r.h5"
    with h5py.File(path, "w") as f:
        assert write_refined_group(f, table, "t", {"extra": [1, 2]}) == "/refined/t"
        write_refined_group(f, table, "t")  # replaced, not duplicated
        write_refined_group(f, table, "copy", {"extra": 1})
    with h5py.File(path, "r") as f:
        assert sorted(f["refined"]) == ["copy", "t"]
        back = read_refined_group(f, "t")
        assert f["/refined/t"].attrs["kind"] == "refined"
    assert_same(back, table)
    assert back.provenance == {"sample": "random", "n": 3}
    assert load_refined(path).name == "copy" and load_refined(path, "copy").provenance["extra"] == 1
    # the reloaded table goes on refining exactly as the original would
    again = built(name)
    leaves = again.leaves()
    leaves = leaves[np.all(again.level[leaves] < again.max_level, axis=1)][::5]
    f = random_values(14)
    new_a, new_b = again.refine(leaves), back.refine(leaves)
    assert np.array_equal(new_a, new_b)
    vals = f(again.coords_of(new_a))
    again.set_readings(new_a, vals, np.ones(len(new_a), bool))
    back.set_readings(new_b, vals, np.ones(len(new_b), bool))
    assert_same(again, back)


def test_campaign_store_routes_a_refined_table_to_its_group(tables_by_layout, tmp_path):
    table = tables_by_layout["aniso4"]
    path = tmp_path / "c.h5"
    CampaignStore.create(path, 2, spec={"kind": "refine"}, seed=5).close()
    with pytest.raises(StoreError, match="/refined: the file holds no refined table"):
        load_refined(path)
    with CampaignStore.open(path) as store:
        assert store.write_table(table) == "/refined/t"
        assert store.write_table(table, "other") == "/refined/other"
    back = load_refined(path, "t")
    assert_same(back, table)
    assert back.provenance["campaign_spec"] == {"kind": "refine"} and back.provenance["seed"] == 5
    assert back.provenance["sample"] == "random"
    with pytest.raises(StoreError, match=r"/refined/nope: no such refined table; have \['other', 't'\]"):
        load_refined(path, "nope")
    pending = RefinedTable.empty(RefinedLayout("iso3"), (1, 1, 1), 1)
    with h5py.File(tmp_path / "p.h5", "w") as f:
        with pytest.raises(StoreError, match="not yet measured"):
            write_refined_group(f, pending, "p")
        with pytest.raises(StoreError, match="expected a RefinedTable; got dict"):
            write_refined_group(f, {}, "p")
        with pytest.raises(StoreError, match="name must be non-empty"):
            write_refined_group(f, table, "a/b")
        assert "refined" not in f or "p" not in f["refined"]


def _replace(g: h5py.Group, key: str, data) -> None:
    del g[key]
    g.create_dataset(key, data=data)


def _edit(key: str, fn):
    return lambda g: _replace(g, key, fn(g[key][...]))


def _set(key: str, index, value):
    def edit(a):
        a = a.copy()
        a[index] = value
        return a
    return _edit(key, edit)


def _attr(key: str, value):
    def edit(g):
        if value is None:
            del g.attrs[key]
        else:
            g.attrs[key] = value
    return edit


CORRUPTIONS = [
    ("lattice wrong width", _edit("lattice", lambda a: a[:, :2]), "/refined/t", r"lattice must have shape"),
    ("lattice float", _edit("lattice", lambda a: a.astype(float)), "/refined/t/lattice", "kind 'iu'"),
    ("values 1-D", _edit("values", lambda a: a[:, 0]), "/refined/t/values", "expected a 2-D array"),
    ("values short", _edit("values", lambda a: a[:-1]), "/refined/t", r"values must be \(N"),
    ("values NaN", _set("values", (0, 0), np.nan), "/refined/t", "not finite"),
    ("corners missing", lambda g: g.__delitem__("corners"), "/refined/t/corners", "missing"),
    ("corners out of range", _set("corners", (0, 0), 10 ** 6), "/refined/t", "refers to a node"),
    ("child out of range", _set("child", 0, 10 ** 6), "/refined/t", "out of range"),
    ("child a cycle", _set("child", 0, 0), "/refined/t", "children must follow"),
    ("child past the end", _edit("child", lambda a: np.where(a >= 0, a.max() + 1, a)), "/refined/t",
     "out of range|children must follow"),
    ("parent wrong", _set("parent", -1, 0), "/refined/t", "parent"),
    ("status pending", _set("status", 0, 0), "/refined/t/status", "never measured"),
    ("status unknown", _set("status", 0, 7), "/refined/t", "status must be 0"),
    ("layout unknown", _attr("layout", "iso9"), "/refined/t", "refined layout must be one of"),
    ("layout missing", _attr("layout", None), "/refined/t", "refined layout must be one of"),
    ("theta_max out of range", _attr("theta_max", 2.0), "/refined/t", "theta_max must lie"),
    ("base short", _attr("base", np.array([2, 2])), "/refined/t", "base must be 3 integers"),
    ("base float", _attr("base", np.array([2.0, 2.0, 3.0])), "/refined/t@base", "1-D integer array"),
    ("base too many roots", _attr("base", np.array([9, 9, 9])), "/refined/t", "cannot hold the 729 roots"),
    # a few bytes of attribute must not make the reader allocate gigabytes (6.4 M roots)
    ("base past the root bound", _attr("base", np.array([400, 400, 40])), "/refined/t", "root cells; at most"),
    ("max_level missing", _attr("max_level", None), "/refined/t@max_level", "must be an integer"),
    ("max_level too deep", _attr("max_level", 40), "/refined/t", "max_level"),
    ("provenance not JSON", _attr("provenance_json", "{"), "/refined/t@provenance_json", "not JSON"),
]


@pytest.mark.parametrize("label, mutate, where, problem", CORRUPTIONS, ids=[c[0] for c in CORRUPTIONS])
def test_a_damaged_group_raises_a_store_error_naming_it(tables_by_layout, tmp_path, label, mutate, where, problem):
    table = tables_by_layout["iso3u"]
    path = tmp_path / "d.h5"
    with h5py.File(path, "w") as f:
        write_refined_group(f, table, "t")
        mutate(f["/refined/t"])
    with h5py.File(path, "r") as f:
        with pytest.raises(StoreError, match=problem) as info:
            read_refined_group(f, "t")
    err = info.value
    assert err.path == str(path) and err.where == where and str(err).startswith(f"{path}: {where}: "), str(err)
    assert str(path) not in err.problem  # named once, not wrapped twice
    with pytest.raises(StoreError, match=problem):
        load_refined(path)


def test_missing_group_and_file(tmp_path):
    path = tmp_path / "e.h5"
    with h5py.File(path, "w") as f:
        f.create_group("tables")
    with pytest.raises(StoreError, match="/refined: the file holds no refined table"):
        load_refined(path)
    with h5py.File(path, "r") as f:
        with pytest.raises(StoreError, match=r"/refined/x: no such refined table; have \[\]"):
            read_refined_group(f, "x")
    with pytest.raises(StoreError):
        load_refined(tmp_path / "absent.h5")
    (tmp_path / "junk.h5").write_bytes(b"not an hdf5 file" * 64)
    with pytest.raises(StoreError):
        load_refined(tmp_path / "junk.h5")


# ------------------------------------------------------------------------ 8: layouts
@pytest.mark.parametrize("name", LAYOUT_NAMES)
def test_coordinates_poses_and_directions_round_trip(name):
    lay = RefinedLayout(name)
    rng = np.random.default_rng(15)
    x = lay.lo + (lay.hi - lay.lo) * rng.random((500, lay.ndim))
    theta = [0, 2] if name == "aniso4" else [0, 1]
    x[:, theta] = np.clip(x[:, theta], 0.02, None)  # φ is undefined on the pole
    poses = lay.poses(x)
    assert poses.shape == (500, 4) and np.all((poses[:, [1, 3]] >= 0) & (poses[:, [1, 3]] < TWO_PI))
    if name != "aniso4":
        assert np.all(poses[:, 1] == 0.0)
    np.testing.assert_array_equal(poses[:, [0, 2]], x[:, theta])
    wi, wo = directions(poses)
    back = lay.coords(wi, wo)
    diff = back - x
    diff[:, lay.periodic] = (diff[:, lay.periodic] + math.pi) % TWO_PI - math.pi
    np.testing.assert_allclose(diff, 0.0, atol=1e-9)
    assert np.all(back >= lay.lo) and np.all(back[:, ~lay.periodic] <= lay.hi[~lay.periodic] + 1e-12)
    assert np.all(back[:, lay.periodic] < TWO_PI)
    # poses of coordinates past 2π wrap; the pose of a table node is that of its coordinates
    shifted = x.copy()
    shifted[:, lay.periodic] += TWO_PI
    np.testing.assert_allclose(lay.poses(shifted), poses, atol=1e-12)
    table = RefinedTable.empty(lay, BASES[name], 1)
    np.testing.assert_array_equal(table.poses_of([0, 3]), lay.poses(table.coords_of([0, 3])))


def test_iso3_folds_the_azimuth_difference_and_iso3u_keeps_its_sign():
    wi = directions(np.array([[0.5, 0.3, 0.7, 0.3 + 1.5 * math.pi]]))[0]
    wo = directions(np.array([[0.5, 0.3, 0.7, 0.3 + 1.5 * math.pi]]))[1]
    np.testing.assert_allclose(RefinedLayout("iso3").coords(wi, wo), [[0.5, 0.7, 0.5 * math.pi]], atol=1e-12)
    np.testing.assert_allclose(RefinedLayout("iso3u").coords(wi, wo), [[0.5, 0.7, 1.5 * math.pi]], atol=1e-12)
    np.testing.assert_allclose(RefinedLayout("aniso4").coords(wi, wo), [[0.5, 0.3, 0.7, 0.3 + 1.5 * math.pi]],
                               atol=1e-12)
    assert RefinedLayout("iso3").coords(np.zeros((2, 5, 3)) + [0, 0, 1], np.zeros((2, 5, 3)) + [1, 0, 0]).shape \
        == (2, 5, 3)


@pytest.mark.parametrize("name", LAYOUT_NAMES)
def test_density_and_description(name):
    lay = RefinedLayout(name, math.radians(88.0))
    rng = np.random.default_rng(16)
    x = lay.lo + (lay.hi - lay.lo) * rng.uniform(-0.2, 1.2, (4000, lay.ndim))
    w = lay.density(x)
    ti, to = x[:, 0], x[:, 2 if name == "aniso4" else 1]
    inside = (ti < METRIC_THETA_MAX) & (to < METRIC_THETA_MAX)
    assert np.all(w[~inside] == 0.0) and inside.any() and (~inside).any()
    np.testing.assert_allclose(w[inside], (np.cos(ti) ** 2 * np.sin(ti) * np.sin(to))[inside], rtol=1e-14)
    box = (lay.lo <= x) & (x <= lay.hi)
    assert np.all(w[np.all(box, axis=1)] >= 0.0)
    assert lay.density(x.reshape(2, 2000, lay.ndim)).shape == (2, 2000)
    # the density integrates to the cosine-weighted measure of the two caps (midpoint rule)
    n = 400
    t = (np.arange(n) + 0.5) * lay.theta_max / n
    cap = METRIC_THETA_MAX
    grid = np.zeros((n, n, lay.ndim))
    grid[..., 0], grid[..., 2 if name == "aniso4" else 1] = np.meshgrid(t, t, indexing="ij")
    phi = [k for k, a in enumerate(lay.axes) if a.startswith("phi")]
    integral = lay.density(grid).sum() * (lay.theta_max / n) ** 2 * np.prod(lay.hi[phi] - lay.lo[phi])
    want = (1 - math.cos(cap) ** 3) / 3 * (1 - math.cos(cap)) * (math.pi if name == "iso3" else TWO_PI ** (len(phi)))
    assert integral == pytest.approx(want, rel=0.02)
    d = lay.describe()
    assert d == {"name": name, "theta_max": math.radians(88.0)} and json.loads(json.dumps(d)) == d
    assert RefinedLayout(**d) == lay
    assert len(lay.axes) == lay.ndim == len(lay.lo) == len(lay.hi) == len(lay.periodic)
    assert np.all(lay.hi[lay.periodic] == TWO_PI) and np.all(lay.lo == 0.0)
    assert lay.axes[0] == "theta_i" and lay.hi[0] == lay.theta_max
