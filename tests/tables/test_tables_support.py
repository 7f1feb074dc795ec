"""tables.support: the nearest measured node of a query and whether only measured nodes were blended."""

from __future__ import annotations

import numpy as np
import pytest

from sim.brdf.base import DirectionError
from tables import Table
from tables.param import halfdiff3, spherical4
from tables.support import nearest_nodes, support


def _table(mask=None, method="linear"):
    param = spherical4(6, 12, 6, 12)
    values = np.ones(param.shape + (1,))
    return Table(param, values, mask, method=method)


def test_a_fully_measured_table_supports_every_query_within_half_a_cell():
    t = _table()
    rng = np.random.default_rng(0)
    wi = rng.normal(size=(500, 3)); wi[:, 2] = np.abs(wi[:, 2]); wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo = rng.normal(size=(500, 3)); wo[:, 2] = np.abs(wo[:, 2]); wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    s = support(t, wi, wo)
    assert s.measured.all()
    assert s.distance_deg.max() <= 0.5 * np.hypot(15.0, 30.0) + 1e-9  # half a 15° x 30° cell


def test_one_measured_node_is_found_from_far_and_is_blended_only_by_nearest():
    mask = np.zeros((6, 12, 6, 12), dtype=bool)
    mask[2, 0, 3, 6] = True
    t = _table(mask)
    param = t.param
    node = np.array([param.axes[d].nodes[i] for d, i in enumerate((2, 0, 3, 6))])
    wi, wo = param.directions(node[None, :])
    at = support(t, wi, wo)
    assert at.distance_deg[0] == pytest.approx(0.0, abs=1e-6)
    assert not at.measured[0]  # linear blends unmeasured neighbours too
    assert support(t.with_method("nearest"), wi, wo).measured[0]
    far_wi, far_wo = param.directions(np.array([[param.axes[0].nodes[5], param.axes[1].nodes[6],
                                                  param.axes[2].nodes[0], param.axes[3].nodes[0]]]))
    far = support(t, far_wi, far_wo)
    assert far.distance_deg[0] > 30.0 and not far.measured[0]
    np.testing.assert_allclose(far.node_wi[0], wi[0], atol=1e-12)
    np.testing.assert_allclose(far.node_wo[0], wo[0], atol=1e-12)


def test_shapes_follow_the_queries_and_bad_directions_are_refused():
    t = Table(halfdiff3(4, 4, 4), np.ones((4, 4, 4, 3)))
    wi = np.tile([0.0, 0.0, 1.0], (2, 5, 1))
    wo = np.tile([0.6, 0.0, 0.8], (2, 5, 1))
    s = support(t, wi, wo)
    assert s.distance_deg.shape == (2, 5) and s.measured.shape == (2, 5) and s.node_wi.shape == (2, 5, 3)
    with pytest.raises(DirectionError):
        support(t, [0.0, 0.0, 2.0], [0.0, 0.0, 1.0])


def test_nearest_nodes_wrap_on_a_periodic_axis():
    t = _table()
    phi = t.param.axes[1]
    rows = np.array([[0.0, phi.nodes[-1] + 0.9 * (phi.nodes[0] + phi.period - phi.nodes[-1]), 0.0, 0.0]])
    assert nearest_nodes(t.param.axes, rows)[0, 1] == 0  # past the last node, the first is nearer
