"""The campaign file (TOML): schema, validation with every problem named, and the plan it asks for.

A campaign file names the instrument connection, the sample, the plan, the detector
settings, the calibration and the output file::

    seed = 0
    [instrument]                 # no ports: the embedded mock (gonio.mockrig)
    ports = { motion = "/dev/ttyUSB0", detector = "/dev/ttyUSB1", lamp = "/dev/ttyUSB2" }
    [instrument.mock]            # only for the embedded mock
    time_scale = 0.0             # instrument s per wall s (0 = instant)
    ideal = false                # noise-free, drift-free instrument
    faults = { motion = { drop = 0.01 } }
    [sample]                     # any sample spec (shared/DESIGN.md); required for the mock,
    model = "microfacet"         # optional with real ports (then the ground truth of the error)
    [plan]
    kind = "half_diff"           # | "grid" | "in_plane" | "adaptive" | "scene" | "retro_ndf" | "warped" | "refine"
    [detector]
    integration_time_s = 0.05
    gain_range = "auto"
    read = "all"                 # | "sequential": one filter-wheel position per channel
    [calibration]
    reference = "spectralon"     # | "none"; reference_fr = [...] for real hardware
    [output]
    file = "campaign.h5"         # relative to the campaign file's folder
    deconvolve = false           # divide the beam and detector cones out (gonio.campaign.deconvolve)

:func:`load_campaign` reads and checks a file and raises
:class:`~gonio.errors.CampaignFileError` with *every* problem (``campaign.plan.n_phi_d:
must be >= 1; got 0``); nothing is written before it returns.
"""

from __future__ import annotations

import math
import pathlib
import tomllib
from dataclasses import dataclass
from typing import Any, Mapping

from gonio.errors import CampaignFileError, SceneError
from gonio.schema import Field, Table, check
from gonio.campaign.deconvolve import deconvolve_problem
from gonio.campaign.refine import REFINE_KEYS
from gonio.campaign.warped import RETRO_KEYS, WARPED_KEYS

DEG = math.pi / 180.0
ROOT = "campaign"


def _gain(value: Any) -> str | None:
    if value == "auto" or (isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= 15):
        return None
    return "must be \"auto\" or an integer range 0-15"


def _nonempty(value: Any) -> str | None:
    return None if value else "must not be empty"


