"""Shared pieces of the campaign tests (tests/gonio/test_gonio_campaign*.py, _resume, _cli).

Not a test module: imported by those modules (pytest puts this folder on ``sys.path``).
"""

from __future__ import annotations

import copy
import faulthandler
import math
import pathlib
import threading

import numpy as np
import pytest

from gonio.campaign.file import Campaign, check_campaign
from gonio.poses import directions
from sim.instrument import InstrumentConfig

#: Seconds any single campaign test may take before the watchdog aborts the run.
WATCHDOG_S = 120.0
DEG = math.pi / 180.0
GGX_GOLD = {"model": "microfacet", "distribution": "ggx", "alpha": 0.3,
            "fresnel": {"conductor": {"material": "Au", "wavelengths_nm": [550.0]}}}
HALF_DIFF = {"kind": "half_diff", "n_theta_h": 5, "n_theta_d": 5, "n_phi_d": 4}


@pytest.fixture(autouse=True)
def watchdog():
    """Abort (with tracebacks) a test that hangs, and check it left no mock thread behind."""
    faulthandler.dump_traceback_later(WATCHDOG_S, exit=True)
    yield
    faulthandler.cancel_dump_traceback_later()
    left = [t.name for t in threading.enumerate() if t.name.startswith("gonio-")]
    assert not left, f"threads left running: {left}"


def make_campaign(tmp_path: pathlib.Path, name: str = "c", **sections) -> Campaign:
    """A checked campaign writing ``tmp_path/<name>.h5``; keyword sections override the defaults."""
    doc = {"seed": 3, "sample": copy.deepcopy(GGX_GOLD), "plan": dict(HALF_DIFF),
           "detector": {"integration_time_s": 0.05}, "output": {"file": f"{name}.h5"}}
    doc.update(copy.deepcopy(sections))
    return check_campaign(doc, tmp_path / f"{name}.toml")


class StopAfter:
    """A progress sink (the runner's tqdm interface) that asks for a pause after ``after``
    readings by setting ``stop``: ``run_campaign(c, stop=stop, progress=StopAfter(stop, 30))``."""

    total = None

    def __init__(self, stop: threading.Event, after: int) -> None:
        self.stop, self.after, self.n = stop, after, 0

    def update(self, k: int) -> None:
        self.n += k
        if self.n >= self.after:
            self.stop.set()

    def set_postfix_str(self, *a, **k) -> None:
        pass

    def close(self) -> None:
        pass


def to_toml(doc: dict) -> str:
    """A small TOML writer for campaign documents (tables of scalars, lists and inline tables)."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        return repr(v)

    top = [f"{k} = {value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    tables = [f"[{k}]\n" + "\n".join(f"{kk} = {value(vv)}" for kk, vv in v.items())
              for k, v in doc.items() if isinstance(v, dict)]
    return "\n".join(top) + "\n\n" + "\n\n".join(tables) + "\n"


def cosine_weights(rows) -> np.ndarray:
    wi, _ = directions(rows["commanded"])
    return wi[:, 2]


def perturbation(truth, poses: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """First and second differences of ``truth`` at ``poses`` (N, 4) for angular steps ``step``.

    Returns (Δ1, Δ2), each (N, C): Δ1 = sqrt(Σ_a (f(p + s e_a) - f(p))²) over the four axes
    (the φ step scaled by 1/sin θ so every step is an angle ``step`` on the sphere), and
    Δ2 = Σ_a |f(p + s e_a) + f(p - s e_a) - 2 f(p)|.
    """
    def ev(p):
        wi, wo = directions(p)
        return truth.eval(wi, wo)

    f0 = ev(poses)
    d1 = np.zeros_like(f0)
    d2 = np.zeros_like(f0)
    for a in range(4):
        s = np.full(len(poses), step)
        if a in (1, 3):
            s = step / np.maximum(np.sin(poses[:, a - 1]), math.sin(step))
        e = np.zeros((len(poses), 4))
        e[:, a] = s
        up = ev(np.clip(poses + e, [0, -10, 0, -10], [math.pi / 2, 10, math.pi / 2, 10]))
        down = ev(np.clip(poses - e, [0, -10, 0, -10], [math.pi / 2, 10, math.pi / 2, 10]))
        d1 += (up - f0) ** 2
        d2 += np.abs(up + down - 2 * f0)
    return np.sqrt(d1), d2


def error_bound(truth, rows, calibration_rel: float, config: InstrumentConfig | None = None) -> np.ndarray:
    """Per-reading worst-case |measured - f| (N, C) of calibrated readings at commanded poses.

    Sum of: 3 σ (detector and monitor noise, from the logged uncertainties); the pose error
    (sample tilt + 3 x repeatability + backlash + encoder step, first differences);
    the cone averaging bias of the beam divergence δ and the detector aperture a: for a
    uniform cone of radius r the mean of f is f + (r²/8) Σ_a ∂²f/∂x_a² + O(r⁴), bounded with
    second differences at step r as Σ|Δ2| / 8 per cone; and the calibration factor's
    relative error times f: 3 x its noise u_k plus the sample tilt t's effect on the
    Lambertian reference read at θ <= 45° (cos(θ ± t)/cos θ - 1 <= t tan 45° = t).
    """
    cfg = config or InstrumentConfig()
    stage = cfg.light_theta
    delta = cfg.sample_tilt + 3 * stage.repeatability + stage.backlash + stage.encoder_resolution
    poses = rows["commanded"]
    d_pose, _ = perturbation(truth, poses, max(delta, 1e-7))
    _, d2_aperture = perturbation(truth, poses, cfg.detector.aperture_half_angle)
    _, d2_beam = perturbation(truth, poses, max(cfg.source.divergence, 1e-7))
    wi, wo = directions(poses)
    f = truth.eval(wi, wo)
    calibration = 3 * calibration_rel + cfg.sample_tilt * math.tan(45.0 * DEG)
    return 3 * rows["uncertainty"] + d_pose + (d2_aperture + d2_beam) / 8 + calibration * f
