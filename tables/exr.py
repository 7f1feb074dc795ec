"""OpenEXR export of table slices, hemisphere images and previews (and reading them back).

Images are float32, ZIP-compressed scanline EXR written with the ``OpenEXR`` package.
Channel names follow the EXR layer convention ``<layer>.<channel>``: channels are ``R, G,
B`` for RGB tables, ``Y`` for one channel, and ``<wavelength>nm`` (or ``c<k>``) otherwise.
The header carries ``gonio_*`` string/float attributes describing the axes, so an image can
be mapped back to angles.

* :func:`export_halfdiff_slices`: for a ``halfdiff3`` table, one layer per φd node
  (``phid_<j>``), each a θh (rows) x θd (columns) image of f_r (1/sr) at the nodes.
* :func:`export_hemisphere`: f_r(wi, ·) over the projected outgoing hemisphere (see
  :func:`tables.table.hemisphere_image`).
* :func:`export_preview`: hemispheres for several incidence angles side by side, one layer
  per θi, for a quick look at any BRDF.
"""

from __future__ import annotations

import math
import os
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from sim.brdf.base import BRDF
from sim.geometry import spherical_to_cartesian
from tables.atomic import remove_stale_temps, replace, temp_name
from tables.errors import ExportError
from tables.table import Table, hemisphere_image


def channel_names(brdf: BRDF) -> list[str]:
    """EXR channel names for the channels of a BRDF (see the module docstring)."""
    c = brdf.channels
    if c == 3:
        return ["R", "G", "B"]
    if c == 1:
        return ["Y"]
    wl = getattr(brdf, "wavelengths_nm", None)
    if wl is not None and len(wl) == c:
        return [f"{w:g}nm" for w in wl]
    return [f"c{k}" for k in range(c)]


def write_exr(path: str | os.PathLike, layers: dict[str, NDArray], names: Sequence[str],
              attributes: dict[str, str | float] | None = None) -> None:
    """Write float images ``{layer: (H, W, C)}`` as channels ``layer.name`` ('' layer: bare names)."""
    import OpenEXR

    channels = {}
    shape = None
    for layer, img in layers.items():
        img = np.asarray(img, dtype=np.float32)
        if img.ndim != 3 or img.shape[2] != len(names):
            raise ExportError(f"{path}: layer {layer!r} must be (H, W, {len(names)}); got {img.shape}")
        if shape is not None and img.shape[:2] != shape:
            raise ExportError(f"{path}: layer {layer!r} is {img.shape[:2]}, others {shape}")
        shape = img.shape[:2]
        for k, name in enumerate(names):
            channels[f"{layer}.{name}" if layer else name] = np.ascontiguousarray(img[:, :, k])
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for key, value in (attributes or {}).items():
        header[f"gonio_{key}"] = value if isinstance(value, float) else str(value)
    path = os.fspath(path)
    remove_stale_temps(path)
    tmp = temp_name(path, "exr")
    try:
        with OpenEXR.File(header, channels) as f:
            f.write(tmp)
        replace(tmp, path)  # a kill mid-write leaves the old image or none, never half of one
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def read_exr(path: str | os.PathLike) -> tuple[dict[str, NDArray[np.float32]], dict[str, object]]:
    """Read an EXR back: ``({channel name: (H, W) float32}, {gonio attribute: value})``."""
    import OpenEXR

    try:
        with OpenEXR.File(os.fspath(path), separate_channels=True) as f:
            channels = {k: np.array(v.pixels) for k, v in f.channels().items()}
            attrs = {k[6:]: v for k, v in f.header().items() if k.startswith("gonio_")}
    except Exception as exc:  # noqa: BLE001 - the binding raises plain RuntimeError
        raise ExportError(f"{path}: cannot read EXR: {exc}") from None
    return channels, attrs


def layer_image(channels: dict[str, NDArray], layer: str, names: Sequence[str]) -> NDArray[np.float32]:
    """Stack the channels of one layer back into an (H, W, C) image."""
    keys = [f"{layer}.{n}" if layer else n for n in names]
    missing = [k for k in keys if k not in channels]
    if missing:
        raise ExportError(f"layer {layer!r}: missing channels {missing}")
    return np.stack([channels[k] for k in keys], axis=-1)


def export_halfdiff_slices(path: str | os.PathLike, table: Table, phi_d_indices: Sequence[int] | None = None) -> list[str]:
    """One θh x θd layer per φd node of a halfdiff3 table; returns the layer names."""
    if table.param.kind != "halfdiff3":
        raise ExportError(f"{path}: θh x θd slices need a halfdiff3 table; got {table.param.kind}")
    th, td, pd = table.param.axes
    idx = range(pd.size) if phi_d_indices is None else phi_d_indices
    layers = {f"phid_{j:03d}": table.slice(phi_d=float(pd.nodes[j])) for j in idx}
    attrs = {"kind": "halfdiff_slices", "rows": "theta_h (sqrt warp, node centres)", "columns": "theta_d",
             "phi_d_nodes_rad": ",".join(f"{pd.nodes[j]:.9g}" for j in idx), "units": table.units}
    write_exr(path, layers, channel_names(table), attrs)
    return list(layers)


def export_hemisphere(path: str | os.PathLike, brdf: BRDF, wi: NDArray, size: int = 128) -> NDArray[np.float64]:
    """f_r over the outgoing hemisphere for one wi as a single-layer EXR; returns the image."""
    img = hemisphere_image(brdf, wi, size)
    write_exr(path, {"": img}, channel_names(brdf),
              {"kind": "hemisphere", "wi": ",".join(f"{x:.9g}" for x in np.asarray(wi, float)),
               "mapping": "projected disk: x=(col+0.5)/size*2-1, y=1-(row+0.5)/size*2"})
    return img


def export_preview(path: str | os.PathLike, brdf: BRDF, theta_i_deg: Sequence[float] = (0, 30, 60, 80),
                   size: int = 64) -> NDArray[np.float64]:
    """Hemispheres for several incidence angles (φi = 0) side by side; returns (size, n·size, C)."""
    tiles = [hemisphere_image(brdf, spherical_to_cartesian(math.radians(t), 0.0), size) for t in theta_i_deg]
    strip = np.concatenate(tiles, axis=1)
    write_exr(path, {"": strip}, channel_names(brdf),
              {"kind": "preview", "theta_i_deg": ",".join(f"{t:g}" for t in theta_i_deg), "tile": float(size)})
    return strip
