"""Environments: the scenario library, the two motion models, and planning with obstacles against without.

Three tables, each its own part (`--parts`):
- library: for each scenario of scenarios/, the joint plan (stops, predicted mission, solve time)
  and one centralized round (measured mission, harvesters satisfied, WET-robot collisions);
- models: on paper20 and the warehouse, each motion model's plan (its round-1 prediction) against
  the mission it measures: on the empty floor (no noncooperative robot: what the model prices),
  and among the scenario's robots in centralized and distributed mode over seeds (the kinematic
  model prices their traffic: its empty-floor prediction is the same plan priced without it);
- solve: the joint planner's solve time on the same harvesters with the floor's obstacles and
  without them.

Run from the repository root:
    .venv/bin/python -m benchmarks.environments [--parts library models solve] [--seeds 3] [--modes ...]
        [--rows environments.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import statistics
import tempfile
import time
from pathlib import Path

from benchmarks.rows import add_rows_option, load_rows, save_rows
from planner.plan import make_plan
from planner.schemes import plan_scheme
from testbed.config.scenario import Scenario, load
from testbed.experiments.round import execute_round

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ("paper20", "warehouse", "office", "crowded", "large")
MODELS_ON = ("paper20", "warehouse")


def _scenario(name: str, motion_model: str = "straight") -> Scenario:
    scenario = load(ROOT / "scenarios" / f"{name}.toml")
    return dataclasses.replace(scenario, planner=dataclasses.replace(scenario.planner, motion_model=motion_model))


def _round(scenario: Scenario, plan, mode: str, seed: int, tmp: Path, label: str = "") -> dict:
    t0 = time.perf_counter()
    record = execute_round(scenario, plan, mode=mode, seed=seed, log_path=str(tmp / f"{scenario.name}{label}-{mode}-{seed}.mcap"),
                           show_progress=False)
    return {"mission_s": record.mission_s, "completed": record.completed, "fault": record.fault,
            "satisfied": int(sum(record.satisfied)), "harvesters": len(record.satisfied),
            "wet": int(record.collisions["wet_robot"]), "wall_s": time.perf_counter() - t0}


def library(rows: list[dict], path: Path | None, tmp: Path, names: tuple[str, ...] = LIBRARY) -> None:
    """One plan and one centralized round per library scenario named."""
    for name in names:
        if any(r["part"] == "library" and r["scenario"] == name for r in rows):
            continue
        scenario = _scenario(name)
        t0 = time.perf_counter()
        plan = plan_scheme("joint", scenario.problem())
        solve = time.perf_counter() - t0
        row = {"part": "library", "scenario": name, "harvesters": len(scenario.harvesters.positions),
               "obstacles": len(scenario.obstacles), "robots": scenario.noncooperative.count,
               "stops": len(plan.anchors), "planned_s": plan.total_s, "solve_s": solve,
               **_round(scenario, plan, "centralized", scenario.seed, tmp)}
        rows.append(row)
        save_rows(path, rows)
        print(f"{name:>10}: {row['stops']} stops, planned {row['planned_s']:.1f} s in {solve:.1f} s; centralized "
              f"{row['mission_s']:.1f} s, {row['satisfied']}/{row['harvesters']} satisfied, WET {row['wet']}",
              flush=True)


def _runs(seeds: int, modes: list[str]) -> list[tuple[str, int]]:
    """The models part's rounds per plan: the empty floor once, then each mode over seeds 1..N."""
    runs = [("empty", 1)] if "centralized" in modes else []
    return runs + [(mode, seed) for mode in ("centralized", "distributed") if mode in modes
                   for seed in range(1, seeds + 1)]


def models(rows: list[dict], path: Path | None, tmp: Path, seeds: int, modes: list[str],
           which: tuple[str, ...] = ("straight", "kinematic")) -> None:
    """Each motion model's plan: predicted, measured on the empty floor, and among the robots in
    centralized and distributed mode over seeds."""
    for name in MODELS_ON:
        for model in which:
            scenario = _scenario(name, model)
            plan = plan_scheme("joint", scenario.problem())
            for mode, seed in _runs(seeds, modes):
                if any(r["part"] == "models" and (r["scenario"], r["model"], r["mode"], r["seed"]) ==
                       (name, model, mode, seed) for r in rows):
                    continue
                # The empty floor: the same plan with no noncooperative robot, what the model prices.
                ran = (dataclasses.replace(scenario, noncooperative=dataclasses.replace(scenario.noncooperative, count=0))
                       if mode == "empty" else scenario)
                # On the empty floor the plan's prediction holds no traffic: the same plan priced there.
                planned = make_plan(ran.problem(), plan.scheme, plan.anchors, plan.dwell_s).total_s \
                    if mode == "empty" else plan.total_s
                row = {"part": "models", "scenario": name, "model": model, "mode": mode, "seed": seed,
                       "planned_s": planned, "traffic": ran.traffic() if model == "kinematic" else 0.0,
                       **_round(ran, plan, "distributed" if mode == "distributed" else "centralized", seed, tmp,
                                label=f"-{model}" + ("-empty" if mode == "empty" else ""))}
                rows.append(row)
                save_rows(path, rows)
                print(f"{name:>10} {model:>9} {mode:>11} seed {seed}: planned {planned:.1f} s, "
                      f"measured {row['mission_s']:.1f} s ({planned / row['mission_s'] - 1:+.1%})", flush=True)


