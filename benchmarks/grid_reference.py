"""The joint plan against minutes of selection search over a 0.5 m grid of candidate anchors.

Run from the repository root: .venv/bin/python -m benchmarks.grid_reference [--minutes 2] [--random 0]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from planner.joint import plan_joint
from planner.reference import plan_grid_reference
from testbed.generate import random_scenario
from testbed.scenario import load

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    """Print joint and grid-reference mission times for paper20 and some random scenarios."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--minutes", type=float, default=2.0, help="wall-clock budget of each grid search")
    parser.add_argument("--random", type=int, default=0, help="also this many random 20-harvester scenarios")
    args = parser.parse_args()
    scenarios = [load(ROOT / "scenarios" / "paper20.toml")]
    scenarios += [random_scenario(20, seed) for seed in range(1, args.random + 1)]
    print(f"{'scenario':>14} {'joint s':>9} {'joint solve':>11} {'grid s':>9} {'grid solve':>10} {'joint/grid':>10}")
    for scenario in scenarios:
        problem = scenario.problem()
        t0 = time.perf_counter()
        joint = plan_joint(problem)
        t1 = time.perf_counter()
        grid = plan_grid_reference(problem, kicks=1_000_000, time_limit_s=60.0 * args.minutes)
        t2 = time.perf_counter()
        print(f"{scenario.name:>14} {joint.total_s:>9.2f} {t1 - t0:>11.1f} {grid.total_s:>9.2f} "
              f"{t2 - t1:>10.1f} {joint.total_s / grid.total_s:>10.4f}", flush=True)


if __name__ == "__main__":
    main()
