"""A small vectorized renderer: a unit sphere of any BRDF under a point light or an environment.

Scene (world frame): an orthographic camera on +z looking down -z sees the unit sphere at
the origin; pixel (row, col) of a ``size`` x ``size`` image hits the sphere at
x = (col + ½)/size·2 - 1, y = 1 - (row + ½)/size·2, n = (x, y, sqrt(1 - x² - y²)), and the
view direction is wo = (0, 0, 1).  At each hit the local shading frame has z = n and
x = the tangent t ∝ ŷ × n (x̂ × n where n is nearly ±ŷ), as DESIGN prescribes for eval.

* Point light at position p with intensity I (W/sr): L = f(wi, wo) I cosθi / d², with
  wi = (p - x)/d (the rendering equation with a point source, Kajiya 1986, Eq. 1).
* Environment: a lat-long radiance map (H, W, C), polar axis +y, φ from +z toward +x;
  L = Σ_texels f(wi, wo) L_env(wi) cosθi dω with dω = sinθ (π/H)(2π/W) (a deterministic
  midpoint rule, the same for every BRDF, so images of two BRDFs compare fairly).

Images are (size, size, C) float64 radiance, 0 off the sphere; :func:`write_exr` stores
them as OpenEXR float32 (ZIP) through :mod:`tables.exr`.

References
----------
J. Kajiya, "The Rendering Equation", SIGGRAPH 1986.
"""

from __future__ import annotations

import math
import os

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.brdf.base import BRDF
from tables.exr import channel_names, layer_image, read_exr, write_exr

#: Pixels per chunk of the environment renderer (chunk x texels evaluations at once).
PIXEL_CHUNK = 256


def sphere_hits(size: int) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """Pixels covered by the sphere (size, size) and their unit normals (P, 3), row-major."""
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    x, y = np.meshgrid(c, -c)
    r2 = x * x + y * y
    inside = r2 < 1.0
    n = np.stack([x[inside], y[inside], np.sqrt(1.0 - r2[inside])], axis=-1)
    return inside, n / np.linalg.norm(n, axis=-1, keepdims=True)


