"""What a ``scene`` campaign tells about its own scene: the error at the scene's pairs, and a render.

A scene plan is judged by the error it leaves where its scene looks (issue 14 sec. 3), so
the end of a scene campaign that simulates its sample adds to the summary

* the table's cosine-weighted relative RMSE against the sample at every (wi, wo) pair the
  scene asks for (:func:`gonio.scene.queries`), and at those the instrument can take
  (:func:`sim.instrument.geometry.reachable`: no plan can measure the rest);
* the share of those pairs whose every interpolation corner was measured
  (:func:`tables.support.support`);

and, with ``[output] scene_exr``, an OpenEXR image of the scene's first sphere
seen by the scene's camera under its first light (:func:`perspective_pairs`), rendered
from the table (layer ``measured``) and from the sample (layer ``truth``), with
``supported`` 1 where the table's value comes from measured nodes only and 0 where it was
filled.  A pixel asks for a pair between the scene's shading points, so it is supported
where the tolerance's cells cover it.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray

from gonio.errors import SceneError

#: Pixels per side of the scene render.
RENDER_SIZE = 128


def scene_pairs(scene_spec: Mapping[str, Any]) -> tuple[NDArray, NDArray, NDArray]:
    """The scene's (wi, wo) pairs (Q, 3) x 2, and which the instrument can take (Q,)."""
    from gonio.poses import directions
    from gonio.scene import parse_scene, queries
    from sim.instrument import InstrumentConfig
    from sim.instrument.geometry import reachable

    poses = queries(parse_scene(scene_spec))
    wi, wo = directions(poses)
    return wi, wo, np.asarray(reachable(poses, InstrumentConfig()), dtype=bool)


def scene_lines(table: Any, sample: Any, scene_spec: Mapping[str, Any]) -> list[str]:
    """The summary lines of the module docstring."""
    from tables.metrics import cosine_weighted_rel_rmse
    from tables.support import support

    wi, wo, seen = scene_pairs(scene_spec)
    if not len(wi):
        return ["scene pairs     none: no shading point sees both its light and the camera"]
    f, g = sample.eval(wi, wo), table.eval(wi, wo)
    err_all = cosine_weighted_rel_rmse(f, g, wi[:, 2])
    err_seen = cosine_weighted_rel_rmse(f[seen], g[seen], wi[seen, 2]) if seen.any() else math.nan
    supported = np.asarray(support(table, wi, wo).measured, dtype=bool)
    return [f"scene pairs     {100 * err_seen:.3f} % at the {int(seen.sum())} of {len(wi)} pairs the instrument "
            f"can take ({100 * err_all:.3f} % at all of them); {int(supported.sum())} interpolated from measured "
            "nodes only"]


def _sphere_of(scene_spec: Mapping[str, Any]) -> tuple[NDArray[np.float64], float] | None:
    """Centre and radius of the scene's first sphere (the schema's defaults filled in), or None."""
    from gonio.scene import SHAPES
    from gonio.schema import check

    for obj in scene_spec.get("objects") or []:
        if obj.get("shape") == "sphere":
            full, _ = check(obj, SHAPES["sphere"], "sphere")
            return np.asarray(full["center"], dtype=np.float64), float(full["radius"])
    return None


def render_problem(scene_spec: Mapping[str, Any]) -> str:
    """Why the scene cannot be rendered ("" if it can): it needs a sphere, seen from outside."""
    sphere = _sphere_of(scene_spec)
    if sphere is None:
        return "scene_exr renders the scene's first sphere; the scene has none"
    centre, radius = sphere
    camera = np.asarray(scene_spec.get("camera", {}).get("position", [0.0, 0.0, 0.0]), dtype=np.float64)
    if np.linalg.norm(camera - centre) <= radius * (1.0 + 1e-9):
        return "scene_exr: the camera is inside (or on) the sphere it would render"
    return ""


def perspective_pairs(scene_spec: Mapping[str, Any], size: int) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """What the scene's camera sees of its first object (a sphere) under its first light.

    A pinhole camera at the scene's camera position looks at the sphere's centre with a
    square field of view that just holds the sphere; pixel (row, col) is a ray through the
    centre of its cell.  Returns the hit mask (size, size), and per hit pixel (K) the local
    wi, wo (K, 3) in the scene's own shading frames (:func:`gonio.scene.tangents`) and the
    point light's cosθi / d² (K,).
    """
    from gonio.scene import tangents

    problem = render_problem(scene_spec)
    if problem:
        raise SceneError([problem])
    centre, radius = _sphere_of(scene_spec)
    camera = np.asarray(scene_spec["camera"]["position"], dtype=np.float64)
    light = np.asarray(scene_spec["lights"][0]["position"], dtype=np.float64)
    forward = (centre - camera) / np.linalg.norm(centre - camera)
    right = np.cross(forward, [0.0, 1.0, 0.0] if abs(forward[1]) < 0.9 else [1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    half = math.tan(math.asin(min(radius / np.linalg.norm(centre - camera), 1.0)))  # the sphere's angular radius
    u = ((np.arange(size) + 0.5) / size * 2.0 - 1.0) * half
    ray = forward + u[None, :, None] * right - u[::-1][:, None, None] * up  # (size, size, 3)
    ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
    oc = camera - centre
    b = np.einsum("ijk,k->ij", ray, oc)
    disc = b * b - (oc @ oc - radius * radius)
    inside = disc > 0.0
    t = -b[inside] - np.sqrt(disc[inside])
    points = camera + t[:, None] * ray[inside]
    n = (points - centre) / radius
    tg = tangents(n)
    frame = np.stack([tg, np.cross(n, tg), n], axis=1)  # rows t, b, n
    to_light = light - points
    dist2 = np.sum(to_light * to_light, axis=-1)
    wi = np.einsum("kij,kj->ki", frame, to_light / np.sqrt(dist2)[:, None])
    wo = np.einsum("kij,kj->ki", frame, -ray[inside])
    return inside, wi, wo, np.where(wo[:, 2] > 0.0, np.maximum(wi[:, 2], 0.0), 0.0) / dist2


def write_scene_render(path: str, table: Any, sample: Any, scene_spec: Mapping[str, Any]) -> str:
    """Write the render of the module docstring; returns a note for the summary."""
    from tables.exr import channel_names, write_exr
    from tables.support import support

    inside, wi, wo, scale = perspective_pairs(scene_spec, RENDER_SIZE)
    lit = scale > 0.0
    layers = {}
    for name, brdf in (("measured", table), ("truth", sample)):
        img = np.zeros((RENDER_SIZE, RENDER_SIZE, table.channels))
        img[inside] = np.where(lit[:, None], brdf.eval(wi, wo), 0.0) * scale[:, None]
        layers[name] = img
    measured = np.asarray(support(table, wi, wo).measured, dtype=bool) & lit
    cover = np.zeros((RENDER_SIZE, RENDER_SIZE, table.channels))
    cover[inside] = measured[:, None]
    layers["supported"] = cover
    write_exr(path, layers, channel_names(table), {"content": "scene sphere: measured, truth, supported"})
    return (f"{path} (layers measured, truth, supported; {int(measured.sum())} of {int(lit.sum())} lit "
            "pixels from measured nodes)")


__all__ = ["scene_lines", "scene_pairs", "write_scene_render", "perspective_pairs", "render_problem", "RENDER_SIZE"]
