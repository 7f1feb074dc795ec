"""Render the seed pearlescent pigment on a sphere: the interference colour shifts with angle.

Writes, into OUT (default ``pearlescent-render``):

* ``point_light_<angle>deg.exr`` and ``environment.exr``: the sphere's linear radiance
  (RGB) under a point light at several angles from the camera, and under the procedural
  sky of :func:`tables.render.default_environment`;
* ``pearlescent.png``: both, tone-mapped side by side, for a quick look;

and prints the chromaticity of the platelets' highlight (the sphere minus the same binder
and base without platelets, density 0) for each light: the highlight is seen at
θi = θo = half the light's angle, and the first-order interference maximum
2 n d cos θt = λ/2 of the TiO2 film moves to shorter wavelengths as the angle in the film
grows (Guillén et al. 2020, Sec. 3), so its colour shifts from one light to the next.

Run: ``.venv/bin/python examples/render_pearlescent.py [OUT] [--size 256]``.
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np

from sim.brdf import from_spec
from tables.render import default_environment, render_environment, render_point_light, write_image

#: Angles (deg) between the light and the camera: the platelets' highlight sits where the
#: sphere's normal halves that angle, so it is seen at θi = θo = half of each.
LIGHT_ANGLES = (0.0, 40.0, 80.0, 120.0)
LIGHT_DISTANCE = 20.0


def light_at(angle_deg: float) -> tuple[float, float, float]:
    """A point light ``angle_deg`` from the camera's axis (+z), in the x-z plane."""
    a = np.radians(angle_deg)
    return (LIGHT_DISTANCE * np.sin(a), 0.0, LIGHT_DISTANCE * np.cos(a))


def chromaticity(rgb: np.ndarray) -> np.ndarray:
    """r, g, b over their sum (the hue and saturation, without the brightness)."""
    total = np.sum(rgb, axis=-1, keepdims=True)
    return rgb / np.where(total > 0, total, 1.0)


def tone_map(img: np.ndarray) -> np.ndarray:
    """Linear exposure that puts the brightest 0.2 % of the sphere at white, then sRGB's 1/2.2
    gamma: the highlight keeps its colour rather than clipping to white."""
    lit = img[np.any(img > 0, axis=-1)]
    scale = 1.0 / max(float(np.percentile(lit.max(axis=-1), 99.8)), 1e-12) if lit.size else 1.0
    return np.clip(img * scale, 0.0, 1.0) ** (1 / 2.2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", nargs="?", default="pearlescent-render")
    ap.add_argument("--size", type=int, default=256)
    args = ap.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    pigment = from_spec({"model": "pearlescent", "preset": "guillen-2020"})
    no_platelets = from_spec({"model": "pearlescent", "preset": "guillen-2020", "density": 0.0})
    images = [render_point_light(pigment, args.size, light_at(a), LIGHT_DISTANCE**2) for a in LIGHT_ANGLES]
    sky = render_environment(pigment, default_environment(64, 128), size=args.size // 2)
    for a, img in zip(LIGHT_ANGLES, images):
        write_image(out / f"point_light_{a:g}deg.exr", img, pigment)
    write_image(out / "environment.exr", sky, pigment)
    print("the platelets' highlight (the sphere minus the same paint without platelets):")
    for a, img in zip(LIGHT_ANGLES, images):
        platelets = img - render_point_light(no_platelets, args.size, light_at(a), LIGHT_DISTANCE**2)
        y, x = np.unravel_index(np.argmax(platelets.sum(axis=-1)), platelets.shape[:2])
        print(f"  seen at θi = θo ≈ {a / 2:4.0f}°: chromaticity (r, g, b) {np.round(chromaticity(platelets[y, x]), 3)}")
    point = np.concatenate(images, axis=1)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 3.2), gridspec_kw={"width_ratios": [len(LIGHT_ANGLES), 1]})
    lights = ", ".join(f"{a:g}°" for a in LIGHT_ANGLES)
    for ax, img, title in ((axes[0], point, f"point light {lights} from the camera"), (axes[1], sky, "environment")):
        ax.imshow(tone_map(img))
        ax.set_title(f"seed pearlescent pigment, {title}", fontsize=9)
        ax.set_axis_off()
    fig.savefig(out / "pearlescent.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    print(f"wrote {len(images)} point_light_*.exr, environment.exr and pearlescent.png into {out}")


if __name__ == "__main__":
    main()
