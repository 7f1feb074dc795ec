"""Linear combinations of BRDFs, f = Σ w_j f_j, with energy conservation enforced.

A mix of energy-conserving components conserves energy when the weights satisfy
w_j >= 0 and Σ w_j <= 1 (e.g. k_d + k_s + k_g <= 1 for a diffuse, a specular and a glossy
part): the albedo is then a convex combination (plus absorption) of albedos <= 1.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from sim.brdf.base import BRDF, CHUNK_ROWS, row_chunks, scalar_param
from sim.errors import ParameterError

#: Slack allowed on Σ w_j <= 1 for weights written as decimal fractions.
WEIGHT_SUM_TOLERANCE = 1e-9


class Mix(BRDF):
    """Weighted sum of BRDFs.

    Parameters
    ----------
    components : sequence of (weight, BRDF)
        Weights in [0, 1] with Σ w <= 1; components with one channel broadcast to the
        others' channel count.  Delta components are not allowed (a mix evaluates f_r).

    Raises
    ------
    ParameterError
        Negative weights, Σ w > 1 (naming the sum), mismatched channel counts, or a delta
        component.
    """

    def __init__(self, components: Sequence[tuple[float, BRDF]]) -> None:
        if not components:
            raise ParameterError("mix needs at least one component")
        weights = []
        for j, (w, brdf) in enumerate(components):
            weights.append(scalar_param(f"components[{j}].weight", w, 0.0, 1.0))
            if not isinstance(brdf, BRDF):
                raise ParameterError(f"components[{j}].brdf must be a BRDF; got {type(brdf).__name__}")
            if brdf.is_delta:
                raise ParameterError(f"components[{j}] is a delta model ({brdf!r}); a mix cannot hold deltas")
        total = float(np.sum(weights))
        if total > 1.0 + WEIGHT_SUM_TOLERANCE:
            raise ParameterError(
                f"mix weights sum to {total:.6g} > 1, which breaks energy conservation (k_d + k_s + k_g <= 1)"
            )
        counts = {b.channels for _, b in components} - {1}
        if len(counts) > 1:
            raise ParameterError(f"mix components have different channel counts: {[b.channels for _, b in components]}")
        self.channels = counts.pop() if counts else 1
        self.weights = tuple(weights)
        self.components = tuple(b for _, b in components)
        self.is_reciprocal = all(b.is_reciprocal for b in self.components)
        self.is_isotropic = all(b.is_isotropic for b in self.components)
        self.conserves_energy = all(b.conserves_energy for b in self.components)
        known = {b.wavelengths_nm for b in self.components} - {None}
        self.wavelengths_nm = known.pop() if len(known) == 1 else None  # only when the components agree

    def __repr__(self) -> str:
        parts = ", ".join(f"{w:g}*{b!r}" for w, b in zip(self.weights, self.components))
        return f"Mix({parts})"

    def _eval_rows(self, wi: NDArray, wo: NDArray, out: NDArray) -> None:
        # Evaluate in chunks so the scratch stays bounded whatever the number of rows.
        step = min(wi.shape[0], CHUNK_ROWS)
        scratch = {c: np.empty((step, c)) for c in {b.channels for b in self.components}}
        for rows in row_chunks(wi.shape[0]):
            acc = out[rows]
            acc[...] = 0.0
            for w, brdf in zip(self.weights, self.components):
                if w == 0.0:
                    continue
                buf = scratch[brdf.channels][: rows.stop - rows.start]
                brdf._eval_rows(wi[rows], wo[rows], buf)
                buf *= w
                acc += buf
