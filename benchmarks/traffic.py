"""Traffic, the paper's finding (v): mission time against the number of noncooperative robots.

"Increasing the number of robots from 1 to 6 in Gazebo leads to an obvious increment in the amount
of time." paper20's joint plan on the same 10 m floor with 0 to 5, then 10 and 20 reciprocal
noncooperative robots, in centralized and distributed mode, N seeds each: mission time (mean and
spread), WET-robot collisions beside it. Prints a table and writes a figure.

Run from the repository root:
    .venv/bin/python -m benchmarks.traffic [--seeds 5] [--counts 0 1 2 3 4 5 10 20]
        [--modes centralized distributed] [--figure docs/traffic.png] [--rows traffic.json]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import tempfile
import tomllib
from pathlib import Path

from benchmarks.rows import add_rows_option, load_rows, save_rows
from planner.schemes import plan_scheme
from testbed.config.scenario import scenario_from_dict
from testbed.experiments.round import execute_round

ROOT = Path(__file__).resolve().parents[1]


def run(base: dict, mode: str, count: int, seed: int, tmp: Path) -> dict:
    """One round with `count` noncooperative robots."""
    data = {**base, "seed": seed, "noncooperative": {**base.get("noncooperative", {}), "count": count}}
    scenario = scenario_from_dict(data)
    plan = plan_scheme("joint", scenario.problem())
    record = execute_round(scenario, plan, mode=mode, seed=seed, log_path=str(tmp / f"{mode}-{count}-{seed}.mcap"),
                           show_progress=False)
    row = {"mode": mode, "count": count, "seed": seed, "mission_s": record.mission_s,
           "planned_s": float(plan.total_s), "wet": int(record.collisions["wet_robot"]),
           "completed": record.completed, "satisfied": all(record.satisfied), "fault": record.fault}
    print(f"{mode:>11} {count:3d} robots seed {seed}: mission {row['mission_s']:6.1f} s (planned "
          f"{row['planned_s']:.1f}), WET collisions {row['wet']}"
          + ("" if row["completed"] else f", FAULT {row['fault']}"), flush=True)
    return row


def table(rows: list[dict]) -> None:
    """Mission mean and spread per mode and count, with the WET-robot collisions."""
    print(f"\n{'mode':>11} {'robots':>6} {'rounds':>6} {'mission mean s':>14} {'sd':>5} {'completed':>9} "
          f"{'WET coll':>8}")
    for mode in dict.fromkeys(r["mode"] for r in rows):
        for count in dict.fromkeys(r["count"] for r in rows):
            cell = [r for r in rows if r["mode"] == mode and r["count"] == count]
            missions = [r["mission_s"] for r in cell if r["completed"]]
            mean = statistics.mean(missions) if missions else float("nan")
            sd = statistics.pstdev(missions) if missions else float("nan")
            print(f"{mode:>11} {count:6d} {len(cell):6d} {mean:14.1f} {sd:5.1f} "
                  f"{sum(r['completed'] for r in cell):>4}/{len(cell):<4} {sum(r['wet'] for r in cell):8d}")


def figure(rows: list[dict], path: Path) -> None:
    """Mission time against robots: each mode's mean and every round, the plan's time beside."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for mode, marker in (("centralized", "o"), ("distributed", "s")):
        counts = sorted({r["count"] for r in rows if r["mode"] == mode and r["completed"]})
        if not counts:
            continue
        cells = [[r["mission_s"] for r in rows if r["mode"] == mode and r["count"] == c and r["completed"]]
                 for c in counts]
        line = ax.plot(counts, [statistics.mean(c) for c in cells], marker=marker, label=f"{mode} (mean)")[0]
        # Every round as a dot: a few long rounds make the spread, not a wide band of them.
        ax.scatter([c for c, cell in zip(counts, cells, strict=True) for _ in cell], [m for cell in cells for m in cell],
                   s=14, alpha=0.4, color=line.get_color(), label=f"{mode} (each round)")
    planned = statistics.mean(r["planned_s"] for r in rows)
    ax.axhline(planned, color="grey", linestyle="--", label=f"planned ({planned:.0f} s)")
    ax.set_xticks(sorted({r["count"] for r in rows}))
    ax.set_xlabel("noncooperative robots on the floor")
    ax.set_ylabel("mission time, s")
    ax.set_title("paper20: the WET robot's mission against traffic")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    print(f"figure written to {path}")


def main() -> None:
    """Run the rounds, print each, then the table and the figure."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper20.toml"))
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--counts", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5, 10, 20])
    parser.add_argument("--modes", nargs="+", default=["centralized", "distributed"],
                        choices=["centralized", "distributed"])
    parser.add_argument("--figure", default=str(ROOT / "docs" / "traffic.png"))
    add_rows_option(parser)
    args = parser.parse_args()
    base = tomllib.loads(Path(args.scenario).read_text())
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, python {platform.python_version()}")
    tmp = Path(tempfile.mkdtemp(prefix="wetbed-traffic-"))
    rows = load_rows(args.rows)
    done = {(r["mode"], r["count"], r["seed"]) for r in rows}
    for mode in args.modes:
        for count in args.counts:
            for seed in range(1, args.seeds + 1):
                if (mode, count, seed) not in done:
                    rows.append(run(base, mode, count, seed, tmp))
                    save_rows(args.rows, rows)
    rows.sort(key=lambda r: (r["mode"], r["count"], r["seed"]))
    table(rows)
    figure(rows, Path(args.figure))


if __name__ == "__main__":
    main()
