"""The report's figures, drawn with matplotlib (Agg) and returned as base64 PNG strings.

* :func:`lobes`: f_r·cosθo (1/sr) in the plane of incidence for several θi, polar, the
  table's interpolation, the truth and the readings taken in that plane.
* :func:`halfdiff_slices`: the θh x θd image per φd node of a ``halfdiff3`` table.
* :func:`hemispheres`: f_r over the outgoing hemisphere for several incident directions.
* :func:`renders`: a sphere under a point light and under an environment
  (:mod:`tables.render`), table and truth side by side with their relative error.

Cells without a measured neighbour are greyed out: the coverage of
:func:`tables.exr.coverage_table` (the table's mask interpolated like its values) below ½.
Multi-channel values are drawn as their mean over channels (stated on each figure).
"""

from __future__ import annotations

import base64
import io
import math
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

#: Incidences of the lobes and hemispheres (degrees).
THETA_I_DEG = (0.0, 30.0, 60.0, 75.0)
#: A lobe spanning more than this ratio (max / min > 0) is drawn on a log radial scale.
LOG_RANGE = 30.0
UNITS = "f_r (1/sr)"


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def png(fig: Any) -> str:
    """``fig`` as a base64 PNG string (the figure is closed)."""
    plt = _pyplot()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80, bbox_inches="tight")
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _mean(values: NDArray) -> NDArray:
    return np.asarray(values, dtype=np.float64).mean(axis=-1)


def _in_plane(theta_i: float, theta_o: NDArray) -> tuple[NDArray, NDArray]:
    """wi at φ = 0 and wo in the plane of incidence at signed θo (negative: φo = 180°)."""
    wi = np.array([math.sin(theta_i), 0.0, math.cos(theta_i)])
    wo = np.stack([np.sin(theta_o), np.zeros_like(theta_o), np.cos(theta_o)], axis=-1)
    return np.broadcast_to(wi, wo.shape), wo


def _plane_readings(readings: Any, theta_i: float, tol: float = math.radians(2.0)) -> tuple[NDArray, NDArray]:
    """Signed θo and f_r·cosθo of the readings at θi ± tol with wo in the plane of incidence."""
    if readings is None or not len(readings):
        return np.empty(0), np.empty(0)
    p = np.asarray(readings["commanded"])
    dphi = np.mod(p[:, 3] - p[:, 1], 2 * math.pi)
    forward = np.abs(np.sin(dphi)) < math.sin(tol)
    keep = (np.abs(p[:, 0] - theta_i) < tol) & (forward | (p[:, 2] < tol))
    sign = np.where(np.cos(dphi) > 0, 1.0, -1.0)
    return (sign * p[:, 2])[keep], (_mean(readings["value"]) * np.cos(p[:, 2]))[keep]


def lobes(table: Any, truth: Any, readings: Any = None, theta_i_deg: Sequence[float] = THETA_I_DEG) -> list[str]:
    """One polar figure per θi: f_r·cosθo in the plane of incidence (table, truth, readings)."""
    plt = _pyplot()
    theta_o = np.radians(np.linspace(-89.0, 89.0, 357))
    out = []
    for deg in theta_i_deg:
        wi, wo = _in_plane(math.radians(deg), theta_o)
        curves = {"table (interpolated)": _mean(table.eval(wi, wo)) * wo[:, 2]}
        if truth is not None:
            curves["truth (the sample)"] = _mean(truth.eval(wi, wo)) * wo[:, 2]
        t_read, v_read = _plane_readings(readings, math.radians(deg))
        fig = plt.figure(figsize=(3.4, 3.0))
        ax = fig.add_subplot(projection="polar")
        ax.set_theta_zero_location("N")
        ax.set_thetamin(-90)
        ax.set_thetamax(90)
        allv = np.concatenate([*curves.values(), v_read])
        pos = allv[allv > 0]
        top = float(pos.max()) if len(pos) else 1.0
        log = len(pos) and top / float(pos.min()) > LOG_RANGE
        for (label, v), style in zip(curves.items(), ("-", "--")):
            ax.plot(theta_o, np.maximum(v, top * 1e-4) if log else v, style, label=label)
        if len(t_read):
            ax.plot(t_read, np.maximum(v_read, top * 1e-4) if log else v_read, "k.", label="readings")
        if log:
            ax.set_rscale("log")
            ax.set_rlim(top * 1e-4, top * 1.5)
        ax.tick_params(axis="y", labelsize=6)
        ax.set_title(f"θi = {deg:g}°: f_r·cosθo (1/sr){', log scale' if log else ''}", fontsize=9)
        ax.legend(loc="lower center", bbox_to_anchor=(0.5, -0.25), fontsize=7, ncol=3)
        out.append(png(fig))
    return out


def _image(img: NDArray, cov: NDArray | None, title: str, extent: Any = None,
           labels: tuple[str, str] = ("", "")) -> str:
    """One colour-mapped image (log scale when it spans decades) with a colour bar in 1/sr;
    pixels of coverage < ½ are greyed out and named in the legend."""
    from matplotlib.colors import LogNorm
    from matplotlib.patches import Patch

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(4.0, 3.4))
    v = np.asarray(img, dtype=np.float64)
    pos = v[v > 0]
    norm = LogNorm(max(float(pos.max()) * 1e-4, float(pos.min())), float(pos.max())) \
        if len(pos) and pos.max() / pos.min() > LOG_RANGE else None
    shown = np.ma.masked_less_equal(v, 0.0) if norm is not None else v
    im = ax.imshow(shown, origin="lower", extent=extent, norm=norm, cmap="inferno", aspect="auto")
    fig.colorbar(im, ax=ax, label=UNITS)
    if cov is not None:
        grey = np.ma.masked_where(np.asarray(cov) >= 0.5, np.ones_like(v))
        ax.imshow(grey, origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1.6, alpha=0.75, aspect="auto")
        ax.legend(handles=[Patch(color="0.45", label="no measured cell (filled or blind)")], fontsize=7,
                  loc="upper right")
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_title(title, fontsize=9)
    return png(fig)


