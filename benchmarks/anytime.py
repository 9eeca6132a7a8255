"""Anytime planning: the joint plan's mission time against its time limit on one floor.

`wetbed plan --time-limit S` runs the search its usual course and then keeps kicking until S
seconds have passed (a floor of more than 150 harvesters: each region its share); this prints the
plan's predicted mission for each limit beside the default budget's plan, and with `--figure`
draws the curve.

Run from the repository root:
    .venv/bin/python -m benchmarks.anytime [--harvesters 200] [--limits 2 5 10 20 40] [--figure PNG]
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

from planner.joint import plan_joint
from planner.parallel import cores
from testbed.config.generate import random_scenario


def main() -> None:
    """Plan once per limit and print the table."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--harvesters", type=int, default=200)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--limits", type=float, nargs="+", default=[2.0, 5.0, 10.0, 20.0, 40.0])
    parser.add_argument("--figure", type=Path, default=None, metavar="PNG")
    args = parser.parse_args()
    base = random_scenario(args.harvesters, args.seed).problem()
    base = dataclasses.replace(base, budget=dataclasses.replace(base.budget, workers=cores()))
    t0 = time.perf_counter()
    default = plan_joint(base)
    default_s = time.perf_counter() - t0
    print(f"{args.harvesters} harvesters, seed {args.seed}, {cores()} cores")
    print(f"{'limit s':>8} {'solve s':>8} {'planned s':>10} {'against default':>15}")
    print(f"{'none':>8} {default_s:8.2f} {default.total_s:10.2f} {'':>15}")
    rows = []
    for limit in args.limits:
        problem = dataclasses.replace(base, budget=dataclasses.replace(base.budget, time_limit_s=limit))
        t0 = time.perf_counter()
        plan = plan_joint(problem)
        rows.append((limit, time.perf_counter() - t0, plan.total_s))
        print(f"{limit:8.1f} {rows[-1][1]:8.2f} {plan.total_s:10.2f} {plan.total_s / default.total_s - 1:+15.2%}",
              flush=True)
    if args.figure:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.0, 3.8))
        ax.plot([r[1] for r in rows], [r[2] for r in rows], "o-", label="--time-limit (solve time as measured)")
        ax.axhline(default.total_s, color="grey", ls="--", label=f"default budget ({default_s:.1f} s)")
        ax.set_xlabel("solve time (s)")
        ax.set_ylabel("planned mission (s)")
        ax.set_title(f"anytime joint planning, {args.harvesters} harvesters")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.figure, dpi=120)
        print(f"figure written to {args.figure}")


if __name__ == "__main__":
    main()
