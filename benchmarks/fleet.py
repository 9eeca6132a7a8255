"""Fleets: makespan and energy spent against the number of WET robots, joint fleet planning against the
split baseline.

For each scenario (paper20, the warehouse, the large floor) and fleet size N (1 to 4; the scenario's
start and, beyond it, starts spread along the walls: testbed.config.starts.fleet_starts), the joint
fleet plan and the split baseline (one balanced k-means region of harvesters per robot, each planned
alone with the joint scheme). The perfect case (`--parts plans`): the plans' makespan, energy spent
(motion power times every robot's mission, the paper's accounting) and planning time. Rounds
(`--parts rounds`, `--modes centralized distributed`, `--seeds` seeds): the same measured, the
harvesters satisfied, and the share of energy harvested while two or more beams held a harvester
(the curve bends down there: two charges at once give less than the two one after the other).

Run from the repository root:
    .venv/bin/python -m benchmarks.fleet [--parts plans rounds] [--scenarios paper20 warehouse large]
        [--robots 1 2 3 4] [--modes centralized distributed] [--seeds 3] [--rows fleet.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.rows import add_rows_option, load_rows, save_rows
from planner.fleet import plan_fleet
from planner.fleet_plan import FleetPlan, fleet_to_json
from testbed.config.roster import wet_ids
from testbed.config.scenario import Scenario, load
from testbed.experiments.round import execute_round
from testbed.log.messages import HarvesterPower
from testbed.log.reader import Log, read_log
from testbed.log.replay import beams_holding
from testbed.runners.orchestrator import RoundSetupError

ROOT = Path(__file__).resolve().parents[1]
SCHEMES = ("joint", "split")


def fleet_scenario(name: str, robots: int) -> Scenario:
    """A library scenario with `robots` WET robots: its start, then starts spread along the walls."""
    return load(ROOT / "scenarios" / f"{name}.toml").with_fleet(robots)


@dataclasses.dataclass(frozen=True)
class PlanCache:
    """Where rounds find their plans: a directory of plan/2 files (None: plan every time), whether a
    round waits for another process to write its plan, and the planner's workers."""

    folder: Path | None = None
    wait: bool = False
    workers: int = 2


def fleet_plan(s: Scenario, scheme: str, cache: PlanCache = PlanCache()) -> FleetPlan:
    """The fleet plan of one scheme (one robot: its joint plan, either way), from the cache if it holds it."""
    path = None if cache.folder is None else cache.folder / f"{s.name}-{len(s.wet_robot.homes)}-{scheme}.json"
    while path is not None and cache.wait and not path.exists():
        time.sleep(10.0)
    if path is not None and path.exists():
        plan = s.round_plan_from_json(json.loads(path.read_text()))
        assert isinstance(plan, FleetPlan)
        return plan
    problem = s.problem()
    problem = dataclasses.replace(problem, budget=dataclasses.replace(problem.budget, workers=cache.workers))
    plan = plan_fleet(problem, np.array(s.wet_robot.homes, float), scheme)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.with_suffix(".tmp").write_text(json.dumps(fleet_to_json(plan, s.name)))
        path.with_suffix(".tmp").replace(path)
    return plan


def plan_row(name: str, robots: int, scheme: str) -> dict:
    """One perfect-case row: the plan's makespan, energy spent and planning time."""
    s = fleet_scenario(name, robots)
    t0 = time.perf_counter()
    plan = fleet_plan(s, scheme)
    return {"part": "plans", "scenario": name, "robots": robots, "scheme": scheme, "makespan_s": plan.makespan_s,
            "spent_j": s.wet_robot.motion_power_w * plan.robots_total_s,
            "stops": [len(t.anchors) for t in plan.tours], "solve_s": time.perf_counter() - t0,
            "starts": [list(p) for p in s.wet_robot.homes]}


def overlap(log: Log, s: Scenario) -> float:
    """The share of the energy harvested while two or more WET robots' beams held the harvester
    (logged /harvesters/power samples, each robot's true pose)."""
    samples = log.typed(HarvesterPower.TOPIC, HarvesterPower)
    robots = wet_ids(s)
    if len(robots) < 2 or not samples:
        return 0.0
    t = np.array([ts for ts, _ in samples])
    p_dc = np.array([m.p_dc_w for _, m in samples], float)
    held = beams_holding(log, robots, s.harvester_array(), s.world_energy().codebook.half_width_rad, t).sum(axis=0)
    return float(p_dc[held >= 2].sum() / max(p_dc.sum(), 1e-300))


def round_row(name: str, robots: int, scheme: str, seed: int, mode: str = "centralized",
              cache: PlanCache = PlanCache()) -> dict:
    """One round of the scheme's fleet plan: makespan, energy spent, harvesters, contacts, overlap."""
    s = fleet_scenario(name, robots)
    s = dataclasses.replace(s, seed=seed)
    plan = fleet_plan(s, scheme, cache)
    with tempfile.TemporaryDirectory() as tmp:
        try:
            record = execute_round(s, plan, mode=mode, seed=seed, log_path=str(Path(tmp) / "r.mcap"),
                                   show_progress=False)
        except RoundSetupError:  # processes too slow to come up on a loaded machine: once more
            record = execute_round(s, plan, mode=mode, seed=seed, log_path=str(Path(tmp) / "r.mcap"),
                                   show_progress=False)
        # One robot has no overlap: its log (100 MB on the large floor) is not read a second time.
        together = overlap(read_log(str(Path(tmp) / "r.mcap")), s) if robots > 1 else 0.0
    return {"part": "rounds", "scenario": name, "robots": robots, "scheme": scheme, "seed": seed,
            "mode": mode, "planned_s": plan.makespan_s, "makespan_s": record.mission_s, "overlap": together,
            "spent_j": s.wet_robot.motion_power_w * record.robots_mission_s, "completed": record.completed,
            "fault": record.fault, "satisfied": int(sum(record.satisfied)), "harvesters": len(record.satisfied),
            "wet_collisions": int(record.collisions["wet_robot"]), "rtf": record.realtime_factor}