_ANGLES = dict(kind=list, items=float, check=_nonempty)
COMMON_PLAN = {
    "kind": Field(str),
    "batch_size": Field(int, default=64, lo=1, doc="poses per batch (a checkpoint after each)"),
    "order": Field(str, default="plan", choices=("plan", "scheduled"), doc="measuring order within a batch"),
}
#: Keys of each plan kind (besides ``kind``, ``batch_size`` and ``order``).
PLAN_KINDS: dict[str, dict[str, Any]] = {
    "half_diff": {
        "n_theta_h": Field(int, default=8, lo=1, hi=90), "n_theta_d": Field(int, default=8, lo=1, hi=90),
        "n_phi_d": Field(int, default=8, lo=1, hi=360), "bilateral": Field(bool, default=False),
        "reciprocal": Field(bool, default=None, doc="fold φd by reciprocity (default: what the sample declares)"),
    },
    "grid": {
        "n_theta": Field(int, default=4, lo=1, hi=90), "n_phi": Field(int, default=8, lo=2, hi=360),
        "reciprocal": Field(bool, default=False), "isotropic": Field(bool, default=False),
        "bilateral": Field(bool, default=False),
    },
    "in_plane": {
        "theta_i_deg": Field(**_ANGLES, lo=0.0, hi=90.0), "theta_o_deg": Field(**_ANGLES, lo=-90.0, hi=90.0),
    },
    "adaptive": {
        "theta_i_deg": Field(**_ANGLES, lo=0.0, hi=90.0), "theta_max_deg": Field(float, default=85.0, lo=1.0, hi=90.0),
        "n_initial": Field(int, default=9, lo=2), "threshold": Field(float, default=0.25, lo=1e-9),
        "floor": Field(float, default=0.0, lo=0.0), "min_step_deg": Field(float, default=0.25, lo=0.0),
        "max_rounds": Field(int, default=6, lo=0, hi=20),
    },
    "scene": {"scene": Table(open=True, doc="the scene (gonio.scene): camera, lights, objects, tolerance_deg"),
              "shape": Field(list, default=[], items=int, lo=1, hi=360,
                             doc="cells of the scene's half/diff table ([] = from tolerance_deg)")},
    "retro_ndf": RETRO_KEYS,
    "warped": WARPED_KEYS,
    "refine": REFINE_KEYS,
}
SCHEMA = {
    "name": Field(str, default="", doc="a title for the summary"),
    "seed": Field(int, default=0, lo=0, doc="instrument noise seed (mock)"),
    "instrument": Table({
        "ports": Table({"motion": Field(str), "detector": Field(str), "lamp": Field(str)}, required=False),
        "timeout_s": Field(float, default=0.5, lo=0.01, hi=60.0),
        "retries": Field(int, default=3, lo=0, hi=20),
        "max_attempts": Field(int, default=6, lo=1, hi=50),
        "mock": Table({
            "time_scale": Field(float, default=0.0, lo=0.0, hi=1e6),
            "ideal": Field(bool, default=False),
            "divergence_deg": Field(float, default=0.0, lo=0.0, hi=5.0,
                                    doc="beam half-angle (0 = the instrument's 0.1°)"),
            "aperture_deg": Field(float, default=0.0, lo=0.0, hi=10.0,
                                  doc="detector acceptance half-angle (0 = the instrument's 0.5°)"),
            "baud": Field(int, default=0, lo=0, doc="0 = memory speed"),
            "restore_state": Field(bool, default=True,
                                   doc="on resume, re-send the logged commands to the fresh mock"),
            "faults": Table(open=True, required=False),
        }, required=False),
    }, required=False),
    "sample": Table(open=True, required=False),
    "plan": Table(open=True),
    "detector": Table({
        "integration_time_s": Field(float, default=0.05, lo=1e-5, hi=100.0),
        "gain_range": Field((str, int), default="auto", check=_gain),
        "read": Field(str, default="all", choices=("all", "sequential"),
                      doc="all channels at once (open filter wheel) or one wheel position at a time"),
        "channels": Field(int, default=0, lo=0, hi=64, doc="channels to read sequentially (0: the sample's)"),
    }, required=False),
    "calibration": Table({
        "reference": Field(str, default="spectralon", choices=("spectralon", "none")),
        "repeats": Field(int, default=2, lo=1, hi=100),
        "reference_fr": Field(list, default=[], items=float, lo=0.0, doc="reference f_r per channel (hardware)"),
    }, required=False),
    "output": Table({
        "file": Field(str, check=_nonempty),
        "table": Field(str, default="measured", check=_nonempty),
        "param": Field(str, default="auto", choices=("auto", "halfdiff3", "halfdiff3u", "spherical4", "halfdiff4")),
        "shape": Field(list, default=[], items=int, lo=1, hi=360),
        "pose": Field(str, default="commanded", choices=("commanded", "actual")),
        "exr": Field(str, default="", doc="EXR preview written next to the file ('' = none)"),
        "scene_exr": Field(str, default="", doc="scene plans with a sample: the scene rendered from the "
                                                 "table and from the sample, as EXR layers ('' = none)"),
        "flush_every": Field(int, default=1, lo=1, hi=100_000,
                             doc="readings per log append (and at every plan checkpoint); a kill loses fewer"),
        "deconvolve": Field(bool, default=False, doc="divide the instrument's cones out of the table "
                                                     "(gonio.campaign.deconvolve)"),
    }),
}


@dataclass(frozen=True)
class Campaign:
    """A checked campaign.

    Attributes
    ----------
    path : pathlib.Path or None
        The campaign file (None when built from a dict).
    spec : dict
        The normalized document (defaults filled in).
    sample : BRDF or None
        The sample (for the mock) / ground truth, built from ``[sample]``.
    """

    path: pathlib.Path | None
    spec: dict
    sample: Any

    @property
    def base_dir(self) -> pathlib.Path:
        return self.path.parent if self.path is not None else pathlib.Path(".")

    @property
    def output(self) -> pathlib.Path:
        """The HDF5 output file."""
        out = pathlib.Path(self.spec["output"]["file"])
        return out if out.is_absolute() else self.base_dir / out

    @property
    def uses_mock(self) -> bool:
        return not self.spec["instrument"].get("ports")


def checked_plan(plan: Mapping[str, Any], where: str = "plan") -> dict[str, Any]:
    """A ``[plan]`` table checked and with its defaults filled in, as a campaign file has it
    (for studies, benches and scripts that build plans in code).

    Raises
    ------
    CampaignFileError
        With every problem, each naming its key (``plan.n_theta_h: ...``).
    """
    parsed, problems = _plan_problems(plan, where)
    if problems:
        raise CampaignFileError(f"<{where}>", problems)
    return parsed


