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

A table answers a query with no valid cell around it (a blind pose never measured) with
the value of its nearest valid cell, so an image of it shows measured-looking values where
nothing was measured.  Images of a :class:`~tables.table.Table` therefore carry one more
channel, ``coverage`` (``<layer>.coverage``): the table's mask interpolated like its values,
1 where every cell around the pixel was measured, between 0 and 1 where some were, and 0
where the pixel was filled wholly from the nearest valid cell (or lies outside the disk).
Each export returns an :class:`Exported` with the number of such filled pixels.
"""

from __future__ import annotations

import math
import os
from typing import Any, NamedTuple, Sequence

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


#: Name of the coverage channel of a table's images (see the module docstring).
COVERAGE = "coverage"


class Exported(NamedTuple):
    """What an export wrote: the image(s), and how many pixels were filled from a neighbour."""

    data: Any  #: the image ``(H, W, C)`` (hemisphere, preview) or the layer names (slices)
    filled: int  #: pixels (slice nodes) with no valid cell around them, ``coverage`` 0
    pixels: int  #: pixels (slice nodes) that show a direction (inside the disk, above the horizon)


def coverage_table(brdf: BRDF) -> Table | None:
    """The coverage of a table as a one-channel table (its mask, every cell valid), or None
    for anything that is not a table (an analytic model covers every direction)."""
    if not isinstance(brdf, Table):
        return None
    mask = np.asarray(brdf.mask, dtype=np.float64)
    method = brdf.method if brdf.method == "nearest" else "linear"  # cubic has linear's support
    return Table(brdf.param, mask, np.ones(mask.shape, dtype=bool), method=method, name=f"{brdf.name}:coverage")


def _with_coverage(img: NDArray, cov: NDArray | None, inside: NDArray[np.bool_]) -> tuple[NDArray, int, int]:
    """``img`` with the coverage appended as a last channel; (image, filled pixels, pixels)."""
    if cov is None:
        return img, 0, int(np.count_nonzero(inside))
    cov = np.where(inside[..., None], np.clip(cov, 0.0, 1.0), 0.0)
    filled = int(np.count_nonzero(inside & (cov[..., 0] <= 0.0)))
    return np.concatenate([img, cov], axis=-1), filled, int(np.count_nonzero(inside))


def _disk(size: int) -> NDArray[np.bool_]:
    """Pixels of a hemisphere image that show a direction (see :func:`tables.table.hemisphere_image`)."""
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    x, y = np.meshgrid(c, -c)
    return x * x + y * y < 1.0


def _names(brdf: BRDF) -> list[str]:
    return channel_names(brdf) + ([COVERAGE] if isinstance(brdf, Table) else [])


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
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise ExportError(f"{path}: the folder {folder} does not exist")
    remove_stale_temps(path)
    tmp = temp_name(path, "exr")
    try:
        try:
            with OpenEXR.File(header, channels) as f:
                f.write(tmp)
        except RuntimeError as exc:  # the binding's only error type: unwritable folder, full disk
            raise ExportError(f"{path}: cannot write EXR: {exc}") from None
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


def export_halfdiff_slices(path: str | os.PathLike, table: Table, phi_d_indices: Sequence[int] | None = None
                           ) -> Exported:
    """One θh x θd layer per φd node of a halfdiff3 table (plus its coverage channel);
    returns the layer names, and the nodes (of all layers) that no valid cell supports."""
    if table.param.kind != "halfdiff3":
        raise ExportError(f"{path}: θh x θd slices need a halfdiff3 table; got {table.param.kind}")
    th, td, pd = table.param.axes
    idx = range(pd.size) if phi_d_indices is None else phi_d_indices
    cov = coverage_table(table)
    layers, filled, pixels = {}, 0, 0
    for j in idx:
        img, f, n = _with_coverage(table.slice(phi_d=float(pd.nodes[j])), cov.slice(phi_d=float(pd.nodes[j])),
                                   np.ones((th.size, td.size), dtype=bool))
        layers[f"phid_{j:03d}"], filled, pixels = img, filled + f, pixels + n
    attrs = {"kind": "halfdiff_slices", "rows": "theta_h (sqrt warp, node centres)", "columns": "theta_d",
             "phi_d_nodes_rad": ",".join(f"{pd.nodes[j]:.9g}" for j in idx), "units": table.units,
             "filled": float(filled)}
    write_exr(path, layers, _names(table), attrs)
    return Exported(list(layers), filled, pixels)


def _hemisphere(brdf: BRDF, cov: Table | None, wi: NDArray, size: int) -> tuple[NDArray, NDArray, int, int]:
    """(f_r image, image with coverage, filled pixels, pixels) of one hemisphere."""
    img = hemisphere_image(brdf, wi, size)
    inside = _disk(size) & (float(np.asarray(wi, float)[2]) > 0.0)
    full, filled, pixels = _with_coverage(img, None if cov is None else hemisphere_image(cov, wi, size), inside)
    return img, full, filled, pixels


def export_hemisphere(path: str | os.PathLike, brdf: BRDF, wi: NDArray, size: int = 128) -> Exported:
    """f_r over the outgoing hemisphere for one wi as a single-layer EXR (a table's with its
    coverage channel); returns the f_r image and the filled pixels."""
    img, full, filled, pixels = _hemisphere(brdf, coverage_table(brdf), wi, size)
    write_exr(path, {"": full}, _names(brdf),
              {"kind": "hemisphere", "wi": ",".join(f"{x:.9g}" for x in np.asarray(wi, float)),
               "mapping": "projected disk: x=(col+0.5)/size*2-1, y=1-(row+0.5)/size*2", "filled": float(filled)})
    return Exported(img, filled, pixels)


def export_preview(path: str | os.PathLike, brdf: BRDF, theta_i_deg: Sequence[float] = (0, 30, 60, 80),
                   size: int = 64) -> Exported:
    """Hemispheres for several incidence angles (φi = 0) side by side (a table's with its
    coverage channel); returns the f_r strip (size, n·size, C) and the filled pixels."""
    cov = coverage_table(brdf)
    tiles = [_hemisphere(brdf, cov, spherical_to_cartesian(math.radians(t), 0.0), size) for t in theta_i_deg]
    strip = np.concatenate([t[0] for t in tiles], axis=1)
    filled, pixels = sum(t[2] for t in tiles), sum(t[3] for t in tiles)
    write_exr(path, {"": np.concatenate([t[1] for t in tiles], axis=1)}, _names(brdf),
              {"kind": "preview", "theta_i_deg": ",".join(f"{t:g}" for t in theta_i_deg), "tile": float(size),
               "filled": float(filled)})
    return Exported(strip, filled, pixels)