def _key(row: dict) -> tuple:
    return (row["part"], row.get("mode"), row["scenario"], row["robots"], row["scheme"], row.get("seed"))


def table(rows: list[dict]) -> None:
    """Makespan and energy against fleet size, joint against split, and against one robot."""
    for part, mode in dict.fromkeys((r["part"], r.get("mode")) for r in rows):
        mine = [r for r in rows if r["part"] == part and r.get("mode") == mode]
        print(f"\n{part if mode is None else f'{mode} rounds'}: makespan s, energy spent J (means over seeds), "
              "vs 1 robot, joint vs split" + ("; overlap: energy harvested under two beams or more" if mode else ""))
        print(f"{'scenario':>10} {'N':>2} {'joint s':>9} {'split s':>9} {'joint J':>8} {'split J':>8} "
              f"{'vs N=1':>7} {'j vs s':>7}" + ("  all sat.  overlap" if mode else "  solve s"))
        for name in dict.fromkeys(r["scenario"] for r in mine):
            one = [r["makespan_s"] for r in mine if r["scenario"] == name and r["robots"] == 1 and r["scheme"] == "joint"]
            for n in sorted({r["robots"] for r in mine if r["scenario"] == name}):
                got = {s: [r for r in mine if r["scenario"] == name and r["robots"] == n and r["scheme"] == s]
                       for s in SCHEMES}
                if not got["joint"]:
                    continue
                nan = float("nan")  # a cell not driven (the large floor's N=1 split: one region, the joint plan)
                mean = {s: statistics.mean(r["makespan_s"] for r in g) if g else nan for s, g in got.items()}
                spent = {s: statistics.mean(r["spent_j"] for r in g) if g else nan for s, g in got.items()}
                base = statistics.mean(one) if one else float("nan")
                rounds = got["joint"] + got["split"]
                tail = (f"  {sum(r['satisfied'] == r['harvesters'] and r['completed'] for r in rounds):>4}/{len(rounds):<4}"
                        f"  {statistics.mean(r['overlap'] for r in got['joint']):>6.1%}" if mode
                        else f"  {statistics.mean(r['solve_s'] for r in got['joint']):7.1f}")
                print(f"{name:>10} {n:>2} {mean['joint']:>9.1f} {mean['split']:>9.1f} {spent['joint']:>8.0f} "
                      f"{spent['split']:>8.0f} {mean['joint'] / base - 1:>+7.1%} "
                      f"{mean['joint'] / mean['split'] - 1:>+7.1%}" + tail)


def main() -> None:
    """Run what --rows does not hold yet, then print the tables."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--parts", nargs="+", default=["plans"], choices=["plans", "rounds"])
    parser.add_argument("--modes", nargs="+", default=["centralized"], choices=["centralized", "distributed"],
                        help="rounds: the modes (distributed rounds one at a time, alone on the machine)")
    parser.add_argument("--scenarios", nargs="+", default=["paper20", "warehouse", "large"])
    parser.add_argument("--robots", nargs="+", type=int, default=[1, 2, 3, 4])
    parser.add_argument("--seeds", type=int, default=3, help="rounds: seeds 1..N")
    parser.add_argument("--schemes", nargs="+", default=list(SCHEMES), choices=SCHEMES,
                        help="rounds: which plans to drive (default both)")
    parser.add_argument("--plans", type=Path, default=None, metavar="DIR",
                        help="rounds: keep each plan in DIR as plan/2 and drive the kept one (both modes the same plan)")
    parser.add_argument("--wait-plans", action="store_true",
                        help="rounds: wait for another process (--parts plans-only) to write each plan in --plans")
    parser.add_argument("--plans-only", action="store_true", help="only write the rounds' plans into --plans")
    parser.add_argument("--plan-workers", type=int, default=2, help="the planner's worker processes")
    add_rows_option(parser)
    args = parser.parse_args()
    cache = PlanCache(args.plans, args.wait_plans, args.plan_workers)
    if args.plans_only:
        for name in args.scenarios:
            for n in args.robots:
                for scheme in SCHEMES:
                    fleet_plan(fleet_scenario(name, n), scheme, cache)
                    print(f"planned {name} N={n} {scheme}", flush=True)
        return
    print(f"machine: {platform.machine()}, cpu, python {platform.python_version()}")
    rows = load_rows(args.rows)
    done = {_key(r) for r in rows}
    jobs = [("plans", None, name, n, scheme, None) for name in args.scenarios for n in args.robots
            for scheme in SCHEMES] if "plans" in args.parts else []
    if "rounds" in args.parts:
        jobs += [("rounds", mode, name, n, scheme, seed) for mode in args.modes for name in args.scenarios
                 for n in args.robots for scheme in args.schemes for seed in range(1, args.seeds + 1)]
    for part, mode, name, n, scheme, seed in jobs:
        if (part, mode, name, n, scheme, seed) in done:
            continue
        row = plan_row(name, n, scheme) if part == "plans" else round_row(name, n, scheme, seed, mode, cache)
        rows.append(row)
        save_rows(args.rows, rows)
        print(f"{part} {mode or ''} {name} N={n} {scheme}" + (f" seed {seed}" if seed else "")
              + f": {row['makespan_s']:.1f} s", flush=True)
    table(rows)


if __name__ == "__main__":
    main()
