"""PCA codec over a set of materials with the log-relative mapping of Nielsen et al. 2015.

Each material is the vector of its values at the N nodes of a parameterization (times C
channels), mapped by (Nielsen, Jensen & Ramamoorthi 2015, Sec. 4, Eq. 4)

    ρ̃(x) = ln( (f(x) c(x) + ε) / (f_ref(x) c(x) + ε) ),    c = cosθi cosθo,

with f_ref the per-entry median of the training set and ε = 1e-3.  A basis is the mean μ
plus the first k principal directions Q (k, N C) of the mapped training set (SVD).  A
material is then k coefficients a = Q (ρ̃ - μ) (:func:`encode_pca`), or is reconstructed
from a few measured nodes S by regularized least squares on the basis (Nielsen Eq. 6):

    a = argmin ||Q_S a - (ρ̃_S - μ_S)||² + η ||a||²

(:meth:`PCABasis.fit_cells`).  The nodes to measure are chosen greedily by QR with column
pivoting on Q (:meth:`PCABasis.sample_cells`), a stand-in for Nielsen's condition-number
optimisation of the sampling pattern.  Nodes below the horizon (c <= 0) are left out.

The basis is shared: an encoded material stores only its coefficients (``nbytes``), and
the basis (``basis.nbytes``) is written once per file under ``/pca_bases/<id>``.

References
----------
J. B. Nielsen, H. W. Jensen, R. Ramamoorthi, "On Optimal, Minimal BRDF Sampling for
Reflectance Acquisition", ACM TOG 34(6) (SIGGRAPH Asia 2015).
"""

from __future__ import annotations

import hashlib
import io
from typing import Any, Sequence

import h5py
import numpy as np
from numpy.typing import NDArray

from sim.brdf.base import BRDF
from tables.codecs.base import (
    EncodedTable, node_directions, payload_nbytes, read_array, read_param, table_like, write_array, write_param,
)
from tables.codecs.errors import CodecError, CodecFormatError
from tables.codecs.threads import single_threaded
from tables.param import Parameterization
from tables.precision import DEFAULT_DTYPE
from tables.table import Table

EPS = 1e-3
BASES_GROUP = "pca_bases"


