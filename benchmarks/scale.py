"""The planner at scale: the joint scheme's solve time and plan against the number of harvesters.

For each size and layout, the joint plan as `wetbed plan` makes it (in one piece up to
planner.joint.DECOMPOSE_ABOVE harvesters, by regions beyond) and, up to `--whole-max` harvesters,
the search in one piece too, to show what the regions cost or gain. Layouts: `clustered`
(testbed.config.generate.random_scenario: clusters of four at paper20's density, no obstacles) and
`warehouse` (testbed.config.layouts: shelf rows, harvesters on their faces). Solve time is
candidates plus search plus stitching, wall clock, on this machine's cores. Prints a table and
the fitted exponent of solve time against size (log-log least squares over sizes of 100 and up),
and draws the log-log figure with `--figure`.

Run from the repository root:
    .venv/bin/python -m benchmarks.scale [--sizes 20 200 1000 5000] [--layouts clustered warehouse]
        [--seeds 1] [--whole-max 500] [--rows FILE] [--figure docs/planner-scale.png]
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import time
from pathlib import Path

import numpy as np

from benchmarks.rows import add_rows_option, load_rows, save_rows
from planner.anchors import candidate_anchors
from planner.joint import DECOMPOSE_ABOVE, plan_joint
from planner.parallel import cores
from planner.problem import Problem
from testbed.config.generate import random_scenario
from testbed.config.layouts import generate
from testbed.config.scenario import loads


def problem_of(layout: str, harvesters: int, seed: int) -> Problem:
    """The benchmark's floor of one layout, size and seed."""
    if layout == "clustered":
        return random_scenario(harvesters, seed).problem()
    return loads(generate(layout, harvesters, seed=seed), file=f"<{layout} {harvesters}>").problem()


def measure(layout: str, harvesters: int, seed: int, whole: bool) -> dict:
    """One row: the default joint plan, and the search in one piece if asked."""
    problem = problem_of(layout, harvesters, seed)
    # As `wetbed plan` plans: a large floor's regions on every core.
    problem = dataclasses.replace(problem, budget=dataclasses.replace(problem.budget, workers=cores()))
    t0 = time.perf_counter()
    plan = plan_joint(problem)
    row = {"layout": layout, "harvesters": harvesters, "seed": seed, "obstacles": len(problem.obstacles),
           "regions": plan.extra.get("regions", 1), "stops": len(plan.anchors), "planned_s": plan.total_s,
           "solve_s": time.perf_counter() - t0, "cores": cores()}
    if whole and harvesters > DECOMPOSE_ABOVE:
        t0 = time.perf_counter()
        one = plan_joint(problem, candidate_anchors(problem))  # given candidates: never decomposed
        row |= {"whole_planned_s": one.total_s, "whole_solve_s": time.perf_counter() - t0, "whole_stops": len(one.anchors)}
    return row


def exponent(rows: list[dict], layout: str) -> float:
    """The slope of log solve time against log harvesters, sizes of 100 and up."""
    pts = [(r["harvesters"], r["solve_s"]) for r in rows if r["layout"] == layout and r["harvesters"] >= 100]
    if len(pts) < 2:
        return float("nan")
    x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(x, y, 1)[0])


def table(rows: list[dict]) -> None:
    """Print every row and each layout's fitted exponent."""
    print(f"\n{'layout':>10} {'K':>5} {'seed':>4} {'obst':>4} {'regions':>7} {'stops':>5} {'planned s':>10} "
          f"{'solve s':>8} {'one piece s':>11} {'its solve s':>11} {'regions vs one':>14}")
    for r in sorted(rows, key=lambda r: (r["layout"], r["harvesters"], r["seed"])):
        whole = "whole_planned_s" in r
        print(f"{r['layout']:>10} {r['harvesters']:5d} {r['seed']:4d} {r['obstacles']:4d} {r['regions']:7d} "
              f"{r['stops']:5d} {r['planned_s']:10.1f} {r['solve_s']:8.2f} "
              + (f"{r['whole_planned_s']:11.1f} {r['whole_solve_s']:11.2f} {r['planned_s'] / r['whole_planned_s'] - 1:+14.2%}"
                 if whole else f"{'-':>11} {'-':>11} {'-':>14}"))
    for layout in dict.fromkeys(r["layout"] for r in rows):
        print(f"{layout}: solve time grows as K^{exponent(rows, layout):.2f} (100 harvesters and up)")


def figure(rows: list[dict], path: Path) -> None:
    """Solve time against harvesters, log-log, one line per layout (and the search in one piece)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for layout in dict.fromkeys(r["layout"] for r in rows):
        mine = sorted((r for r in rows if r["layout"] == layout), key=lambda r: r["harvesters"])
        ax.loglog([r["harvesters"] for r in mine], [r["solve_s"] for r in mine], "o-",
                  label=f"{layout} (K^{exponent(rows, layout):.2f})")
        whole = [r for r in mine if "whole_solve_s" in r]
        if whole:
            ax.loglog([r["harvesters"] for r in whole], [r["whole_solve_s"] for r in whole], "x--",
                      label=f"{layout}, search in one piece")
    ax.set_xlabel("harvesters")
    ax.set_ylabel("solve time (s)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title("joint planner: solve time against size")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"figure written to {path}")


def main() -> None:
    """Run the sizes asked for (resuming from --rows), then print the table."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="*", default=[20, 50, 100, 200, 500, 1000, 2000, 5000],
                        help="harvesters per floor (none: only the table and figure of --rows)")
    parser.add_argument("--layouts", nargs="+", default=["clustered", "warehouse"], choices=["clustered", "warehouse"])
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--whole-max", type=int, default=500,
                        help="also plan in one piece up to this many harvesters (default 500)")
    parser.add_argument("--figure", type=Path, default=None, metavar="PNG", help="draw the log-log figure")
    add_rows_option(parser)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {cores()} cores, python {platform.python_version()}")
    rows = load_rows(args.rows)
    for layout in args.layouts:
        for k in args.sizes:
            for seed in range(1, args.seeds + 1):
                if any((r["layout"], r["harvesters"], r["seed"]) == (layout, k, seed) for r in rows):
                    continue
                row = measure(layout, k, seed, k <= args.whole_max)
                rows.append(row)
                save_rows(args.rows, rows)
                print(f"{layout:>10} {k:5d} seed {seed}: {row['stops']} stops, {row['planned_s']:.1f} s planned "
                      f"in {row['solve_s']:.2f} s" + (f"; in one piece {row['whole_planned_s']:.1f} s in "
                                                       f"{row['whole_solve_s']:.2f} s" if "whole_solve_s" in row else ""),
                      flush=True)
    table(rows)
    if args.figure:
        figure(rows, args.figure)


if __name__ == "__main__":
    main()
