"""The joint plan against a long selection search over a 0.5 m grid of candidate anchors.

The grid search (planner/reference.py) is the joint search's own add/drop/swap/kick machinery,
without relocation, over every allowed point of a 0.5 m grid, given many kicks (or minutes).
Scenarios: paper20 and random clustered ones of 8, 12, 20 and 30 harvesters.

Run from the repository root:
  .venv/bin/python -m benchmarks.grid_reference [--kicks 60 | --minutes 2] [--sizes 8 12 20 30]
  (`--minutes 2 --sizes` searches paper20 alone for two minutes)
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from planner.joint import plan_joint
from planner.reference import plan_grid_reference
from testbed.config.generate import random_scenario
from testbed.config.scenario import load

ROOT = Path(__file__).resolve().parents[1]
SEEDS = {8: 5, 12: 10, 20: 15, 30: 5}


def main() -> None:
    """Print joint and grid-reference mission times per scenario, then how often joint lost."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--kicks", type=int, default=60, help="kicks of each grid search (counted: reproducible)")
    parser.add_argument("--minutes", type=float, default=None,
                        help="instead of --kicks, a wall-clock budget for each grid search")
    parser.add_argument("--sizes", type=int, nargs="*", default=sorted(SEEDS),
                        help="random scenario sizes (none: paper20 alone)")
    parser.add_argument("--seeds", type=int, default=None, help="seeds per size (default 5, 10, 15, 5)")
    args = parser.parse_args()
    cases = [("paper20", load(ROOT / "scenarios" / "paper20.toml").problem())]
    for k in args.sizes:
        for seed in range(1, (args.seeds or SEEDS.get(k, 5)) + 1):
            cases.append((f"random{k}-s{seed}", random_scenario(k, seed).problem()))
    print(f"{'scenario':>14} {'joint s':>9} {'joint solve':>11} {'grid s':>9} {'grid solve':>10} {'joint/grid':>10}")
    ratios = []
    for name, problem in cases:
        t0 = time.perf_counter()
        joint = plan_joint(problem)
        t1 = time.perf_counter()
        if args.minutes is None:
            grid = plan_grid_reference(problem, kicks=args.kicks)
        else:
            grid = plan_grid_reference(problem, kicks=1_000_000, time_limit_s=60.0 * args.minutes)
        t2 = time.perf_counter()
        ratios.append(joint.total_s / grid.total_s)
        print(f"{name:>14} {joint.total_s:>9.2f} {t1 - t0:>11.2f} {grid.total_s:>9.2f} "
              f"{t2 - t1:>10.1f} {ratios[-1]:>10.4f}", flush=True)
    worse = sum(r > 1 + 1e-6 for r in ratios)
    print(f"joint worse than the grid on {worse} of {len(ratios)} scenarios; joint/grid: "
          f"worst {max(ratios):.4f}, mean {sum(ratios) / len(ratios):.4f}")


if __name__ == "__main__":
    main()
