"""The radio in a dynamic environment: what the physical radio costs a mission, and what closed-loop
charging and HIL win back.

For each scenario (paper20: robots as blockers; the warehouse: shelves and robots), radio (`ideal`,
`3gpp-inh` with Rician fading), mode and seed: the joint plan (under 3gpp-inh the planner believes the
shelves' blockage), then three rounds: open-loop (the plan's dwell), closed-loop (dwell on the
harvesters' reports, re-plan what is missing), and HIL (the models refitted from the open-loop
round's log, re-planned, run open-loop). Per round: harvesters satisfied, the least energy against the
requirement, mission time, energy spent (motion power times mission, the paper's accounting) and
re-plans. The table gives per (scenario, radio, mode, variant) the mean over seeds and the rounds
that satisfied every harvester.

The speed part (`--parts speed`, alone on the machine): the real-time factor of one centralized
paper20 round (logged, as `wetbed run` does) with the ideal radio, 3gpp-inh, and 3gpp-inh with Rician
fading, interleaved `--repeats` times; the median of each and its loss against the ideal radio.

Run from the repository root (distributed rounds one at a time: two on 2 cores distort both):
    .venv/bin/python -m benchmarks.radio [--parts rounds speed] [--scenarios paper20 warehouse]
        [--seeds 5] [--modes centralized distributed] [--radios ideal 3gpp-inh] [--jobs 2]
        [--repeats 3] [--rows radio.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from benchmarks.rows import add_rows_option, load_rows, save_rows
from planner.schemes import plan_scheme
from testbed.config.scenario import RfConfig, Scenario, load
from testbed.experiments.hil import run_hil
from testbed.experiments.round import execute_round

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = ("open", "closed", "hil")


def scenario_of(name: str, radio: str, charging: str = "open-loop") -> Scenario:
    """A library scenario with the radio and the charging asked for."""
    s = load(ROOT / "scenarios" / f"{name}.toml")
    rf = RfConfig() if radio == "ideal" else RfConfig(model="3gpp-inh", small_scale="rician")
    return dataclasses.replace(s, world=dataclasses.replace(s.world, rf=rf),
                               wet_robot=dataclasses.replace(s.wet_robot, charging=charging))


def _row(record, scenario: Scenario, wall_s: float) -> dict:
    req = scenario.harvesters.requirement_j
    return {"completed": record.completed, "fault": record.fault, "satisfied": int(sum(record.satisfied)),
            "harvesters": len(record.satisfied), "least": float(min(record.energy_j)) / req,
            "mission_s": record.mission_s, "spent_j": record.mission_s * scenario.wet_robot.motion_power_w,
            "replans": record.replans or 0, "wall_s": wall_s}


def job(key: tuple[str, str, str, int], tmp: str) -> list[dict]:
    """The three variants' rounds of one (scenario, radio, mode, seed)."""
    name, radio, mode, seed = key
    base = {"scenario": name, "radio": radio, "mode": mode, "seed": seed}
    opened = scenario_of(name, radio)
    plan = plan_scheme("joint", dataclasses.replace(opened.problem(), seed=seed))
    rows = []
    log = str(Path(tmp) / f"{name}-{radio}-{mode}-{seed}-open.mcap")
    t0 = time.perf_counter()
    record = execute_round(opened, plan, mode=mode, seed=seed, log_path=log, show_progress=False)
    rows.append(base | {"variant": "open", "planned_s": plan.total_s} | _row(record, opened, time.perf_counter() - t0))
    closed = scenario_of(name, radio, "closed-loop")
    t0 = time.perf_counter()
    record = execute_round(closed, plan, mode=mode, seed=seed, show_progress=False,
                           log_path=str(Path(tmp) / f"{name}-{radio}-{mode}-{seed}-closed.mcap"))
    rows.append(base | {"variant": "closed", "planned_s": plan.total_s} | _row(record, closed, time.perf_counter() - t0))
    t0 = time.perf_counter()
    hil = run_hil(opened, mode=mode, rounds=1, seed=seed, log_dir=Path(tmp) / f"{name}-{radio}-{mode}-{seed}-hil",
                  from_log=log, show_progress=False)
    last = hil.rounds[-1]
    rows.append(base | {"variant": "hil", "planned_s": last.plan.total_s} | _row(last.record, opened, time.perf_counter() - t0))
    return rows


