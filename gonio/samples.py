"""Build the sample a campaign measures: an analytic model or a measured data set.

The sample spec of ``shared/DESIGN.md`` holds exactly one of ``model = ...`` (analytic, see
:func:`sim.brdf.from_spec`) or one measured source:

``table = "path.h5"``  a table stored by this project (optional ``name``: which table)
``merl = "x.binary"``  a MERL isotropic table
``rgl = "x.bsdf"``     an RGL-EPFL tensor file (Dupuy & Jakob 2018)
``astm = "x.astm"``    Cornell ASTM scattered samples, gridded into a halfdiff3 table
                       (optional ``resolution = [n_theta_h, n_theta_d, n_phi_d]``)

Relative paths are resolved against ``base_dir`` (the campaign file's folder).  Measured
sources accept ``method = "nearest" | "linear" | "cubic"`` where they are tables.
"""

from __future__ import annotations

import pathlib
from typing import Any, Mapping

from sim.brdf import BRDF, from_spec
from sim.errors import SpecError

MEASURED_KEYS = ("table", "merl", "rgl", "astm")
#: Default half/difference grid (θh, θd, φd cells) for scattered ASTM samples: 1439 readings
#: support about this many cells.
ASTM_RESOLUTION = (16, 16, 16)


def _path(spec: Mapping[str, Any], key: str, base_dir: pathlib.Path, where: str) -> pathlib.Path:
    value = spec[key]
    if not isinstance(value, str) or not value:
        raise SpecError(f"{where}.{key}", f"must be a file path (string); got {value!r}")
    path = pathlib.Path(value)
    path = path if path.is_absolute() else base_dir / path
    if not path.is_file():
        raise SpecError(f"{where}.{key}", f"file not found: {path}")
    return path


def _check_keys(spec: Mapping[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(spec) - allowed)
    if unknown:
        raise SpecError(f"{where}.{unknown[0]}", f"unknown key (allowed here: {', '.join(sorted(allowed))})")


def _measured(spec: Mapping[str, Any], key: str, base_dir: pathlib.Path, where: str) -> BRDF:
    path = _path(spec, key, base_dir, where)
    method = spec.get("method", "linear")
    if key == "rgl":
        from tables.formats.rgl import read_rgl

        _check_keys(spec, {"rgl"}, where)
        return read_rgl(path)
    if key == "merl":
        from tables.formats.merl import read_merl

        _check_keys(spec, {"merl", "method"}, where)
        return read_merl(path, method=method)
    if key == "astm":
        from tables.formats.astm import read_astm
        from tables.gridding import grid
        from tables.param import halfdiff3

        _check_keys(spec, {"astm", "method", "resolution"}, where)
        n_h, n_d, n_phi = spec.get("resolution", ASTM_RESOLUTION)
        return grid(read_astm(path), halfdiff3(n_h, n_d, n_phi), method=method, name=path.stem)
    import tables

    _check_keys(spec, {"table", "name", "method"}, where)
    found = tables.open(path)
    names = sorted(found)
    name = spec.get("name")
    if name is None:
        if len(names) != 1:
            raise SpecError(f"{where}.name", f"{path} holds {len(names)} tables {names}; name one")
        name = names[0]
    if name not in names:
        raise SpecError(f"{where}.name", f"no table {name!r} in {path}; it holds {names}")
    return found[name].with_method(method)


def sample_from_spec(spec: Mapping[str, Any], base_dir: str | pathlib.Path = ".", where: str = "sample") -> BRDF:
    """The BRDF a sample spec names (analytic or measured).

    Raises
    ------
    SpecError
        Neither or several of ``model``/``table``/``merl``/``rgl``/``astm``, a missing file,
        or any problem :func:`sim.brdf.from_spec` or the file readers report.
    """
    if not isinstance(spec, Mapping):
        raise SpecError(where, f"must be a table; got {type(spec).__name__}")
    sources = [k for k in ("model",) + MEASURED_KEYS if k in spec]
    if len(sources) != 1:
        raise SpecError(where, f"must hold exactly one of model, {', '.join(MEASURED_KEYS)}; got {sources or 'none'}")
    if sources[0] == "model":
        return from_spec(spec, where)
    try:
        return _measured(spec, sources[0], pathlib.Path(base_dir), where)
    except SpecError:
        raise
    except ValueError as exc:  # TableError / FormatError are ValueErrors naming the file
        raise SpecError(f"{where}.{sources[0]}", str(exc)) from None
