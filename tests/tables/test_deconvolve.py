"""tables.deconvolve: the cones divided out of gridded and refined tables (issue 14 sec. 5)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sim.brdf import from_spec
from sim.geometry import spherical_to_cartesian
from sim.instrument.cubature import cone_average
from tables.deconvolve import HOW, deconvolve, deconvolve_table
from tables.errors import DeconvolutionError
from tables.param import halfdiff3
from tables.refined import FILLED, MEASURED, RefinedTable
from tables.refined.fill import refill
from tables.refined.layout import RefinedLayout
from tables.table import Table

DEG = math.pi / 180.0
BEAM, APERTURE = 2.0 * DEG, 3.0 * DEG  # wide cones: several degrees


def ggx(alpha: float):
    return from_spec({"model": "microfacet", "distribution": "ggx", "alpha": alpha, "fresnel": {"none": {}}})


def read_grid(truth, param, beam=BEAM, aperture=APERTURE):
    """A gridded table of cone-averaged readings at the nodes, and the point values there."""
    wi, wo = param.directions(param.node_coords())
    up = (wi[..., 2] > 0.0) & (wo[..., 2] > 0.0)
    m = np.zeros(param.shape + (truth.channels,))
    m[up] = cone_average(truth, wi[up], wo[up], beam, aperture, 1e-4, 1e-12)[0]
    point = np.where(up[..., None], truth.eval(wi, wo), 0.0)
    return Table(param, m, up, dtype=np.float64), point, up


@pytest.fixture(scope="module")
def narrow():
    """GGX α = 0.1 on a 16 x 4 x 4 half/difference grid read through 2° and 3° cones."""
    truth = ggx(0.1)
    raw, point, up = read_grid(truth, halfdiff3(16, 4, 4))
    return truth, raw, point, up


def node_error(values, point, up):
    return float(np.linalg.norm(values[up] - point[up]) / np.linalg.norm(point[up]))


def refined_table(f, theta_max=80 * DEG, blind=lambda x: np.zeros(len(x), dtype=bool), base=(3, 3, 3)):
    """An iso3 tree on a ``base`` grid, every cell split once and then the cells near the
    specular line once more; nodes at poses ``blind`` (coords -> bool) are blind."""
    t = RefinedTable.empty(RefinedLayout("iso3", theta_max), base, 3)

    def read():
        ids = np.flatnonzero(t.status == 0)
        x = t.coords_of(ids)
        t.set_readings(ids, f(t.poses_of(ids)), ~blind(x))

    read()
    t.refine(t.leaves())
    read()
    leaves = t.leaves()
    centre = t.layout.lo + t.span * (t.origin[leaves] + 0.5 * t.sizes(t.level[leaves]))
    near = leaves[(np.abs(centre[:, 0] - centre[:, 1]) < 20 * DEG) & (centre[:, 2] > 120 * DEG)]
    t.refine(near)
    read()
    return t


def pose_reader(truth, beam=BEAM, aperture=APERTURE):
    def f(poses):
        wi = spherical_to_cartesian(poses[:, 0], poses[:, 1])
        wo = spherical_to_cartesian(poses[:, 2], poses[:, 3])
        return cone_average(truth, wi, wo, beam, aperture, 1e-4, 1e-12)[0]
    return f


# --------------------------------------------------------------------------- gridded tables
def test_a_narrow_lobe_read_through_wide_cones_comes_closer_to_its_point_values(narrow):
    truth, raw, point, up = narrow
    before = node_error(raw.values, point, up)
    out, rep = deconvolve_table(raw, BEAM, APERTURE, max_iter=2)
    after = node_error(out.values, point, up)
    assert before > 0.3  # the cones do smear this lobe
    assert after < 0.7 * before, (before, after)
    assert rep.iterations == 2 and rep.correction > 0.1 and rep.points > 0
    assert np.all(np.isfinite(out.values)) and np.all(out.values >= 0.0)
    np.testing.assert_array_equal(out.mask, raw.mask)


def test_zero_cones_are_the_identity(narrow):
    _, raw, _, _ = narrow
    out, rep = deconvolve_table(raw, 0.0, 0.0, max_iter=5)
    np.testing.assert_array_equal(out.values, raw.values)
    assert rep.iterations == 0 and rep.stopped == "identity" and rep.correction == 0.0 and rep.points == 0
    t = refined_table(pose_reader(ggx(0.3)))
    back, rep = deconvolve_table(t, 0.0, 0.0)
    np.testing.assert_array_equal(back.values, t.values)
    assert rep.stopped == "identity"


def test_the_iteration_stops_at_its_tolerance_its_noise_or_its_cap(narrow):
    _, raw, _, up = narrow
    _, loose = deconvolve_table(raw, BEAM, APERTURE, max_iter=20, tol=0.05)
    assert loose.stopped == "tolerance" and 1 < loose.iterations < 20 and loose.steps[-1] <= 1.0
    assert all(a > b for a, b in zip(loose.steps, loose.steps[1:]))  # each step smaller than the last
    _, capped = deconvolve_table(raw, BEAM, APERTURE, max_iter=3, tol=1e-9)
    assert capped.stopped == "max_iter" and capped.iterations == 3 and len(capped.steps) == 3
    noisy = Table(raw.param, raw.values, raw.mask, uncertainty=np.full(raw.values.shape, 10.0), dtype=np.float64)
    _, quiet = deconvolve_table(noisy, BEAM, APERTURE, max_iter=10)
    assert quiet.stopped == "noise" and quiet.iterations == 1  # the first step is already below the noise
    _, none = deconvolve_table(raw, BEAM, APERTURE, max_iter=0)
    assert none.iterations == 0 and none.stopped == "max_iter" and none.correction == 0.0


def test_a_near_delta_lobe_at_grazing_poses_gives_no_nan_and_no_negative():
    truth = ggx(0.002)
    raw, _, _ = read_grid(truth, halfdiff3(8, 4, 2), 5 * DEG, 5 * DEG)
    out, rep = deconvolve_table(raw, 5 * DEG, 5 * DEG, max_iter=3, tol=1e-9)
    assert rep.iterations == 3
    assert np.all(np.isfinite(out.values)) and np.all(out.values >= 0.0)
    t = refined_table(pose_reader(truth, 5 * DEG, 5 * DEG), theta_max=90 * DEG,
                      blind=lambda x: x[:, 1] > 85 * DEG, base=(2, 2, 2))
    back, rep = deconvolve_table(t, 5 * DEG, 5 * DEG, max_iter=2, tol=1e-9, cubature_rtol=1e-2)
    assert np.all(np.isfinite(back.values)) and np.all(back.values >= 0.0) and rep.iterations == 2
    wi = spherical_to_cartesian(np.full(64, 89.9 * DEG), np.linspace(0, 2 * math.pi, 64))
    assert np.all(np.isfinite(back.eval(wi, wi[::-1]))) and np.all(back.eval(wi, wi[::-1]) >= 0.0)


# --------------------------------------------------------------------------- refined tables
def test_a_refined_table_keeps_its_status_and_its_filled_nodes_follow_the_correction():
    t = refined_table(pose_reader(ggx(0.2)), blind=lambda x: x[:, 1] > 70 * DEG)
    filled = t.status == FILLED
    assert filled.any() and (t.status == MEASURED).any()
    out, rep = deconvolve_table(t, BEAM, APERTURE)
    np.testing.assert_array_equal(out.status, t.status)
    assert not np.array_equal(out.values[filled], t.values[filled])  # they moved with the measured ones
    again = RefinedTable(out.layout, out.base, out.max_level, out.lattice, out.values.copy(), out.status,
                         out.origin, out.level, out.child, out.split, out.parent, out.corners)
    refill(again)
    np.testing.assert_allclose(again.values, out.values, rtol=1e-12, atol=0.0)
    prov = out.provenance["deconvolution"]
    assert prov["how"] == HOW and prov["iterations"] == rep.iterations == 1 and "deconvolution" not in t.provenance
    assert prov["aperture_deg"] == pytest.approx(3.0) and prov["nodes"] == int(np.sum(t.status == MEASURED))
    json.dumps(out.provenance)


def test_refill_reproduces_the_filled_values_the_tree_was_made_with():
    t = refined_table(lambda p: (1.0 + np.cos(p[:, 0]) * np.sin(p[:, 2]) + p[:, 3])[:, None],
                      blind=lambda x: (x[:, 1] > 60 * DEG) | (np.abs(x[:, 0] - x[:, 1]) < 5 * DEG))
    old = t.values.copy()
    assert np.sum(t.status == FILLED) > 10
    refill(t)
    np.testing.assert_allclose(t.values, old, rtol=1e-13, atol=0.0)


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("change, name", [
    ({"beam": -1e-3}, "beam"), ({"aperture": float("nan")}, "aperture"), ({"beam": 1.0}, "beam"),
    ({"omega": 2.0}, "omega"), ({"omega": 0.0}, "omega"), ({"max_iter": 1.5}, "max_iter"),
    ({"max_iter": -1}, "max_iter"), ({"max_iter": True}, "max_iter"), ({"tol": 0.0}, "tol"),
    ({"cubature_rtol": 0.5}, "cubature_rtol"), ({"measured": np.full((4, 1), np.inf)}, "measured"),
    ({"measured": np.ones((3, 1))}, "measured"), ({"measured": np.full((4, 1), np.nan)}, "measured"),
    ({"sigma": np.ones((4, 2))}, "sigma"), ({"sigma": -np.ones((4, 1))}, "sigma"), ({"rebuild": 3}, "rebuild"),
    ({"wo": np.ones((4, 2))}, "wo"),
])
def test_bad_arguments_raise_a_deconvolution_error_naming_them(change, name):
    wi = spherical_to_cartesian(np.full(4, 0.5), np.zeros(4))
    truth = ggx(0.3)
    args = {"wi": wi, "wo": wi * [-1, -1, 1], "measured": np.ones((4, 1)), "rebuild": lambda v: truth,
            "beam": 0.01, "aperture": 0.01, **change}
    with pytest.raises(DeconvolutionError, match=name):
        deconvolve(**args)


def test_a_table_of_another_kind_or_an_unknown_option_is_refused(narrow):
    with pytest.raises(DeconvolutionError, match="table must be a RefinedTable or a gridded Table"):
        deconvolve_table(ggx(0.3), 0.01, 0.01)
    with pytest.raises(DeconvolutionError, match="omgea: unknown option"):
        deconvolve_table(narrow[1], 0.01, 0.01, omgea=1.0)
    empty = RefinedTable.empty(RefinedLayout("iso3"), (2, 2, 2), 1)
    with pytest.raises(DeconvolutionError, match="pending nodes"):
        deconvolve_table(empty, 0.01, 0.01)
    assert issubclass(DeconvolutionError, ValueError)


def test_noisy_readings_below_zero_come_out_non_negative(narrow):
    _, raw, _, up = narrow
    noisy = raw.values.copy()
    noisy[up] -= 0.02  # dark-subtracted noise takes the dim nodes below 0
    assert np.any(noisy[up] < 0.0)
    out, _ = deconvolve_table(Table(raw.param, noisy, raw.mask, dtype=np.float64), BEAM, APERTURE)
    assert np.all(out.values[up] >= 0.0) and np.all(np.isfinite(out.values))
