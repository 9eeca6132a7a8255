"""Safety benchmark: how often the WET robot touches anything, per mode and noncooperative behaviour.

For each seed, paper20's joint plan is run in centralized and distributed mode (as the scenario has
it: UWB noise, drifting clocks, latency, loss) against reciprocal and oblivious noncooperative robots.
Per round: WET-robot contact episodes (robots, harvesters, walls), contact episodes between any two
bodies, the least clearance from the WET robot to anything, the mission time, and whether every
harvester was satisfied; then a table per mode and behaviour. Every WET-robot contact is explained
from the round's log: when, with what, what the WET robot was doing, and (distributed mode) how far
its own position estimate was off.

Run from the repository root:
    .venv/bin/python -m benchmarks.safety --seeds 20 [--modes centralized distributed]
        [--behaviours reciprocal oblivious] [--jobs 2] [--rows safety.json]
--jobs runs that many centralized rounds at once (distributed rounds always run one at a time:
each already uses both cores).
"""

from __future__ import annotations

import argparse
import bisect
import math
import platform
import statistics
import tempfile
import tomllib
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from benchmarks.rows import add_rows_option, load_rows, save_rows
from planner.schemes import plan_scheme
from testbed.config.scenario import scenario_from_dict
from testbed.experiments.round import execute_round
from testbed.log.reader import read_log

ROOT = Path(__file__).resolve().parents[1]


def run_one(base: dict, mode: str, behaviour: str, seed: int, log: str) -> dict:
    """One round; its figures and the explanation of every WET-robot contact."""
    data = {**base, "seed": seed, "noncooperative": {**base.get("noncooperative", {}), "behaviour": behaviour}}
    scenario = scenario_from_dict(data)
    plan = plan_scheme("joint", scenario.problem())
    record = execute_round(scenario, plan, mode=mode, seed=seed, log_path=log, show_progress=False)
    return {"mode": mode, "behaviour": behaviour, "seed": seed, "mission_s": record.mission_s,
            "wet": int(record.collisions["wet_robot"]), "total": int(record.collisions["total"]),
            "clearance_m": record.min_clearance_m, "satisfied": all(record.satisfied),
            "completed": record.completed, "fault": record.fault,
            "interruptions": sum(e.kind == "dwell_end" and e.detail == "interrupted" for e in record.events),
            "contacts": explain(log)}


def phase(events: list[tuple[float, dict]], t: float) -> str:
    """What the WET robot was doing at simulated time t, from the round's events."""
    before = [m for s, m in events if s <= t and m["event"] in ("arrive", "dwell_start", "dwell_end")]
    if not before:
        return "driving to stop 1"
    last = before[-1]
    stop = last["stop"]
    if last["event"] == "dwell_end" and last["detail"] == "interrupted":
        return f"evading at stop {stop + 1}"
    if last["event"] == "dwell_end":
        return f"leaving stop {stop + 1}"
    return "home" if stop is None else f"at stop {stop + 1} ({last['event']})"


def explain(path: str) -> list[str]:
    """One line per WET-robot contact in the log at `path`."""
    log = read_log(path)
    events = log.topic("/round")
    truth = log.poses("wet0")
    estimates = log.topic("/robots/wet0/estimate")
    stamps = [t for t, _ in estimates]
    lines = []
    for t, msg in log.topic("/events"):
        text = msg.get("message", "")
        if not text.startswith("collision:") or "wet0" not in text:
            continue
        other = text.removeprefix("collision:").replace("wet0", "").replace(" and ", "").strip()
        i = min(int(np.searchsorted(truth[:, 0], t)), len(truth) - 1)
        x, y = truth[i, 1], truth[i, 2]
        line = f"t {t:6.1f} s, {other}, {phase(events, t)}, at ({x:.2f}, {y:.2f})"
        j = bisect.bisect_right(stamps, t) - 1
        if j >= 0:
            e = estimates[j][1]
            line += f", estimate {math.dist((x, y), (e['x_m'], e['y_m'])):.3f} m off"
        lines.append(line)
    return lines