def halfdiff_slices(table: Any, max_slices: int = 8) -> list[tuple[str, str]]:
    """(label, PNG) of the θh x θd image at up to ``max_slices`` φd nodes; [] for other layouts."""
    from tables.exr import coverage_table

    if getattr(getattr(table, "param", None), "kind", "") not in ("halfdiff3", "halfdiff3u"):
        return []
    cov = coverage_table(table)
    th, td, pd = table.param.axes
    picks = np.unique(np.linspace(0, pd.size - 1, min(max_slices, pd.size)).round().astype(int))
    out = []
    for j in picks:
        node = float(pd.nodes[j])
        img = _mean(table.slice(phi_d=node)).T  # rows θd, columns θh
        c = None if cov is None else _mean(cov.slice(phi_d=node)).T
        label = f"φd = {math.degrees(node):.1f}°"
        out.append((label, _image(img, c, f"{label}: f_r over θh x θd (grid coordinates; mean of channels)",
                                  extent=(th.nodes[0], th.nodes[-1], math.degrees(td.nodes[0]),
                                          math.degrees(td.nodes[-1])),
                                  labels=(f"θh (grid coordinate, warp {th.warp})", "θd (°)"))))
    return out


def hemispheres(table: Any, theta_i_deg: Sequence[float] = THETA_I_DEG, size: int = 96) -> list[tuple[str, str]]:
    """(label, PNG) of f_r over the projected outgoing hemisphere for wi at each θi (φi = 0)."""
    from tables.exr import _disk, coverage_table
    from tables.table import hemisphere_image

    cov = coverage_table(table) if hasattr(table, "param") and hasattr(table, "mask") else None
    out = []
    for deg in theta_i_deg:
        t = math.radians(deg)
        wi = np.array([math.sin(t), 0.0, math.cos(t)])
        img = _mean(hemisphere_image(table, wi, size))[::-1]  # row 0 at y = -1 (origin "lower")
        c = None
        if cov is not None:  # outside the disk is no cell: not greyed
            c = np.where(_disk(size), _mean(hemisphere_image(cov, wi, size)), 1.0)[::-1]
        label = f"θi = {deg:g}°, φi = 0°"
        out.append((label, _image(img, c, f"{label}: f_r over the outgoing hemisphere (mean of channels)",
                                  extent=(-1, 1, -1, 1), labels=("wo x (projected disk; the light is at +x)",
                                                                   "wo y"))))
    return out


def _tone(img: NDArray, scale: float) -> NDArray:
    """Linear radiance to a displayable sRGB-like image (3 channels, γ 2.2, clipped)."""
    v = np.asarray(img, dtype=np.float64)
    rgb = np.repeat(v[..., :1], 3, axis=-1) if v.shape[-1] != 3 else v
    return np.clip(rgb / scale, 0.0, 1.0) ** (1 / 2.2)


def renders(table: Any, truth: Any, size: int = 96, env_size: int = 48) -> list[tuple[str, str]]:
    """(label, PNG) per light: table, truth (if known) and the relative error |t - r| / r."""
    from tables.render import default_environment, render_environment, render_point_light

    plt = _pyplot()
    out = []
    sky = default_environment()

    def lit(b: Any) -> NDArray:  # the sky in the BRDF's channels (its grey level unless RGB)
        return render_environment(b, sky if b.channels == 3 else sky.mean(axis=-1, keepdims=True), env_size)

    for label, draw in (("point light", lambda b: render_point_light(b, size)), ("environment", lit)):
        imgs = {"table": draw(table)}
        if truth is not None:
            imgs["truth (the sample)"] = draw(truth)
        ref = imgs.get("truth (the sample)", imgs["table"])
        scale = float(np.percentile(ref[ref > 0], 99)) if np.any(ref > 0) else 1.0
        fig, axes = plt.subplots(1, len(imgs) + (truth is not None), figsize=(3.3 * (len(imgs) + 1), 3.2))
        axes = np.atleast_1d(axes)
        for ax, (name, img) in zip(axes, imgs.items()):
            ax.imshow(_tone(img, scale))
            ax.set_title(f"{name}: {label}", fontsize=9)
            ax.axis("off")
        if truth is not None:
            a, b = _mean(imgs["table"]), _mean(ref)
            rel = np.where(b > 0, np.abs(a - b) / np.maximum(b, 1e-3 * max(float(b.max()), 1e-300)), 0.0)
            im = axes[-1].imshow(rel, cmap="viridis", vmin=0.0, vmax=max(float(np.percentile(rel, 99.5)), 1e-6))
            axes[-1].set_title("relative error |table - truth| / truth", fontsize=9)
            axes[-1].axis("off")
            fig.colorbar(im, ax=axes[-1], label="relative error (1)", fraction=0.046)
        out.append((label, png(fig)))
    return out
