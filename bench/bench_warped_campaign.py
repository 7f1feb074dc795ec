"""Warped campaigns against the sample itself vs instrument hours (issue 14, sec. 2).

Each row is a whole ``warped`` campaign (:mod:`gonio.plans.warped_plan`) run through the
embedded mock on its ptys with the default (noisy, blind-coned) instrument: the retro pass
(32 θh nodes at a 6° offset) recovers the NDF, then ``n_theta_i`` incidences over [0°, 80°]
with a ``resolution``² unit square each.  The error is the campaign's own: the
cosine-weighted relative RMSE of the stored WarpedTable against the sample's ``eval`` at
2^15 direction pairs uniform over θ < 80°, drawn independently of the warp
(:data:`gonio.campaign.warped_finish.ERROR_PAIRS`).  Samples: gold GGX α = 0.05 and 0.3 (sample spec),
and the RGL-EPFL material ``cc_ibiza_sunset_rgb`` (its file's ``eval`` is the truth; it is not
reciprocal and nothing here assumes it).  Instrument hours are the mock's clock (moves,
settling, integration), not wall time, which is printed beside.

Run: ``.venv/bin/python bench/bench_warped_campaign.py [--full]``.
"""

from __future__ import annotations

import argparse
import pathlib
import tempfile
import time

from gonio.campaign import run_campaign
from gonio.campaign.file import check_campaign

RGL = pathlib.Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "measured" / "rgl"
SAMPLES = {
    "gold GGX α=0.05": {"model": "microfacet", "distribution": "ggx", "alpha": 0.05,
                        "fresnel": {"conductor": {"material": "Au"}}},
    "gold GGX α=0.3": {"model": "microfacet", "distribution": "ggx", "alpha": 0.3,
                       "fresnel": {"conductor": {"material": "Au"}}},
    "RGL cc_ibiza_sunset": {"rgl": str((RGL / "cc_ibiza_sunset_rgb.bsdf").resolve())},
}
#: (incidences, unit-square resolution) from coarse to fine.
LEVELS = ((3, 8), (5, 12), (8, 16))
FULL_LEVELS = LEVELS + ((8, 24),)


def run(name: str, sample: dict, n_theta_i: int, resolution: int, folder: pathlib.Path) -> None:
    doc = {"name": name, "seed": 1, "sample": sample,
           "plan": {"kind": "warped", "n_theta_h": 32, "offset_deg": 6.0, "n_theta_i": n_theta_i,
                    "theta_max_deg": 80.0, "resolution": resolution, "vndf_resolution": 64,
                    "order": "scheduled", "batch_size": 256},
           "output": {"file": f"{name.replace(' ', '_')}_{n_theta_i}_{resolution}.h5"}}
    campaign = check_campaign(doc, folder / "bench.toml")
    t0 = time.perf_counter()
    s = run_campaign(campaign, progress=False)
    wall = time.perf_counter() - t0
    ndf = f"{100 * s.ndf_error:6.2f}" if s.ndf_error is not None else "     -"
    print(f"{name:22s} {n_theta_i:3d} x {resolution:2d}² {s.readings:6d} {s.filled_cells:6d} "
          f"{s.instrument_time_s / 3600:8.3f} {100 * s.error:8.2f} {ndf} {100 * s.offset_bias:8.4f} {wall:7.1f}",
          flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="add the 8 x 24² level")
    args = ap.parse_args()
    print(f"{'sample':22s} {'θi x n²':>9s} {'reads':>6s} {'filled':>6s} {'inst h':>8s} {'error %':>8s} "
          f"{'NDF %':>6s} {'bias %':>8s} {'wall s':>7s}")
    with tempfile.TemporaryDirectory() as tmp:
        for name, sample in SAMPLES.items():
            for n_theta_i, resolution in (FULL_LEVELS if args.full else LEVELS):
                run(name, sample, n_theta_i, resolution, pathlib.Path(tmp))


if __name__ == "__main__":
    main()
