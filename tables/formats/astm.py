"""Cornell ASTM E1392-style BRDF text files into :class:`tables.samples.ScatteredSamples`.

Layout: ``KEY value`` header lines (``NUM_POINTS n``, ``VARS theta_i,phi_i,theta_s,phi_s,
400nm,...``), then ``n`` comma-separated rows: four angles in radians (θ from the normal,
φ azimuth, scattered = outgoing) and one BRDF value (1/sr) per band.  The reader checks the
declared point count against the file length before allocating, each row's field count, that
angles are finite with θ in [0, π/2], and values finite; nothing is evaluated.

Reference: ASTM E1392-96, "Standard Practice for Angle Resolved Optical Scatter Measurements
on Specular or Diffuse Surfaces"; data of the Cornell Program of Computer Graphics
(Lafortune et al., SIGGRAPH 1997).
"""

from __future__ import annotations

import math
import os
import re

import numpy as np

from tables.errors import FormatError
from tables.formats._io import file_size
from tables.samples import ScatteredSamples

ANGLES = ("theta_i", "phi_i", "theta_s", "phi_s")
#: A text file larger than this is refused (bytes).
MAX_BYTES = 1 << 28
_BAND = re.compile(r"^(\d+(?:\.\d+)?)nm$")


def _header(path, lines):
    """Parse header lines up to the first numeric row: (dict, index of first data line)."""
    head: dict[str, str] = {}
    for i, line in enumerate(lines):
        s = line.strip()
        if not s:
            continue
        if s[0] in "+-.0123456789":
            return head, i
        key, _, value = s.partition(" ")
        head[key] = value.strip()
    raise FormatError(path, "data", "no data rows after the header")


def _columns(path, head):
    if "VARS" not in head:
        raise FormatError(path, "VARS", "missing header key")
    names = [v.strip() for v in head["VARS"].split(",") if v.strip()]
    if tuple(names[:4]) != ANGLES:
        raise FormatError(path, "VARS", f"must start with {','.join(ANGLES)}; got {names[:4]}")
    bands = []
    for v in names[4:]:
        m = _BAND.match(v)
        if not m:
            raise FormatError(path, "VARS", f"band {v!r} is not of the form '<number>nm'")
        bands.append(float(m.group(1)))
    if not bands:
        raise FormatError(path, "VARS", "no spectral bands")
    return bands


def read_astm(path: str | os.PathLike) -> ScatteredSamples:
    """Read a Cornell ASTM file into scattered samples (values in 1/sr, C = number of bands).

    Raises
    ------
    FormatError
        Missing/invalid NUM_POINTS or VARS, a point count the file cannot hold, a row with
        the wrong number of fields or a non-numeric/non-finite entry, or θ outside [0, π/2].
    """
    size = file_size(path)
    if size > MAX_BYTES:
        raise FormatError(path, "<file>", f"{size} bytes exceeds the {MAX_BYTES}-byte limit")
    with open(path, "r", encoding="ascii", errors="replace") as fh:
        lines = fh.read().splitlines()
    head, first = _header(path, lines)
    bands = _columns(path, head)
    ncol = 4 + len(bands)
    try:
        n = int(head.get("NUM_POINTS", ""))
    except ValueError:
        raise FormatError(path, "NUM_POINTS", f"not an integer: {head.get('NUM_POINTS')!r}") from None
    if n < 1 or n * (2 * ncol) > size:
        raise FormatError(path, "NUM_POINTS", f"{n} rows of {ncol} fields cannot fit in {size} bytes")
    rows = [ln for ln in lines[first:] if ln.strip()]
    if len(rows) != n:
        raise FormatError(path, "NUM_POINTS", f"declares {n} rows; the file has {len(rows)}")
    data = np.empty((n, ncol))
    for i, line in enumerate(rows):
        parts = line.split(",")
        if len(parts) != ncol:
            raise FormatError(path, f"row {i + 1}", f"has {len(parts)} fields; VARS declares {ncol}")
        try:
            data[i] = [float(p) for p in parts]
        except ValueError:
            raise FormatError(path, f"row {i + 1}", "contains a non-numeric field") from None
    if not np.all(np.isfinite(data)):
        raise FormatError(path, "values", "non-finite entries")
    for k in (0, 2):
        if np.any((data[:, k] < 0) | (data[:, k] > math.pi / 2 + 1e-6)):
            raise FormatError(path, ANGLES[k], "angles must lie in [0, π/2] radians")
    th = np.clip(data[:, [0, 2]], 0.0, math.pi / 2)
    return ScatteredSamples.from_angles(th[:, 0], data[:, 1], th[:, 1], data[:, 3], data[:, 4:],
                                        wavelengths_nm=tuple(bands),
                                        metadata={"source": os.fspath(path), "format": "astm", **head})