def table(rows: list[dict]) -> None:
    """Per mode and behaviour: rounds, WET contacts, all contacts, least clearance, mission time."""
    print(f"\n{'mode':>11} {'behaviour':>10} {'rounds':>6} {'WET coll':>8} {'rounds w/':>9} {'all coll':>8} "
          f"{'least clear m':>13} {'mission mean s':>14} {'sd':>5} {'satisfied':>9} {'interrupts':>10}")
    for mode in dict.fromkeys(r["mode"] for r in rows):
        for behaviour in dict.fromkeys(r["behaviour"] for r in rows):
            cell = [r for r in rows if r["mode"] == mode and r["behaviour"] == behaviour]
            if not cell:
                continue
            missions = [r["mission_s"] for r in cell]
            print(f"{mode:>11} {behaviour:>10} {len(cell):6d} {sum(r['wet'] for r in cell):8d} "
                  f"{sum(r['wet'] > 0 for r in cell):9d} {sum(r['total'] for r in cell):8d} "
                  f"{min(r['clearance_m'] for r in cell):13.3f} {statistics.mean(missions):14.1f} "
                  f"{statistics.pstdev(missions):5.1f} {sum(r['satisfied'] for r in cell):>4}/{len(cell):<4} "
                  f"{sum(r['interruptions'] for r in cell):10d}")


def show(row: dict) -> None:
    """One round's line, and its contacts."""
    print(f"{row['mode']:>11} {row['behaviour']:>10} seed {row['seed']:3d}: mission {row['mission_s']:6.1f} s, "
          f"WET {row['wet']}, all {row['total']}, least clearance {row['clearance_m']:.3f} m, "
          f"{row['interruptions']} interrupted dwells" + ("" if row["satisfied"] else ", NOT all satisfied")
          + ("" if row["completed"] else f", FAULT {row['fault']}"), flush=True)
    for line in row["contacts"]:
        print(f"{'':>24}{line}", flush=True)


def run_jobs(jobs: list[tuple], workers: int) -> Iterator[dict]:
    """Each job's row as it finishes, `workers` at a time (in their order)."""
    if workers <= 1 or len(jobs) <= 1:
        yield from (run_one(*job) for job in jobs)
        return
    with ProcessPoolExecutor(workers) as pool:
        yield from pool.map(run_one, *zip(*jobs, strict=True))


def main() -> None:
    """Run the rounds, print each, then the table."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper20.toml"))
    parser.add_argument("--seeds", type=int, default=20, help="seeds 1..N (default 20)")
    parser.add_argument("--first-seed", type=int, default=1)
    parser.add_argument("--modes", nargs="+", default=["centralized", "distributed"],
                        choices=["centralized", "distributed"])
    parser.add_argument("--behaviours", nargs="+", default=["reciprocal", "oblivious"],
                        choices=["reciprocal", "oblivious"])
    parser.add_argument("--jobs", type=int, default=2, help="centralized rounds at once (default 2)")
    add_rows_option(parser)
    args = parser.parse_args()
    base = tomllib.loads(Path(args.scenario).read_text())
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, python {platform.python_version()}")
    tmp = Path(tempfile.mkdtemp(prefix="wetbed-safety-"))
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    rows = load_rows(args.rows)
    done = {(r["mode"], r["behaviour"], r["seed"]) for r in rows}
    for mode in args.modes:
        jobs = [(base, mode, b, s, str(tmp / f"{mode}-{b}-{s}.mcap")) for b in args.behaviours for s in seeds
                if (mode, b, s) not in done]
        for row in run_jobs(jobs, args.jobs if mode == "centralized" else 1):
            show(row)
            rows.append(row)
            save_rows(args.rows, rows)
    order = {(m, b): k for k, (m, b) in enumerate((m, b) for m in args.modes for b in args.behaviours)}
    table(sorted(rows, key=lambda r: (order.get((r["mode"], r["behaviour"]), len(order)), r["seed"])))
    print(f"\nlogs in {tmp}")


if __name__ == "__main__":
    main()
