"""``gonio check``: numerical-stability report of the BRDF models over stiff and extreme cases."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="stability report over stiff and extreme cases", description=__doc__)
    p.set_defaults(func=lambda args: run_model_check(verbose=True))


def run_model_check(verbose: bool = True) -> int:
    """Evaluate each model on extreme directions; return 0 when no NaN/Inf/negative value appears."""
    import numpy as np

    from sim.brdf import Distribution, Lambertian, Microfacet, cook_torrance
    from sim.fresnel import Fresnel

    theta = np.radians([0.0, 30.0, 60.0, 89.9999, 90.0])
    phi = np.radians([0.0, 90.0, 180.0])
    t, p = np.meshgrid(theta, phi, indexing="ij")
    w = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    models = {
        "lambertian": Lambertian([0.8, 0.5, 0.2]),
        "ggx-au a=1e-4": Microfacet(Distribution("ggx", 1e-4, 1e-4), Fresnel.metal("Au")),
        "beckmann a=1e-3": Microfacet(Distribution("beckmann", 1e-3, 1e-3, "smith-separable")),
        "cook-torrance e=1e7": cook_torrance(1e7, Fresnel.dielectric_eta(1.5)),
    }
    failures = 0
    for name, model in models.items():
        f = model.eval(w[:, None, :], w[None, :, :])
        bad = int(np.count_nonzero(~np.isfinite(f)) + np.count_nonzero(f < 0))
        failures += bad
        if verbose:
            print(f"{name:24s} pairs={f.shape[0] * f.shape[1]:5d} bad={bad} max={np.max(f):.4g}")
    return 0 if failures == 0 else 1
