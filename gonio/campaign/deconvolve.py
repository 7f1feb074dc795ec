"""``[output] deconvolve = true``: divide the instrument's cones out of a campaign's table (issue 14 sec. 5).

Every reading averages the BRDF over the beam cone and the detector's aperture cone.  With
this option the campaign's table is fitted through that forward model
(:func:`tables.deconvolve.deconvolve_table`: a damped Van Cittert iteration through the
instrument's own cubature) before it is stored; its provenance says so
(``provenance["deconvolution"]``: how, the cones, iterations, size of the correction), and
which nodes are measured and which filled stays as it was.

The cones are those of the instrument model, :func:`gonio.mockrig.mock_config` of
``[instrument.mock]`` (``divergence_deg``, ``aperture_deg``; 0 = the instrument's 0.1° and
0.5°).  With real ports those keys describe the hardware's cones: set them to what it is
built with.  The plans whose table nodes are their readings can be deconvolved:
:data:`DECONVOLVABLE` (a ``refine`` tree; a ``half_diff``, ``grid`` or ``scene`` table
aligned with its readings, ``param = "auto"``).
"""

from __future__ import annotations

import math
from typing import Any, Mapping

from gonio.errors import CampaignError
from sim.instrument import InstrumentConfig

#: Plan kinds whose table can be deconvolved (the gridded ones with ``[output] param = "auto"``).
DECONVOLVABLE = ("refine", "half_diff", "grid", "scene")


def deconvolve_problem(spec: Mapping[str, Any], where: str) -> str:
    """Why ``[output] deconvolve`` cannot apply to this campaign ("" when it can)."""
    out, kind = spec.get("output", {}), spec.get("plan", {}).get("kind")
    if not out.get("deconvolve"):
        return ""
    if kind not in DECONVOLVABLE:
        return (f"{where}.deconvolve: the {kind!r} plan's table is not made of its readings at its nodes; "
                f"deconvolution applies to {', '.join(DECONVOLVABLE)}")
    if kind != "refine" and out.get("param", "auto") != "auto":
        return (f"{where}.deconvolve: with param {out['param']!r} the readings are kernel-gridded, not at the "
                f"nodes; leave param \"auto\" to deconvolve")
    return ""


def cones(config: InstrumentConfig) -> tuple[float, float]:
    """The beam's and the detector's cone half-angles (rad) of an instrument."""
    return float(config.source.divergence), float(config.detector.aperture_half_angle)


def deconvolved(table: Any, config: InstrumentConfig, truth: Any = None) -> tuple[Any, str]:
    """``table`` with the cones of ``config`` divided out, and a summary line.

    Parameters
    ----------
    table : RefinedTable or Table
        Built from the campaign's readings.
    config : InstrumentConfig
        The instrument the readings were taken with (its cones).
    truth : BRDF, optional
        The simulated sample: the line then gives the error against it before and after.
    """
    from tables.deconvolve import deconvolve_table
    from tables.errors import DeconvolutionError

    beam, aperture = cones(config)
    try:
        out, rep = deconvolve_table(table, beam, aperture)
    except DeconvolutionError as exc:
        raise CampaignError(f"deconvolution of the table: {exc}") from None
    line = (f"deconvolution   cones {math.degrees(beam):g}° / {math.degrees(aperture):g}°: {rep.iterations} "
            f"step(s) ({rep.stopped}), correction {100 * rep.correction:.3f} % RMS (max {100 * rep.correction_max:.2f} "
            f"%), {rep.wall_s:.1f} s wall")
    if truth is not None:
        from tables.metrics import cosine_weighted_rel_rmse, sample_pairs

        wi, wo = sample_pairs(1 << 14, seed=0)
        f = truth.eval(wi, wo)
        before, after = (cosine_weighted_rel_rmse(f, t.eval(wi, wo), wi[:, 2]) for t in (table, out))
        line += f"; error against the sample {100 * before:.3f} % -> {100 * after:.3f} %"
    return out, line


__all__ = ["DECONVOLVABLE", "deconvolve_problem", "cones", "deconvolved"]
