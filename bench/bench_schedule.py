"""Benchmark: motion time of scheduled tours against plan order, serpentine and the MST bound.

On N random poses (θ uniform in [0, 90°], φ in [0, 360°], seeded) of the default instrument
(25 °/s, 60 °/s², 0.1 s settling per axis; :class:`gonio.schedule.motion.MotionModel`), prints the
motion time of the plan order, the serpentine baseline and the optimized tour (nearest
neighbour + 2-opt/Or-opt) from the home pose, the minimum-spanning-tree lower bound under
the same metric, and the wall time of each step.  ``--compensate-backlash`` uses the
asymmetric metric (positive-approach backlash compensation); the bound stays valid there
(see :mod:`gonio.schedule`).  Target: scheduled time within 25 % of the bound.

Run: ``.venv/bin/python bench/bench_schedule.py [--n 10000] [--seed 0] [--budget 20] [--compensate-backlash]``
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from gonio.schedule.motion import MotionModel
from gonio.schedule import lower_bound, optimize, serpentine


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10_000, help="number of random poses")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--budget", type=float, default=20.0, help="local-search wall-time budget (s)")
    parser.add_argument("--k", type=int, default=10, help="candidate neighbours per pose")
    parser.add_argument("--compensate-backlash", action="store_true")
    args = parser.parse_args()

    model = MotionModel.from_config(compensate_backlash=args.compensate_backlash)
    hi = np.array([math.pi / 2, 2 * math.pi, math.pi / 2, 2 * math.pi])
    poses = np.random.default_rng(args.seed).uniform(0.0, hi, (args.n, 4))
    optimize(poses[:50], model, budget_s=1.0)  # compile (cached on disk after the first run)
    lower_bound(poses[:50], model)

    t0 = time.perf_counter()
    order, moves = optimize(poses, model, budget_s=args.budget, k=args.k)
    t_opt = time.perf_counter() - t0
    t0 = time.perf_counter()
    bound = lower_bound(poses, model)
    t_bound = time.perf_counter() - t0
    t0 = time.perf_counter()
    snake = serpentine(poses)
    t_snake = time.perf_counter() - t0

    rows = [
        ("plan order", model.path_time(poses), 0.0),
        ("serpentine", model.path_time(poses[snake]), t_snake),
        ("NN + 2-opt/Or-opt", model.path_time(poses[order]), t_opt),
        ("lower bound (MST)", bound, t_bound),
    ]
    metric = "asymmetric, backlash compensated" if args.compensate_backlash else "symmetric, as sim.instrument"
    print(f"{args.n} random poses, seed {args.seed}, metric {metric}, k = {args.k}, budget {args.budget:g} s")
    print(f"{'order':<20} {'motion time (h)':>16} {'vs bound':>9} {'wall (s)':>9}")
    for name, seconds, wall in rows:
        print(f"{name:<20} {seconds / 3600:16.3f} {seconds / bound:8.3f}x {wall:9.2f}")
    gap = rows[2][1] / bound - 1.0
    print(f"scheduled tour: {moves} improving moves; within {100 * gap:.1f} % of the bound (target 25 %)")


if __name__ == "__main__":
    main()