def _plan_problems(plan: Mapping[str, Any], where: str) -> tuple[dict, list[str]]:
    kind = plan.get("kind")
    if kind not in PLAN_KINDS:
        return {}, [f"{where}.kind: must be one of {', '.join(map(repr, PLAN_KINDS))}; got {kind!r}"]
    parsed, problems = check(plan, {**COMMON_PLAN, **PLAN_KINDS[kind]}, where)
    if kind == "scene" and "scene" in parsed:
        from gonio.scene import parse_scene

        try:
            scene = parse_scene(parsed["scene"], f"{where}.scene")
        except SceneError as exc:
            problems += exc.problems
        else:
            problems += _scene_problems(scene, parsed.get("shape", []), where)
    if kind == "grid" and parsed.get("bilateral") and parsed.get("n_phi", 0) % 2:
        problems.append(f"{where}.n_phi: bilateral symmetry needs an even n_phi; got {parsed['n_phi']}")
    if kind == "half_diff" and parsed.get("bilateral") and parsed.get("n_phi_d", 0) % 2:
        problems.append(f"{where}.n_phi_d: bilateral symmetry needs an even n_phi_d; got {parsed['n_phi_d']}")
    return parsed, problems


def _scene_problems(scene: Any, shape: list[int], where: str) -> list[str]:
    """A scene the instrument cannot see at all, or a ``shape`` that does not fit its layout."""
    from gonio.plans import scene_layout, scene_problems

    problems = scene_problems(scene, where=f"{where}.scene")
    try:
        scene_layout(scene, shape or None)
    except ValueError as exc:
        problems.append(f"{where}.shape: {exc}")
    return problems


def _fault_problems(faults: Mapping[str, Any], where: str) -> list[str]:
    from drivers.errors import DriverError
    from drivers.mock import ADDRESSES, FaultConfig

    problems = []
    for device, conf in faults.items():
        if device not in ADDRESSES:
            problems.append(f"{where}.{device}: unknown device (allowed: {', '.join(ADDRESSES)})")
        elif not isinstance(conf, Mapping):
            problems.append(f"{where}.{device}: must be a table of fault probabilities")
        else:
            try:
                FaultConfig.from_dict(dict(conf))
            except (DriverError, TypeError) as exc:
                problems.append(f"{where}.{device}: {exc}")
    return problems


def _sample(spec: dict, base_dir: pathlib.Path, problems: list[str]) -> Any:
    from gonio.samples import sample_from_spec
    from sim.errors import SpecError

    if "sample" not in spec:
        if not spec["instrument"].get("ports"):
            problems.append(f"{ROOT}.sample: table is required for the embedded mock (no instrument.ports)")
        return None
    try:
        return sample_from_spec(spec["sample"], base_dir, f"{ROOT}.sample")
    except SpecError as exc:
        problems.append(str(exc))
        return None


def _output_problems(out: Mapping[str, Any], where: str) -> list[str]:
    sizes = {"halfdiff3": 3, "halfdiff3u": 3, "spherical4": 4, "halfdiff4": 4}
    shape, param = out.get("shape", []), out.get("param", "auto")
    if shape and param == "auto":
        return [f"{where}.shape: needs {where}.param (halfdiff3, halfdiff3u, spherical4 or halfdiff4)"]
    if shape and param in sizes and len(shape) != sizes[param]:
        return [f"{where}.shape: {param} has {sizes[param]} axes; got {len(shape)} sizes"]
    return []


def _folder_problems(spec: Mapping[str, Any], base_dir: pathlib.Path) -> list[str]:
    """The output file's folder (and the EXR preview's) must exist: a run creates files, not folders."""
    out = spec.get("output", {})
    problems = []
    for key in ("file", "exr", "scene_exr"):
        name = out.get(key)
        if not name:
            continue
        path = pathlib.Path(name) if pathlib.Path(name).is_absolute() else base_dir / name
        if not path.parent.is_dir():
            problems.append(f"{ROOT}.output.{key}: the folder {path.parent} does not exist (create it first)")
    return problems


def _blind_problems(plan: Mapping[str, Any], where: str) -> list[str]:
    """A plan whose every pose is blind measures nothing: refuse it before anything is written."""
    from gonio.campaign.plan import dry_run

    run = dry_run(plan)
    if run is None or run[0]:
        return []
    reasons = ", ".join(f"{k} {v}" for k, v in sorted(run[1].items())) or "no poses at all"
    return [f"{where}: every pose of the plan is blind ({reasons}); it would measure nothing "
            f"(the instrument reaches θ up to its grazing limits; see sim.instrument.blind_reason)"]


