"""PCA codec (Nielsen et al. 2015 mapping): basis, projection, few-measurement reconstruction, storage."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from _codec_cases import RGL_NAMES, rgl_table, tabulate
from sim.brdf import preset, preset_names
from tables.codecs import CodecError, build_basis, encode, load, training_brdfs
from tables.codecs.pca import BASES_GROUP
from tables.metrics import compare

SHAPE = (20, 20, 30)
HELD_OUT = preset_names()[::10]  # 10 presets left out of the training set


@pytest.fixture(scope="module")
def basis():
    train = [b for b in training_brdfs(n_analytic=20) if getattr(b, "name", "") not in HELD_OUT]
    assert len(train) == 110
    return build_basis(train, tabulate(preset(HELD_OUT[0]), SHAPE).param, n_components=16)


def _err(ref, enc):
    return compare(ref, enc, n=20000, albedo=False)["cos_rel_rmse"]


def test_basis_is_orthonormal_and_ordered(basis):
    q = basis.components.astype(np.float64)
    assert np.allclose(q @ q.T, np.eye(basis.n_components), atol=1e-4)
    assert np.all(np.diff(basis.singular_values) <= 0.0)
    assert basis.nbytes > 0


def test_projection_improves_with_components_on_held_out_presets(basis):
    for name in HELD_OUT[:4]:
        table = tabulate(preset(name), SHAPE)
        errs = [_err(table, encode(table, "pca", basis=basis, k=k)) for k in (1, 4, 16)]
        assert errs[2] < errs[0]
        assert errs[2] < 0.35


def test_reconstruction_from_few_measured_cells(basis):
    cells = basis.sample_cells(60)
    assert len(set(cells.tolist())) == 60
    wi, wo = basis.directions(cells)
    assert np.all(wi[:, 2] > 0.0) and np.all(wo[:, 2] > 0.0)
    for name in HELD_OUT[1:5]:
        brdf = preset(name)
        table = tabulate(brdf, SHAPE)
        full = _err(table, encode(table, "pca", basis=basis))
        few = encode(table, "pca", basis=basis, cells=cells)
        assert _err(table, few) <= 2.0 * full + 0.1
        # the same coefficients from the measured BRDF at the sampled directions (a short campaign)
        coef = basis.fit_cells(cells, brdf.eval(wi, wo), eta=0.1)
        assert np.allclose(coef, few._coef, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("name", RGL_NAMES)
def test_real_rgl_materials_are_evaluation_targets(basis, name):
    table = rgl_table(name)  # on the shared 30x30x45 grid: resampled onto the basis grid
    one = _err(table, encode(table, "pca", basis=basis, k=1))
    sixteen = _err(table, encode(table, "pca", basis=basis, k=16))
    assert np.isfinite(sixteen) and sixteen < one


def test_materials_share_one_stored_basis(basis, tmp_path):
    a = encode(tabulate(preset(HELD_OUT[2]), SHAPE), "pca", basis=basis, k=12)
    b = encode(tabulate(preset(HELD_OUT[3]), SHAPE), "pca", basis=basis)
    assert a.nbytes == 12 * 4 and b.nbytes == 16 * 4  # float32 coefficients only
    with h5py.File(tmp_path / "p.h5", "w") as f:
        a.to_hdf5(f.create_group("a"))
        b.to_hdf5(f.create_group("b"))
        assert len(f[BASES_GROUP]) == 1
    with h5py.File(tmp_path / "p.h5", "r") as f:
        a2, b2 = load(f["a"]), load(f["b"])
    assert np.array_equal(a2.decode().values, a.decode().values)
    assert np.array_equal(b2.decode().values, b.decode().values)


def test_pca_rejects_bad_parameters(basis):
    table = tabulate(preset(HELD_OUT[0]), SHAPE)
    with pytest.raises(CodecError, match="k must"):
        encode(table, "pca", basis=basis, k=17)
    with pytest.raises(CodecError, match="n_components"):
        build_basis([preset(HELD_OUT[0])], table.param, n_components=3)