def shading_frames(n: NDArray) -> tuple[NDArray, NDArray]:
    """Tangent t and bitangent b = n × t for unit normals (P, 3): two (P, 3) arrays."""
    ref = np.where(np.abs(n[:, 1:2]) > 0.999, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t = np.cross(ref, n)
    t /= np.linalg.norm(t, axis=-1, keepdims=True)
    return t, np.cross(n, t)


def to_local(w: NDArray, t: NDArray, b: NDArray, n: NDArray) -> NDArray[np.float64]:
    """World directions (..., P, 3) in the per-pixel frames (P, 3): (..., P, 3), renormalized."""
    local = np.stack([np.sum(w * t, -1), np.sum(w * b, -1), np.sum(w * n, -1)], axis=-1)
    return local / np.linalg.norm(local, axis=-1, keepdims=True)


def point_light_pairs(size: int, light: ArrayLike) -> tuple[NDArray[np.bool_], NDArray, NDArray, NDArray]:
    """What the point-light image asks of a BRDF: the sphere's pixels (size, size), and per
    hit pixel (K of them) the local wi, wo (K, 3) and the factor cosθi / d² (K,) (1/m²)."""
    inside, n = sphere_hits(size)
    t, b = shading_frames(n)
    d = np.asarray(light, dtype=np.float64) - n  # hit points are the normals (unit sphere)
    dist2 = np.sum(d * d, axis=-1)
    wi_world = d / np.sqrt(dist2)[:, None]
    wo_world = np.broadcast_to([0.0, 0.0, 1.0], n.shape)
    wi, wo = to_local(wi_world, t, b, n), to_local(wo_world, t, b, n)
    return inside, wi, wo, np.maximum(wi[:, 2], 0.0) / dist2


def render_point_light(brdf: BRDF, size: int = 128, light: ArrayLike = (2.0, 2.0, 3.0),
                       intensity: ArrayLike = 1.0) -> NDArray[np.float64]:
    """Radiance image of the sphere under a point light (see module docstring): (size, size, C)."""
    inside, wi, wo, scale = point_light_pairs(size, light)
    radiance = brdf.eval(wi, wo) * scale[:, None] * np.asarray(intensity, dtype=np.float64)
    img = np.zeros((size, size, brdf.channels))
    img[inside] = radiance
    return img


def environment_directions(height: int, width: int) -> tuple[NDArray, NDArray]:
    """Texel-centre directions (H·W, 3) of a lat-long map (polar axis +y) and solid angles (H·W,)."""
    theta = (np.arange(height) + 0.5) * math.pi / height
    phi = (np.arange(width) + 0.5) * 2.0 * math.pi / width
    t, p = np.meshgrid(theta, phi, indexing="ij")
    dirs = np.stack([np.sin(t) * np.sin(p), np.cos(t), np.sin(t) * np.cos(p)], axis=-1).reshape(-1, 3)
    d_omega = (np.sin(t) * (math.pi / height) * (2.0 * math.pi / width)).reshape(-1)
    return dirs, d_omega


def default_environment(height: int = 16, width: int = 32) -> NDArray[np.float64]:
    """A procedural sky (H, W, 3): blue-white gradient above, dim ground below, a bright sun texel."""
    dirs, _ = environment_directions(height, width)
    up = dirs[:, 1]
    sky = np.where(up[:, None] > 0.0, [0.4, 0.6, 1.0] + up[:, None] * np.array([0.4, 0.3, 0.0]),
                   [0.15, 0.12, 0.1])
    sun = np.array([0.5, 0.7, 0.5]) / np.linalg.norm([0.5, 0.7, 0.5])
    sky[int(np.argmax(dirs @ sun))] = [200.0, 190.0, 170.0]
    return sky.reshape(height, width, 3)


def render_environment(brdf: BRDF, env: ArrayLike | None = None, size: int = 64) -> NDArray[np.float64]:
    """Radiance image of the sphere lit by a lat-long environment (default :func:`default_environment`).

    ``env`` has shape (H, W, C) with C = ``brdf.channels`` (or 1, broadcast).  Returns
    (size, size, C).
    """
    env = default_environment() if env is None else np.asarray(env, dtype=np.float64)
    dirs, d_omega = environment_directions(env.shape[0], env.shape[1])
    radiance_in = env.reshape(-1, env.shape[-1]) * d_omega[:, None]  # (E, C) L dω
    inside, n = sphere_hits(size)
    t, b = shading_frames(n)
    out = np.zeros((n.shape[0], brdf.channels))
    for s in range(0, n.shape[0], PIXEL_CHUNK):
        sl = slice(s, s + PIXEL_CHUNK)
        k = n[sl].shape[0]
        wi = to_local(np.broadcast_to(dirs[:, None, :], (dirs.shape[0], k, 3)), t[sl], b[sl], n[sl])
        wo = to_local(np.broadcast_to([0.0, 0.0, 1.0], (k, 3)), t[sl], b[sl], n[sl])
        f = brdf.eval(wi, np.broadcast_to(wo, wi.shape))  # (E, k, C)
        out[sl] = np.einsum("ek,ekc,ec->kc", np.maximum(wi[..., 2], 0.0), f, radiance_in)
    img = np.zeros((size, size, brdf.channels))
    img[inside] = out
    return img


def write_image(path: str | os.PathLike, image: ArrayLike, brdf: BRDF | None = None) -> None:
    """Write an (H, W, C) radiance image as OpenEXR through :func:`tables.exr.write_exr`.

    Channel names are ``R, G, B`` / ``Y`` / per wavelength (:func:`tables.exr.channel_names`
    of ``brdf``, or by C alone when ``brdf`` is None).
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 3:
        raise ValueError(f"image must have shape (H, W, C); got {img.shape}")
    write_exr(path, {"": img}, _names(img.shape[-1], brdf), {"content": "sphere radiance (linear)"})


def read_image(path: str | os.PathLike, channels: int = 3, brdf: BRDF | None = None) -> NDArray[np.float32]:
    """Read an image written by :func:`write_image`: (H, W, C) float32."""
    data, _ = read_exr(path)
    return layer_image(data, "", _names(channels, brdf))


def _names(channels: int, brdf: BRDF | None) -> list[str]:
    if brdf is not None:
        return channel_names(brdf)
    return {3: ["R", "G", "B"], 1: ["Y"]}.get(channels, [f"c{k}" for k in range(channels)])