def _reciprocity_problems(plan: dict, sample: Any, where: str) -> list[str]:
    """Set ``plan["reciprocal"]`` to the sample's declaration when not given; refuse a fold
    the sample does not declare.  Without a sample (real hardware) nothing is declared:
    measured data are not reciprocal to within their noise."""
    declared = bool(getattr(sample, "is_reciprocal", False))
    if plan.get("reciprocal") is None:
        plan["reciprocal"] = declared
    elif plan["reciprocal"] and not declared:
        what = "the sample" if sample is not None else "a sample measured on real hardware"
        return [f"{where}: {what} does not declare reciprocity, so folding φd would average f(wi, wo) and "
                f"f(wo, wi); leave it out or set false"]
    return []


def check_campaign(doc: Mapping[str, Any], path: str | pathlib.Path | None = None) -> Campaign:
    """Validate a campaign document (the parsed TOML); raise with every problem."""
    where = str(path) if path is not None else "<campaign>"
    spec, problems = check(doc, SCHEMA, ROOT)
    spec.setdefault("instrument", check({}, SCHEMA["instrument"].fields, "")[0])
    if "plan" in spec:
        spec["plan"], more = _plan_problems(spec["plan"], f"{ROOT}.plan")
        problems += more
    faults = spec["instrument"].get("mock", {}).get("faults", {})
    problems += _fault_problems(faults, f"{ROOT}.instrument.mock.faults")
    if "output" in spec:
        problems += _output_problems(spec["output"], f"{ROOT}.output")
        problems += [p for p in [deconvolve_problem(spec, f"{ROOT}.output")] if p]
        if spec.get("plan", {}).get("kind") == "scene" and spec["output"].get("param", "auto") != "auto":
            problems.append(f"{ROOT}.output.param: a scene plan measures the nodes of its own table layout; "
                            f"leave it \"auto\" and set {ROOT}.plan.shape instead")
        if spec["output"].get("scene_exr") and spec.get("plan", {}).get("kind") != "scene":
            problems.append(f"{ROOT}.output.scene_exr: renders a scene plan's scene; this plan is "
                            f"{spec.get('plan', {}).get('kind')!r} (use exr for a table preview)")
        elif spec["output"].get("scene_exr") and isinstance(spec["plan"].get("scene"), dict):
            from gonio.campaign.scene_report import render_problem

            problem = render_problem(spec["plan"]["scene"])
            problems += [f"{ROOT}.output.{problem}"] if problem else []
    if spec["instrument"].get("ports") and spec.get("calibration", {}).get("reference") == "spectralon" \
            and not spec["calibration"]["reference_fr"]:
        problems.append(f"{ROOT}.calibration.reference_fr: needed with real ports (the reference's f_r per channel)")
    base = pathlib.Path(path).parent if path is not None else pathlib.Path(".")
    sample = _sample(spec, base, problems)
    if spec.get("plan", {}).get("kind") == "half_diff":
        problems += _reciprocity_problems(spec["plan"], sample, f"{ROOT}.plan.reciprocal")
    if spec.get("plan", {}).get("kind") == "refine" and not problems:
        from gonio.campaign.refine import layout_of, plan_problems as refine_problems

        problems += refine_problems(spec["plan"], sample, f"{ROOT}.plan")
        spec["plan"]["layout"] = layout_of(spec["plan"], sample).name
    if spec.get("plan", {}).get("kind") in ("retro_ndf", "warped") and not problems:
        from gonio.campaign.warped import plan_problems

        problems += plan_problems(spec, sample, f"{ROOT}.plan")
    problems += _folder_problems(spec, base)
    if "plan" in spec and not problems:
        problems += _blind_problems(spec["plan"], f"{ROOT}.plan")
    det = spec.get("detector", {})
    if det.get("read") == "sequential" and not det.get("channels") and sample is None and "sample" not in spec:
        problems.append(f"{ROOT}.detector.channels: needed for sequential reading without a [sample]")
    if problems:
        raise CampaignFileError(where, problems)
    return Campaign(pathlib.Path(path) if path is not None else None, spec, sample)


def load_campaign(path: str | pathlib.Path) -> Campaign:
    """Read and check a campaign file (TOML)."""
    path = pathlib.Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CampaignFileError(str(path), [f"{ROOT}: file not found"]) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise CampaignFileError(str(path), [f"{ROOT}: not valid TOML: {exc}"]) from None
    return check_campaign(doc, path)


__all__ = ["Campaign", "SCHEMA", "PLAN_KINDS", "check_campaign", "load_campaign", "DEG"]