class PCABasis:
    """Mean, principal directions and reference of the mapped training set.

    Attributes
    ----------
    param : Parameterization
    channels : int
    mean : ndarray, shape (N·C,)
    components : ndarray, shape (k, N·C), float32, orthonormal rows
    reference : ndarray, shape (N·C,)
        Median training value f_ref per entry (1/sr).
    cosines : ndarray, shape (N·C,)
        c = cosθi cosθo per entry (0 below the horizon).
    singular_values : ndarray, shape (k,)
    n_train : int
        Number of training materials (sets the prior variance σ_k²/(n - 1) of coefficient k).
    upper : ndarray, shape (N·C,), float32, optional
        Largest mapped training value per entry.  Reconstructions are clamped to it: near
        grazing (c -> 0) the inverse mapping amplifies small errors by ε/c, and without the
        clamp a material outside the training span (a 1e-3-rough metal) reconstructs with
        albedos of 40 and more.
    """

    def __init__(self, param: Parameterization, channels: int, mean: NDArray, components: NDArray,
                 reference: NDArray, singular_values: NDArray, eps: float = EPS, n_train: int = 2,
                 upper: NDArray | None = None) -> None:
        self.param, self.channels, self.eps, self.n_train = param, int(channels), float(eps), int(n_train)
        self.upper = None if upper is None else np.asarray(upper, dtype=np.float32)
        self.mean = np.asarray(mean, dtype=np.float32).astype(np.float64)  # as stored
        self.components = np.asarray(components, dtype=np.float32)
        self.reference = np.asarray(reference, dtype=np.float32)
        self.singular_values = np.asarray(singular_values, dtype=np.float64)
        wi, wo = node_directions(param)
        cos = np.clip(wi[:, 2], 0.0, None) * np.clip(wo[:, 2], 0.0, None)
        self.cosines = np.repeat(cos, self.channels)
        self.up = self.cosines > 0.0

    @property
    def n_components(self) -> int:
        return int(self.components.shape[0])

    @property
    def id(self) -> str:
        """Content hash naming the basis in a file."""
        h = hashlib.sha1(self.components[:, ::97].tobytes())
        h.update(self.mean[::97].tobytes())
        return h.hexdigest()[:16]

    def forward(self, values: NDArray) -> NDArray[np.float64]:
        """Log-relative mapping of flattened values ``(..., N·C)`` (or a subset, see ``index``)."""
        return self._forward(values, slice(None))

    def _forward(self, values: NDArray, index) -> NDArray[np.float64]:
        c, ref = self.cosines[index], self.reference[index].astype(np.float64)
        return np.log((np.maximum(values, 0.0) * c + self.eps) / (ref * c + self.eps))

    def inverse(self, mapped: NDArray) -> NDArray[np.float64]:
        """Inverse mapping ``(N·C,) -> (N·C,)`` values in 1/sr (0 below the horizon)."""
        c, ref = self.cosines, self.reference.astype(np.float64)
        num = np.exp(mapped) * (ref * c + self.eps) - self.eps
        return np.where(self.up, np.maximum(num, 0.0) / np.where(self.up, c, 1.0), 0.0)

    def project(self, values: NDArray, k: int | None = None) -> NDArray[np.float64]:
        """Coefficients of a full material (flattened values ``(N·C,)``) on the first k components."""
        k = self.n_components if k is None else k
        x = np.where(self.up, self.forward(values) - self.mean, 0.0)
        return self.components[:k].astype(np.float64) @ x

    def reconstruct(self, coefficients: NDArray) -> NDArray[np.float64]:
        """Flattened values ``(N·C,)`` from coefficients ``(k,)``."""
        k = coefficients.shape[0]
        mapped = self.mean + coefficients @ self.components[:k].astype(np.float64)
        if self.upper is not None:
            mapped = np.minimum(mapped, self.upper)
        return self.inverse(mapped)

    def sample_cells(self, n: int, k: int | None = None) -> NDArray[np.int64]:
        """``n`` node indices (flat, in ``param.shape``) to measure, by pivoted QR on the basis."""
        from scipy.linalg import qr

        k = self.n_components if k is None else k
        per_cell = self.components[:k].reshape(k, -1, self.channels).astype(np.float64)
        score = np.sqrt((per_cell ** 2).sum(axis=2))  # (k, N): cell importance per component
        score[:, ~self.up[:: self.channels]] = 0.0
        _, _, piv = qr(score, pivoting=True, mode="economic")
        order = list(piv[: min(n, piv.size)])
        if n > len(order):  # beyond k pivots: add cells by decreasing leverage
            lev = np.argsort(-(score ** 2).sum(axis=0))
            order += [int(i) for i in lev if i not in set(order)][: n - len(order)]
        return np.asarray(order[:n], dtype=np.int64)

    def prior_variance(self, k: int | None = None) -> NDArray[np.float64]:
        """Variance of each coefficient over the training set, σ_k² / (n_train - 1): (k,)."""
        k = self.n_components if k is None else k
        return self.singular_values[:k] ** 2 / max(self.n_train - 1, 1)

    def fit_cells(self, cells: NDArray, values: NDArray, k: int | None = None, eta: float = 0.1) -> NDArray:
        """Coefficients from measured values ``(n, C)`` at node indices ``cells`` (n,) (Nielsen Eq. 6).

        The Tikhonov term is scaled per component, η Σ a_k² / λ_k with λ_k the training
        variance of coefficient k (:meth:`prior_variance`): the MAP estimate for mapped
        measurement noise of variance η and a Gaussian prior learnt from the training set,
        so η is in nats² whatever the scale of the basis.
        """
        k = self.n_components if k is None else k
        cells = np.asarray(cells, dtype=np.int64)
        index = (cells[:, None] * self.channels + np.arange(self.channels)).reshape(-1)
        up = self.up[index]
        q = self.components[:k, index[up]].astype(np.float64).T  # (m, k)
        y = self._forward(np.asarray(values, dtype=np.float64).reshape(-1)[up], index[up]) - self.mean[index[up]]
        lhs = q.T @ q + eta * np.diag(1.0 / np.maximum(self.prior_variance(k), 1e-300))
        return np.linalg.solve(lhs, q.T @ y)

    def directions(self, cells: NDArray) -> tuple[NDArray, NDArray]:
        """Direction pairs ``(n, 3), (n, 3)`` of node indices: what a short campaign measures."""
        coords = self.param.node_coords().reshape(-1, self.param.ndim)[np.asarray(cells, dtype=np.int64)]
        return self.param.directions(coords)

    # ------------------------------------------------------------------ storage
    def to_hdf5(self, group: h5py.Group) -> None:
        write_param(group, self.param)
        group.attrs.update({"channels": self.channels, "eps": self.eps, "n_train": self.n_train})
        write_array(group, "mean", self.mean.astype(np.float32))
        write_array(group, "components", self.components)
        write_array(group, "reference", self.reference)
        write_array(group, "singular_values", self.singular_values)
        if self.upper is not None:
            write_array(group, "upper", self.upper)

    @classmethod
    def from_hdf5(cls, group: h5py.Group) -> "PCABasis":
        return cls(read_param(group), int(group.attrs["channels"]), read_array(group, "mean"),
                   read_array(group, "components"), read_array(group, "reference"),
                   read_array(group, "singular_values"), float(group.attrs["eps"]), int(group.attrs["n_train"]),
                   read_array(group, "upper") if "upper" in group else None)

    @property
    def nbytes(self) -> int:
        """Stored payload size of the basis in bytes (shared by every material encoded on it)."""
        with h5py.File(io.BytesIO(), "w") as f:
            self.to_hdf5(f.create_group("b"))
            return payload_nbytes(f["b"])


