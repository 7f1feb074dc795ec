"""Scenes: the (wi, wo) pairs a rendered scene will ever ask a BRDF for.

A scene is a small TOML table: a camera, point lights and objects (spheres, planes or
explicit points with their normals).  Every shading point p with normal n, tangent t that
the camera sees (n·(c - p) > 0) and a light lights (n·(l - p) > 0) queries

    wi = R (l - p)/|l - p|,   wo = R (c - p)/|c - p|,   R = rows (t, n × t, n),

in its local frame (``shared/DESIGN.md``).  Shadowing between objects is ignored, which can
only add queries.  :func:`gonio.plans.cover` picks the measurement poses: the nodes of a
half/difference table that the multilinear interpolation of each query blends (its cell's
2^D corners), so the table answers every query from measured nodes.

Example
-------
>>> spec = {"camera": {"position": [0, 0, 5]}, "lights": [{"position": [3, 0, 4]}],
...         "objects": [{"shape": "sphere", "samples": 500}], "tolerance_deg": 3.0}
>>> scene = parse_scene(spec)
>>> from gonio.plans import cover
>>> cov = cover(scene)
>>> bool(cov.fraction < 0.1)
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray

from gonio.errors import SceneError
from gonio.plans.symmetry import Symmetry
from gonio.poses import from_directions
from gonio.schema import Field, check

Array = NDArray[np.float64]


def _vec3(value: Any) -> str | None:
    ok = isinstance(value, list) and len(value) == 3
    ok = ok and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in value)
    return None if ok else "must be a list of 3 finite numbers"


def _vec_list(value: Any) -> str | None:
    if not value:
        return "must be a non-empty list of [x, y, z] lists"
    bad = [j for j, v in enumerate(value) if _vec3(v)]
    return f"item {bad[0]} must be a list of 3 finite numbers" if bad else None


def _nonzero(value: Any) -> str | None:
    return "must not be the zero vector" if not any(value) else None


def _pair(name: str):
    return lambda v: None if len(v) == 2 else f"must be [{name}]"


def _direction(v: Any) -> str | None:
    return _vec3(v) or _nonzero(v)


POINT = dict(kind=list, check=_vec3)
SCENE = {
    "tolerance_deg": Field(float, default=2.0, lo=0.05, hi=30.0, doc="angular tolerance of every query"),
    "isotropic": Field(bool, default=True, doc="the material is isotropic: fix φi = 0"),
    "reciprocal": Field(bool, default=False, doc="the material is reciprocal: measure one of (wi, wo), (wo, wi)"),
    "camera": Field(dict), "lights": Field(list), "objects": Field(list),
}
CAMERA = {"position": Field(**POINT)}
LIGHT = {"type": Field(str, default="point", choices=("point",)), "position": Field(**POINT)}
SHAPES = {
    "sphere": {
        "center": Field(list, default=[0.0, 0.0, 0.0], check=_vec3),
        "radius": Field(float, default=1.0, lo=1e-9),
        "samples": Field(int, default=1000, lo=1, hi=10**6),
    },
    "plane": {
        "center": Field(list, default=[0.0, 0.0, 0.0], check=_vec3),
        "normal": Field(list, default=[0.0, 0.0, 1.0], check=_direction),
        "tangent": Field(list, default=[1.0, 0.0, 0.0], check=_direction),
        "size": Field(list, default=[2.0, 2.0], items=float, lo=1e-9, check=_pair("width, height")),
        "samples": Field(list, default=[20, 20], items=int, lo=1, hi=2000, check=_pair("nu, nv")),
    },
    "points": {"positions": Field(list, check=_vec_list), "normals": Field(list, check=_vec_list)},
}


@dataclass(frozen=True)
class Scene:
    """A parsed scene: shading points and the camera and light positions (scene units).

    Attributes
    ----------
    points, normals, tangents : ndarray, shape (P, 3)
        Shading points with unit normals and unit tangents (tangent ⟂ normal).
    camera : ndarray, shape (3,)
    lights : ndarray, shape (L, 3)
    tolerance : float
        Angular tolerance (rad).
    symmetry : Symmetry
        What the material lets the plan fold (isotropy, reciprocity).
    """

    points: Array
    normals: Array
    tangents: Array
    camera: Array
    lights: Array
    tolerance: float
    symmetry: Symmetry


def tangents(normals: Array, hint: Array | None = None) -> Array:
    """Unit tangents ⟂ normals: the hint (or x, or y near the x axis) projected."""
    t = np.broadcast_to(np.array([1.0, 0.0, 0.0]) if hint is None else hint, normals.shape).copy()
    near = np.abs(np.einsum("ij,ij->i", t, normals)) > 0.99
    t[near] = [0.0, 1.0, 0.0]
    t -= np.einsum("ij,ij->i", t, normals)[:, None] * normals
    return t / np.linalg.norm(t, axis=1, keepdims=True)


def _unit(v: Array) -> Array:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _sphere(obj: Mapping[str, Any]) -> tuple[Array, Array, Array]:
    """Fibonacci points on the sphere (Gonzalez 2010, "Measurement of areas on a sphere")."""
    n = obj["samples"]
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = math.pi * (3.0 - math.sqrt(5.0)) * k
    r = np.sqrt(1.0 - z * z)
    normals = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    return np.asarray(obj["center"], float) + obj["radius"] * normals, normals, tangents(normals)


def _plane(obj: Mapping[str, Any]) -> tuple[Array, Array, Array]:
    n = _unit(np.asarray(obj["normal"], float))
    t = tangents(n[None], np.asarray(obj["tangent"], float))[0]
    b = np.cross(n, t)
    (w, h), (nu, nv) = obj["size"], obj["samples"]
    u, v = np.meshgrid((np.arange(nu) + 0.5) / nu - 0.5, (np.arange(nv) + 0.5) / nv - 0.5, indexing="ij")
    pts = np.asarray(obj["center"], float) + (w * u.reshape(-1, 1)) * t + (h * v.reshape(-1, 1)) * b
    return pts, np.tile(n, (len(pts), 1)), np.tile(t, (len(pts), 1))


def _points(obj: Mapping[str, Any], where: str) -> tuple[Array, Array, Array]:
    pts, normals = np.asarray(obj["positions"], float), np.asarray(obj["normals"], float)
    if pts.shape != normals.shape or np.any(np.linalg.norm(normals, axis=1) == 0):
        raise SceneError([f"{where}.normals: need one non-zero normal per position ({len(pts)}); got {len(normals)}"])
    normals = _unit(normals)
    return pts, normals, tangents(normals)


def _table_list(value: Any, schema: Mapping[str, Field], where: str, problems: list[str]) -> list[dict]:
    if not isinstance(value, list) or not value:
        problems.append(f"{where}: must be a non-empty list of tables")
        return []
    out = []
    for j, item in enumerate(value):
        sub = f"{where}[{j}]"
        if isinstance(item, Mapping) and item.get("shape") in SHAPES:
            rest = {k: v for k, v in item.items() if k != "shape"}
            parsed, more = check(rest, SHAPES[item["shape"]], sub)
            parsed["shape"] = item["shape"]
        elif schema is not None:
            parsed, more = check(item, schema, sub)
        else:
            got = item.get("shape") if isinstance(item, Mapping) else item
            parsed, more = {}, [f"{sub}.shape: must be one of {', '.join(map(repr, SHAPES))}; got {got!r}"]
        problems += more
        out.append(parsed)
    return out


def parse_scene(spec: Mapping[str, Any], where: str = "scene") -> Scene:
    """Validate a scene table and build its shading points.

    Raises
    ------
    SceneError
        With every problem, each naming its key path (``scene.objects[1].radius: ...``).
    """
    top, problems = check(spec, SCENE, where)
    camera, more = check(top.get("camera", {}), CAMERA, f"{where}.camera") if "camera" in top else ({}, [])
    problems += more
    lights = _table_list(top.get("lights"), LIGHT, f"{where}.lights", problems) if "lights" in top else []
    objects = _table_list(top.get("objects"), None, f"{where}.objects", problems) if "objects" in top else []
    if problems:
        raise SceneError(problems)
    builders = {"sphere": _sphere, "plane": _plane}
    parts = [builders[o["shape"]](o) if o["shape"] in builders else _points(o, f"{where}.objects[{j}]")
             for j, o in enumerate(objects)]
    pts, normals, tangents = (np.concatenate([p[k] for p in parts]) for k in range(3))
    return Scene(pts, normals, tangents, np.asarray(camera["position"], float),
                 np.asarray([l["position"] for l in lights], float), math.radians(top["tolerance_deg"]),
                 Symmetry(reciprocal=top["reciprocal"], isotropic=top["isotropic"]))


def queries(scene: Scene) -> Array:
    """Every (wi, wo) the scene asks for, as poses ``(Q, 4)`` (rad) in each point's local frame.

    One query per (visible shading point, light lighting it).
    """
    to_cam = _unit(scene.camera - scene.points)
    bitangents = np.cross(scene.normals, scene.tangents)
    frame = np.stack([scene.tangents, bitangents, scene.normals], axis=1)  # (P, 3, 3) rows t, b, n
    wo = np.einsum("pij,pj->pi", frame, to_cam)
    out = []
    for light in scene.lights:
        wi = np.einsum("pij,pj->pi", frame, _unit(light - scene.points))
        seen = (wi[:, 2] > 0.0) & (wo[:, 2] > 0.0)
        out.append(from_directions(wi[seen], wo[seen]))
    return np.concatenate(out) if out else np.zeros((0, 4))


__all__ = ["Scene", "parse_scene", "queries", "tangents", "SCENE", "SHAPES"]