def table(rows: list[dict]) -> None:
    """Means over seeds per (scenario, radio, mode, variant)."""
    print(f"\n{'scenario':>10} {'radio':>9} {'mode':>12} {'variant':>8} {'seeds':>5} {'all sat.':>8} "
          f"{'satisfied':>9} {'least':>6} {'mission s':>9} {'spent J':>8} {'replans':>7} {'vs open':>8}")
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["scenario"], r["radio"], r["mode"], r["variant"]), []).append(r)
    for key in sorted(groups, key=lambda k: (k[0], k[1], k[2], VARIANTS.index(k[3]))):
        g = groups[key]
        opened = groups.get(key[:3] + ("open",), [])
        mission = statistics.mean(r["mission_s"] for r in g)
        ratio = mission / statistics.mean(r["mission_s"] for r in opened) - 1 if opened else float("nan")
        print(f"{key[0]:>10} {key[1]:>9} {key[2]:>12} {key[3]:>8} {len(g):>5} "
              f"{sum(r['satisfied'] == r['harvesters'] for r in g):>4}/{len(g):<3} "
              f"{statistics.mean(r['satisfied'] / r['harvesters'] for r in g):>9.1%} "
              f"{statistics.mean(r['least'] for r in g):>6.2f} {mission:>9.1f} "
              f"{statistics.mean(r['spent_j'] for r in g):>8.0f} {statistics.mean(r['replans'] for r in g):>7.1f} "
              f"{ratio:>+8.1%}")
    print("least: the least energy of a harvester over the requirement (mean over seeds); all sat.: rounds that "
          "satisfied every harvester; vs open: mean mission against open-loop's")


def speed(repeats: int) -> None:
    """Real-time factor of a centralized paper20 round under each radio, interleaved, medians; and the
    round's CPU time in this process (steadier than wall time on a shared machine)."""
    radios = {"ideal": RfConfig(), "3gpp-inh": RfConfig(model="3gpp-inh"),
              "3gpp-inh rician": RfConfig(model="3gpp-inh", small_scale="rician")}
    base = load(ROOT / "scenarios" / "paper20.toml")
    plan = plan_scheme("joint", base.problem())
    factors: dict[str, list[float]] = {name: [] for name in radios}
    cpu: dict[str, list[float]] = {name: [] for name in radios}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeats):
            for name, rf in radios.items():
                s = dataclasses.replace(base, world=dataclasses.replace(base.world, rf=rf))
                c0 = time.process_time()
                record = execute_round(s, plan, mode="centralized", seed=1, log_path=str(Path(tmp) / "speed.mcap"),
                                       show_progress=False)
                cpu[name].append(record.sim_s / (time.process_time() - c0))
                factors[name].append(record.realtime_factor)
    ideal, ideal_cpu = statistics.median(factors["ideal"]), statistics.median(cpu["ideal"])
    print(f"\n{'radio':>16} {'real-time factor (median)':>26} {'each':>30} {'vs ideal':>9} "
          f"{'sim s per CPU s':>16} {'vs ideal':>9}")
    for name, got in factors.items():
        print(f"{name:>16} {statistics.median(got):>26.2f} {' '.join(f'{f:.2f}' for f in got):>30} "
              f"{statistics.median(got) / ideal - 1:>+9.1%} {statistics.median(cpu[name]):>16.2f} "
              f"{statistics.median(cpu[name]) / ideal_cpu - 1:>+9.1%}")


def main() -> None:
    """Run what --rows does not hold yet, then print the table."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenarios", nargs="+", default=["paper20", "warehouse"])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--modes", nargs="+", default=["centralized", "distributed"])
    parser.add_argument("--radios", nargs="+", default=["ideal", "3gpp-inh"])
    parser.add_argument("--jobs", type=int, default=2, help="centralized jobs side by side")
    parser.add_argument("--parts", nargs="+", default=["rounds"], choices=["rounds", "speed"])
    parser.add_argument("--repeats", type=int, default=3, help="speed: rounds of each radio")
    add_rows_option(parser)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, python {platform.python_version()}")
    if "speed" in args.parts:
        speed(args.repeats)
    if "rounds" not in args.parts:
        return
    rows = load_rows(args.rows)
    done = {(r["scenario"], r["radio"], r["mode"], r["seed"]) for r in rows}
    keys = [(s, radio, mode, seed) for mode in args.modes for s in args.scenarios for radio in args.radios
            for seed in range(1, args.seeds + 1) if (s, radio, mode, seed) not in done]
    with tempfile.TemporaryDirectory() as tmp:
        central = [k for k in keys if k[2] == "centralized"]
        with ProcessPoolExecutor(max(1, args.jobs)) as pool:
            for got in pool.map(job, central, [tmp] * len(central)):
                rows += got
                save_rows(args.rows, rows)
                print(" ".join(f"{got[0][k]}" for k in ("scenario", "radio", "mode", "seed")), "done", flush=True)
        for key in (k for k in keys if k[2] != "centralized"):
            rows += job(key, tmp)
            save_rows(args.rows, rows)
            print(" ".join(map(str, key)), "done", flush=True)
    table(rows)


if __name__ == "__main__":
    main()