def training_brdfs(n_analytic: int = 30, seed: int = 0) -> list[BRDF]:
    """The training set: the 100 Ngan et al. (2005) presets plus ``n_analytic`` analytic samples.

    The analytic samples are Lambertian + GGX mixes (dielectric Fresnel, η in [1.3, 1.8])
    and GGX conductors (Au, Ag, Cu, Al), with α log-uniform in [0.02, 0.6] and diffuse
    albedos uniform in [0, 0.8], drawn with a fixed seed (all RGB).
    """
    from sim.brdf import Distribution, Lambertian, Microfacet, Mix, preset, preset_names
    from sim.fresnel import Fresnel

    rng = np.random.default_rng(seed)
    brdfs: list[BRDF] = [preset(name) for name in preset_names()]
    metals = ("Au", "Ag", "Cu", "Al")
    for j in range(n_analytic):
        alpha = float(np.exp(rng.uniform(np.log(0.02), np.log(0.6))))
        dist = Distribution("ggx", alpha, alpha)
        if j % 2:
            brdfs.append(Microfacet(dist, Fresnel.metal(metals[(j // 2) % len(metals)])))
        else:
            spec = Microfacet(dist, Fresnel.dielectric_eta(float(rng.uniform(1.3, 1.8))), [1.0, 1.0, 1.0])
            kd = rng.uniform(0.0, 0.8, 3)
            brdfs.append(Mix([(0.5, Lambertian(kd)), (0.5, spec)]))
    return brdfs


def material_matrix(brdfs: Sequence[BRDF], param: Parameterization) -> NDArray[np.float32]:
    """Values of each BRDF at the nodes of ``param``: ``(n_materials, N·C)`` float32."""
    wi, wo = node_directions(param)
    return np.stack([np.asarray(b.eval(wi, wo), dtype=np.float32).reshape(-1) for b in brdfs])


def build_basis(brdfs: Sequence[BRDF], param: Parameterization, n_components: int = 16,
                eps: float = EPS) -> PCABasis:
    """PCA basis of the training BRDFs tabulated on ``param`` (all with the same channel count)."""
    channels = {b.channels for b in brdfs}
    if len(channels) != 1:
        raise CodecError(f"training BRDFs must share one channel count; got {sorted(channels)}")
    if not 1 <= n_components <= len(brdfs):
        raise CodecError(f"n_components must lie in [1, {len(brdfs)}]; got {n_components!r}")
    with single_threaded():
        return _build(brdfs, param, n_components, eps, channels.pop())


def _build(brdfs, param, n_components, eps, channels) -> PCABasis:
    raw = material_matrix(brdfs, param)
    reference = np.median(raw, axis=0)
    stub = PCABasis(param, channels, np.zeros(raw.shape[1]), np.zeros((0, raw.shape[1])), reference,
                    np.zeros(0), eps)
    mapped = np.where(stub.up, stub.forward(raw), 0.0).astype(np.float32)
    mean = mapped.mean(axis=0, dtype=np.float64)
    centred = mapped - mean.astype(np.float32)
    gram = centred.astype(np.float64) @ centred.T.astype(np.float64)  # (n, n): cheap SVD route
    evals, evecs = np.linalg.eigh(gram)
    order = np.argsort(evals)[::-1][:n_components]
    sv = np.sqrt(np.maximum(evals[order], 0.0))
    comps = (evecs[:, order].T @ centred) / np.maximum(sv, 1e-300)[:, None]
    return PCABasis(param, stub.channels, mean, comps.astype(np.float32), reference, sv, eps, len(brdfs),
                    mapped.max(axis=0))


class PCATable(EncodedTable):
    """A material as coefficients on a shared :class:`PCABasis`."""

    codec = "pca"

    def _write(self, group: h5py.Group) -> None:
        write_array(group, "coefficients", self._coef.astype(np.float32))
        bases = group.file.require_group(BASES_GROUP)
        if self.basis.id not in bases:
            self.basis.to_hdf5(bases.create_group(self.basis.id))
        group.attrs["basis"] = f"/{BASES_GROUP}/{self.basis.id}"

    def _read(self, group: h5py.Group) -> None:
        self._coef = np.asarray(read_array(group, "coefficients"), dtype=np.float64)
        path = str(group.attrs.get("basis", ""))
        if path not in group.file:
            raise CodecFormatError(group.name, f"PCA basis {path!r} not found in the file")
        self.basis = PCABasis.from_hdf5(group.file[path])

    def decode(self, dtype: Any = DEFAULT_DTYPE) -> Table:
        values = self.basis.reconstruct(self._coef).reshape(self.param.shape + (self.channels,))
        return table_like(self.param, values, None, self.method, f"pca-{self._coef.size}", dtype)


def _values_on(table: BRDF, basis: PCABasis) -> NDArray[np.float64]:
    if isinstance(table, Table) and table.param.shape == basis.param.shape and \
            table.param.kind == basis.param.kind:
        values = np.asarray(table.values[...], dtype=np.float64)
        return np.where(table.mask[..., None], values, 0.0).reshape(-1)
    wi, wo = node_directions(basis.param)  # resample any BRDF onto the basis grid
    return np.asarray(table.eval(wi, wo), dtype=np.float64).reshape(-1)


def encode_pca(table: BRDF, basis: PCABasis, k: int | None = None, cells: NDArray | None = None,
               eta: float = 0.1) -> PCATable:
    """Encode a material on ``basis``: full projection, or a fit to the nodes ``cells`` only.

    Parameters
    ----------
    table : Table or BRDF
        The material; anything other than a table on the basis grid is resampled at its nodes.
    basis : PCABasis
    k : int, optional
        Components used (default all).
    cells : array_like of int, optional
        Flat node indices measured (e.g. :meth:`PCABasis.sample_cells`); only their values
        are used, through :meth:`PCABasis.fit_cells` with Tikhonov weight ``eta``.
    """
    if table.channels != basis.channels:
        raise CodecError(f"table has {table.channels} channels, basis {basis.channels}")
    k = basis.n_components if k is None else int(k)
    if not 1 <= k <= basis.n_components:
        raise CodecError(f"k must lie in [1, {basis.n_components}]; got {k!r}")
    values = _values_on(table, basis)
    if cells is None:
        coef = basis.project(values, k)
    else:
        cells = np.asarray(cells, dtype=np.int64)
        coef = basis.fit_cells(cells, values.reshape(-1, basis.channels)[cells], k, eta)
    params = {"k": k, "measured_cells": None if cells is None else int(cells.size), "eta": float(eta)}
    enc = PCATable(basis.param, basis.channels, getattr(table, "method", "linear"), params)
    enc._coef, enc.basis = coef.astype(np.float32).astype(np.float64), basis  # as stored
    return enc