def solve(rows: list[dict], path: Path | None) -> None:
    """Joint solve time with and without each floor's obstacles, same harvesters."""
    for name in ("warehouse", "office", "crowded"):
        for obstacles in (True, False):
            if any(r["part"] == "solve" and (r["scenario"], r["with_obstacles"]) == (name, obstacles) for r in rows):
                continue
            scenario = _scenario(name)
            if not obstacles:
                scenario = dataclasses.replace(scenario, obstacles=())
            t0 = time.perf_counter()
            plan = plan_scheme("joint", scenario.problem())
            row = {"part": "solve", "scenario": name, "with_obstacles": obstacles, "solve_s": time.perf_counter() - t0,
                   "planned_s": plan.total_s, "stops": len(plan.anchors)}
            rows.append(row)
            save_rows(path, rows)
            print(f"{name:>10} {'with' if obstacles else 'without'} obstacles: {row['solve_s']:.1f} s, "
                  f"{row['stops']} stops, {row['planned_s']:.1f} s planned", flush=True)


def tables(rows: list[dict]) -> None:
    """The three tables, from whatever rows there are."""
    lib = [r for r in rows if r["part"] == "library"]
    if lib:
        print(f"\n{'scenario':>10} {'harv':>5} {'obst':>5} {'robots':>6} {'stops':>5} {'planned s':>9} {'solve s':>8} "
              f"{'measured s':>10} {'satisfied':>9} {'WET coll':>8}")
        for r in lib:
            print(f"{r['scenario']:>10} {r['harvesters']:5d} {r['obstacles']:5d} {r['robots']:6d} {r['stops']:5d} "
                  f"{r['planned_s']:9.1f} {r['solve_s']:8.1f} {r['mission_s']:10.1f} "
                  f"{r['satisfied']:>4}/{r['harvesters']:<4} {r['wet']:8d}")
    mod = [r for r in rows if r["part"] == "models"]
    if mod:
        print("\nerror: planned against measured; centralized and distributed: the mean over seeds")
        print(f"{'scenario':>10} {'model':>9} {'planned s':>9} {'empty s':>8} {'error':>7} {'centralized s':>13} "
              f"{'error':>7} {'n':>2} {'distributed s':>13} {'sd':>5} {'error':>7} {'n':>2}")
        for name in dict.fromkeys(r["scenario"] for r in mod):
            for model in ("straight", "kinematic"):
                cell = [r for r in mod if r["scenario"] == name and r["model"] == model]
                if cell:
                    among = next((r["planned_s"] for r in cell if r["mode"] != "empty"), cell[0]["planned_s"])
                    print(f"{name:>10} {model:>9} {among:9.1f} " + _measured(cell))
    sol = [r for r in rows if r["part"] == "solve"]
    if sol:
        print(f"\n{'scenario':>10} {'obstacles':>9} {'solve s':>8} {'stops':>5} {'planned s':>9}")
        for r in sol:
            print(f"{r['scenario']:>10} {'with' if r['with_obstacles'] else 'without':>9} {r['solve_s']:8.1f} "
                  f"{r['stops']:5d} {r['planned_s']:9.1f}")


def _measured(cell: list[dict]) -> str:
    """The empty floor's, centralized and distributed mission means of one plan, with the plan's error."""
    out = []
    for mode, width in (("empty", 8), ("centralized", 13), ("distributed", 13)):
        done = [r["mission_s"] for r in cell if r["mode"] == mode and r["completed"]]
        # Each mode against its own prediction: the empty floor's holds no traffic.
        planned = next((r["planned_s"] for r in cell if r["mode"] == mode), float("nan"))
        mean = statistics.mean(done) if done else float("nan")
        text = f"{mean:{width}.1f}"
        if mode == "distributed":
            text += f" {statistics.pstdev(done) if len(done) > 1 else float('nan'):5.1f}"
        text += f" {planned / mean - 1 if done else float('nan'):+7.1%}"
        out.append(text + ("" if mode == "empty" else f" {len(done):2d}"))
    return " ".join(out)


def main() -> None:
    """Run the parts asked for, then print every table."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--parts", nargs="+", default=["library", "models", "solve"],
                        choices=["library", "models", "solve"])
    parser.add_argument("--seeds", type=int, default=3, help="seeds per motion model and mode in the models part (default 3)")
    parser.add_argument("--modes", nargs="+", default=["centralized", "distributed"],
                        choices=["centralized", "distributed"],
                        help="the models part's rounds to run (default both; distributed rounds want the machine alone)")
    parser.add_argument("--models", nargs="+", default=["straight", "kinematic"], choices=["straight", "kinematic"],
                        help="the motion models the models part plans with (default both)")
    parser.add_argument("--library", nargs="+", default=list(LIBRARY), choices=LIBRARY,
                        help="the library part's scenarios (default all; `large` takes a quarter of an hour)")
    add_rows_option(parser)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, python {platform.python_version()}")
    rows = load_rows(args.rows)
    tmp = Path(tempfile.mkdtemp(prefix="wetbed-environments-"))
    if "library" in args.parts:
        library(rows, args.rows, tmp, tuple(args.library))
    if "models" in args.parts:
        models(rows, args.rows, tmp, args.seeds, args.modes, tuple(args.models))
    if "solve" in args.parts:
        solve(rows, args.rows)
    tables(rows)
    print(f"\nlogs in {tmp}")


if __name__ == "__main__":
    main()
