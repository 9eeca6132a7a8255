"""The joint plan's quality at its default budget: against a ten-times-longer search, and the MILP.

A random set of floors of 8 to 50 harvesters in six classes (`--per-class` of each, sizes cycling
through 8, 12, 20, 30, 50):
- uniform: harvesters spread evenly (testbed.config.layouts, `uniform`);
- clustered: clusters of about four at paper20's density (testbed.config.generate.random_scenario);
- outliers: clustered, plus three harvesters far from every cluster, near the floor's far corners;
- sparse: clustered, on a floor twice as wide and long (a quarter of the density);
- central: harvesters on a ring round the floor's middle, where one central stop serving every beam
  is a deep local optimum (or the optimum);
- obstacles: the warehouse and office layouts (testbed.config.layouts), alternately.

For each: the joint plan (`wetbed plan`'s, seeded), the reference (planner/reference.py,
plan_long_reference: ten times the kicks and moves per pass, relocation, the joint's candidates
plus a 0.5 m grid) and, up to `--exact-max` harvesters, the MILP of problem P over the 25
K-Chebyshev candidates (`--exact-limit` s; compared only where it closes its gap). Prints one row
per floor and a table per class (mean and worst of joint against reference).

Run from the repository root:
    .venv/bin/python -m benchmarks.quality [--per-class 8] [--exact-max 12] [--rows FILE] [--jobs 2]
        [--exact-from OLD_ROWS]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from benchmarks.rows import add_rows_option, load_rows, save_rows
from planner.anchors import candidate_anchors, exact_candidates
from planner.exact import solve_exact
from planner.joint import plan_joint
from planner.problem import Problem
from planner.reference import plan_long_reference
from testbed.config.generate import HARVESTERS_PER_M2, random_scenario
from testbed.config.layouts import generate
from testbed.config.scenario import loads, scenario_from_dict

CLASSES = ("uniform", "clustered", "outliers", "sparse", "central", "obstacles")
SIZES = (8, 12, 20, 30, 50)


def _from_points(name: str, points: np.ndarray, size: float, seed: int) -> Problem:
    return scenario_from_dict({"name": name, "seed": seed, "area": {"size_m": [size, size]},
                               "wet_robot": {"start": [0.5, 0.5]},
                               "harvesters": {"positions": np.round(points, 3).tolist()}}).problem()


def floor(kind: str, k: int, seed: int) -> Problem:
    """One floor of the set."""
    if kind == "uniform":
        return loads(generate("uniform", k, seed=seed), file=f"<uniform {k}>").problem()
    if kind == "clustered":
        return random_scenario(k, seed).problem()
    if kind == "sparse":
        return random_scenario(k, seed, size_m=2.0 * max(4.0, float(np.sqrt(k / HARVESTERS_PER_M2)))).problem()
    if kind == "outliers":
        base = random_scenario(k - 3, seed)
        size = base.area.size_m[0] * 1.5
        far = np.array([[size - 0.6, size - 0.6], [size - 0.6, 0.8], [0.8, size - 0.6]])
        return _from_points(f"outliers{k}-{seed}", np.vstack([base.harvester_array(), far]), size, seed)
    if kind == "central":
        rng = np.random.default_rng(seed)
        size = max(6.0, float(np.sqrt(k / HARVESTERS_PER_M2)))
        placed: list[np.ndarray] = []
        while len(placed) < k:  # on a ring 0.9-1.6 m (wider as it fills) round the middle, 0.2 m apart
            angle, radius = rng.uniform(0.0, 2.0 * np.pi), rng.uniform(0.9, 1.6 + 0.02 * len(placed))
            p = size / 2.0 + radius * np.array([np.cos(angle), np.sin(angle)])
            if all(np.linalg.norm(p - q) >= 0.2 for q in placed):
                placed.append(p)
        return _from_points(f"central{k}-{seed}", np.array(placed), size, seed)
    layout = "warehouse" if seed % 2 else "office"
    return loads(generate(layout, k, seed=seed), file=f"<{layout} {k}>").problem()


def measure(kind: str, k: int, seed: int, exact_max: int, exact_limit: float, known: dict | None = None) -> dict:
    """Joint, reference and (small floors) the MILP on one floor; the MILP's columns taken from
    `known` (an earlier row of the floor) where given."""
    problem = floor(kind, k, seed)
    t0 = time.perf_counter()
    joint = plan_joint(problem)
    t1 = time.perf_counter()
    reference = plan_long_reference(problem)
    t2 = time.perf_counter()
    row = {"class": kind, "harvesters": k, "seed": seed, "joint_s": joint.total_s, "joint_solve_s": t1 - t0,
           "reference_s": reference.total_s, "reference_solve_s": t2 - t1}
    if known is not None and "exact_s" in known:
        row |= {key: known[key] for key in ("exact_s", "exact_optimal")}
    elif k <= exact_max:
        exact = solve_exact(problem, exact_candidates(candidate_anchors(problem)), time_limit_s=exact_limit)
        row |= {"exact_s": exact.total_s, "exact_optimal": bool(exact.extra.get("optimal"))}
    return row


def table(rows: list[dict]) -> None:
    """Per floor and per class: joint against the reference (and the MILP where it closed its gap)."""
    print(f"\n{'class':>10} {'K':>3} {'seed':>4} {'joint s':>9} {'solve':>6} {'reference s':>11} {'solve':>6} "
          f"{'joint/ref':>9} {'MILP s':>8} {'joint/MILP':>10}")
    for r in rows:
        milp = (f"{r['exact_s']:8.2f} {r['joint_s'] / r['exact_s'] - 1:+10.2%}" if r.get("exact_optimal")
                else f"{'-':>8} {'-':>10}")
        print(f"{r['class']:>10} {r['harvesters']:3d} {r['seed']:4d} {r['joint_s']:9.2f} {r['joint_solve_s']:6.2f} "
              f"{r['reference_s']:11.2f} {r['reference_solve_s']:6.1f} {r['joint_s'] / r['reference_s'] - 1:+9.2%} {milp}")
    print(f"\n{'class':>10} {'floors':>6} {'joint/ref mean':>14} {'worst':>7} {'worse than ref':>14} {'vs MILP worst':>13}")
    for kind in [*CLASSES, "all"]:
        cell = [r for r in rows if kind in ("all", r["class"])]
        if not cell:
            continue
        gaps = [r["joint_s"] / r["reference_s"] - 1 for r in cell]
        to_milp = [r["joint_s"] / r["exact_s"] - 1 for r in cell if r.get("exact_optimal")]
        print(f"{kind:>10} {len(cell):6d} {statistics.mean(gaps):+14.2%} {max(gaps):+7.2%} "
              f"{sum(g > 1e-6 for g in gaps):>9d} of {len(cell):<2d} "
              + (f"{max(to_milp):+13.2%}" if to_milp else f"{'-':>13}"))


def main() -> None:
    """Run the set (resuming from --rows) and print the tables."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--per-class", type=int, default=8, help="floors per class (default 8: 48 in all)")
    parser.add_argument("--classes", nargs="+", default=list(CLASSES), choices=CLASSES)
    parser.add_argument("--exact-max", type=int, default=12, help="largest floor to solve the MILP on")
    parser.add_argument("--exact-limit", type=float, default=60.0, help="MILP time limit, s")
    parser.add_argument("--exact-from", metavar="FILE", type=Path, default=None,
                        help="take the MILP's results from these earlier rows (the MILP does not depend on the search)")
    parser.add_argument("--jobs", type=int, default=1, help="floors measured side by side (default 1: timings alone)")
    add_rows_option(parser)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, python {platform.python_version()}, {args.jobs} floors at a time")
    rows = load_rows(args.rows)
    earlier = {(r["class"], r["harvesters"], r["seed"]): r for r in load_rows(args.exact_from)} if args.exact_from else {}
    todo = [(kind, SIZES[n % len(SIZES)], n + 1) for kind in args.classes for n in range(args.per_class)]
    todo = [f for f in todo if not any((r["class"], r["harvesters"], r["seed"]) == f for r in rows)]
    with ProcessPoolExecutor(args.jobs) as pool:
        futures = [pool.submit(measure, *f, args.exact_max, args.exact_limit, earlier.get(f)) for f in todo]
        for (kind, k, seed), future in zip(todo, futures, strict=True):
            row = future.result()
            rows.append(row)
            save_rows(args.rows, rows)
            print(f"{kind:>10} {k:3d} seed {seed}: joint {row['joint_s']:.2f} s, reference {row['reference_s']:.2f} s "
                  f"({row['joint_s'] / row['reference_s'] - 1:+.2%})", flush=True)
    table(rows)


if __name__ == "__main__":
    main()
