"""Drive a campaign through the Python API: check a campaign, run it, read the table back.

    .venv/bin/python examples/run_campaign.py [OUT_DIR]

It builds the campaign from a plain dict (the same shape as a campaign file), runs it on
the embedded mock, prints the summary, then queries the stored table and compares it with
the sample's exact BRDF at one direction pair.
"""

from __future__ import annotations

import pathlib
import sys
import tempfile

import numpy as np

import tables
from gonio.campaign import run_campaign
from gonio.campaign.file import check_campaign
from gonio.errors import GonioError
from sim.geometry import spherical_to_cartesian

CAMPAIGN = {
    "name": "API example: gold GGX",
    "sample": {"model": "microfacet", "distribution": "ggx", "alpha": 0.3,
               "fresnel": {"conductor": {"material": "Au", "wavelengths_nm": [550.0]}}},
    "plan": {"kind": "half_diff", "n_theta_h": 5, "n_theta_d": 5, "n_phi_d": 4},
    "output": {"file": "api_example.h5"},
}


def main(out_dir: str) -> int:
    try:
        campaign = check_campaign(CAMPAIGN, pathlib.Path(out_dir) / "api_example.toml")
    except GonioError as exc:  # a missing OUT_DIR, among others: every problem, no traceback
        print(f"run_campaign.py: {exc}", file=sys.stderr)
        return 2
    summary = run_campaign(campaign, progress=False)
    print(summary.format())
    table = tables.open(campaign.output)["measured"]
    wi = spherical_to_cartesian(np.radians(30.0), 0.0)
    wo = spherical_to_cartesian(np.radians(30.0), np.pi)
    print(f"f_r at the 30/30 mirror pose: table {table.eval(wi, wo)[0]:.4g} 1/sr, "
          f"exact {campaign.sample.eval(wi, wo)[0]:.4g} 1/sr")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="gonio-example-")))
