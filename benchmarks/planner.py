"""Planner benchmark: joint solve time by size, and its gap to the exact MILP where that finishes.

Run from the repository root: .venv/bin/python -m benchmarks.planner [--sizes 20 50 100 200 500] [--seeds 1] [--exact-limit 120]
"""

from __future__ import annotations

import argparse
import platform
import time

from planner.anchors import candidate_anchors, exact_candidates
from planner.baselines import plan_sequential, plan_visit_each
from planner.exact import solve_exact
from planner.joint import plan_joint
from testbed.config.generate import random_scenario


def main() -> None:
    """Print one row per (size, seed)."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[20, 50, 100, 200, 500])
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--exact-limit", type=float, default=120.0, help="MILP time limit, s")
    parser.add_argument("--exact-max", type=int, default=50, help="largest size to try the MILP on")
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, python {platform.python_version()}")
    print(f"{'K':>4} {'seed':>4} {'cands':>6} {'stops':>5} {'joint s':>9} {'solve s':>8} "
          f"{'seq s':>8} {'each s':>8} {'exact s':>9} {'exact solve':>11} {'gap':>7}")
    for k in args.sizes:
        for seed in range(1, args.seeds + 1):
            problem = random_scenario(k, seed).problem()
            t0 = time.perf_counter()
            cands = candidate_anchors(problem)
            joint = plan_joint(problem, cands)
            solve = time.perf_counter() - t0
            seq = plan_sequential(problem).total_s
            each = plan_visit_each(problem).total_s
            exact_s, exact_t, gap = "-", "-", "-"
            if k <= args.exact_max:
                t1 = time.perf_counter()
                exact = solve_exact(problem, exact_candidates(cands), time_limit_s=args.exact_limit)
                exact_t = f"{time.perf_counter() - t1:.1f}" + ("" if exact.extra.get("optimal") else "*")
                exact_s = f"{exact.total_s:.2f}"
                gap = f"{joint.total_s / exact.total_s - 1:+.2%}"
            print(f"{k:>4} {seed:>4} {len(cands.points):>6} {len(joint.anchors):>5} {joint.total_s:>9.2f} "
                  f"{solve:>8.2f} {seq:>8.2f} {each:>8.2f} {exact_s:>9} {exact_t:>11} {gap:>7}", flush=True)
    print("gap: joint against the MILP over the 25 K-Chebyshev candidates (negative: joint is better,"
          " its anchors leave the candidate list); * = MILP stopped at its time limit")


if __name__ == "__main__":
    main()
