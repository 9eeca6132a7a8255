"""The fault matrix: how each imperfection of distributed mode, alone and together, degrades a round.

paper20 in distributed mode, N seeds per cell. The single-imperfection cells start from the ideal
round (no UWB noise, synchronised clocks, a perfect network) and add one thing: message loss,
latency, clock drift with offsets, UWB noise and outliers, or the physics server paused
(SIGSTOP, then SIGCONT) mid-round. Then the scenario as it is, and the worst cells together. Per cell:
rounds completed, rounds with every harvester satisfied, WET-robot collisions, mission time
against the ideal cell's, robot or physics processes left running after the round (none should),
and the faults of rounds that failed.

Run from the repository root:
    .venv/bin/python -m benchmarks.faults [--seeds 5] [--cells ideal "loss 30%" ...] [--list]
        [--rows faults.json]
"""

from __future__ import annotations

import argparse
import os
import platform
import signal
import statistics
import tempfile
import threading
import time
import tomllib
from collections.abc import Sequence
from pathlib import Path

from benchmarks.rows import add_rows_option, load_rows, save_rows
from planner.schemes import plan_scheme
from testbed.config.scenario import scenario_from_dict
from testbed.experiments.round import execute_round

ROOT = Path(__file__).resolve().parents[1]
IDEAL = {
    "uwb": {"sigma_m": 0.0, "outlier_probability": 0.0, "dropout_probability": 0.0},
    "clocks": {"offset_ms_max": 0.0, "drift_ppm_max": 0.0, "jitter_ms": 0.0},
    "network": {"latency_ms": 0.0, "drop_probability": 0.0},
}
DRIFT = {"clocks": {"offset_ms_max": 500.0, "drift_ppm_max": 1000.0, "jitter_ms": 2.0}}
WORST = {"network": {"latency_ms": 200.0, "drop_probability": 0.3}, **DRIFT,
         "uwb": {"sigma_m": 0.3, "outlier_probability": 0.2, "dropout_probability": 0.02}}
# cell -> (tables replacing the ideal ones, or None for the scenario as it is; pause of the physics server, s)
CELLS: dict[str, tuple[dict | None, float]] = {
    "ideal": ({}, 0.0),
    "loss 10%": ({"network": {"latency_ms": 0.0, "drop_probability": 0.1}}, 0.0),
    "loss 30%": ({"network": {"latency_ms": 0.0, "drop_probability": 0.3}}, 0.0),
    "latency 50 ms": ({"network": {"latency_ms": 50.0, "drop_probability": 0.0}}, 0.0),
    "latency 200 ms": ({"network": {"latency_ms": 200.0, "drop_probability": 0.0}}, 0.0),
    "latency 500 ms": ({"network": {"latency_ms": 500.0, "drop_probability": 0.0}}, 0.0),
    "drift 1000 ppm, 0.5 s": (DRIFT, 0.0),
    "uwb 0.1 m": ({"uwb": {"sigma_m": 0.1, "outlier_probability": 0.0, "dropout_probability": 0.0}}, 0.0),
    "uwb 0.2 m": ({"uwb": {"sigma_m": 0.2, "outlier_probability": 0.0, "dropout_probability": 0.0}}, 0.0),
    "uwb 0.3 m": ({"uwb": {"sigma_m": 0.3, "outlier_probability": 0.0, "dropout_probability": 0.0}}, 0.0),
    "uwb 0.1 m, 20% outliers": ({"uwb": {"sigma_m": 0.1, "outlier_probability": 0.2,
                                         "dropout_probability": 0.0}}, 0.0),
    "physics paused 0.5 s": ({}, 0.5),
    "as in the scenario": (None, 0.0),
    "worst together": (WORST, 0.0),
    "worst + 500 ms": ({**WORST, "network": {"latency_ms": 500.0, "drop_probability": 0.3}}, 0.0),
}


def scenario_data(base: dict, seed: int, tables: dict | None) -> dict:
    """paper20 for a seed with a cell's tables over the ideal ones (or as it is, for None)."""
    data = {k: dict(v) if isinstance(v, dict) else v for k, v in base.items()}
    data["seed"] = seed
    if tables is None:
        return data
    for name, table in {**IDEAL, **tables}.items():
        data[name] = {**data.get(name, {}), **table}
    return data


def physics_pid() -> int | None:
    """The pid of this process's physics-server child, if one runs."""
    me = os.getpid()
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            stat = Path(f"/proc/{name}/stat").read_text().rsplit(")", 1)[1].split()
            cmd = Path(f"/proc/{name}/cmdline").read_bytes()
        except OSError:
            continue
        if int(stat[1]) == me and b"physics" in cmd:
            return int(name)
    return None


def leftovers(processes: Sequence[tuple[str, int]]) -> int:
    """How many of a finished round's processes (name, pid) still run, zombies aside: none should."""
    count = 0
    for _, pid in processes:
        if pid == os.getpid():
            continue  # the orchestrator is this process
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        count += state != "Z"
    return count


def pause_later(after_s: float, pause_s: float, done: threading.Event) -> threading.Thread:
    """A thread that, `after_s` wall seconds into the round, stops the physics server for pause_s."""
    def run() -> None:
        if done.wait(after_s):
            return
        pid = physics_pid()
        if pid is None:
            return
        os.kill(pid, signal.SIGSTOP)
        time.sleep(pause_s)
        os.kill(pid, signal.SIGCONT)
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def run_cell(base: dict, name: str, seeds: Sequence[int], tmp: Path) -> list[dict]:
    """Every seed of one cell; a row per round."""
    tables, pause = CELLS[name]
    rows = []
    for seed in seeds:
        scenario = scenario_from_dict(scenario_data(base, seed, tables))
        plan = plan_scheme("joint", scenario.problem())
        done = threading.Event()
        if pause:
            # About a third into the round at the 3 to 4 times real time two cores give paper20.
            pause_later(20.0, pause, done)
        log = tmp / f"{name.replace(' ', '_').replace(',', '').replace('%', '')}-{seed}.mcap"
        t0 = time.monotonic()
        try:
            record = execute_round(scenario, plan, mode="distributed", seed=seed, log_path=str(log),
                                   show_progress=False)
        finally:
            done.set()
        row = {"cell": name, "seed": seed, "completed": record.completed, "satisfied": all(record.satisfied),
               "wet": int(record.collisions["wet_robot"]), "mission_s": record.mission_s, "fault": record.fault,
               "wall_s": time.monotonic() - t0, "left": leftovers(record.processes)}
        print(f"{name:>26} seed {seed}: {'completed' if row['completed'] else 'FAILED':>9}, mission "
              f"{row['mission_s']:6.1f} s, satisfied {sum(record.satisfied)}/{len(record.satisfied)}, "
              f"WET collisions {row['wet']}, {row['wall_s']:.0f} s wall, {row['left']} processes left"
              + (f", fault: {row['fault']}" if row["fault"] else ""), flush=True)
        rows.append(row)
    return rows


def table(rows: list[dict]) -> None:
    """One line per cell."""
    ideal = [r["mission_s"] for r in rows if r["cell"] == "ideal" and r["completed"]]
    reference = statistics.mean(ideal) if ideal else float("nan")
    print(f"\n{'cell':>26} {'completed':>9} {'satisfied':>9} {'WET coll':>8} {'mission s':>9} {'vs ideal':>8} "
          f"{'left':>4}")
    for name in dict.fromkeys(r["cell"] for r in rows):
        cell = [r for r in rows if r["cell"] == name]
        done = [r["mission_s"] for r in cell if r["completed"]]
        mean = statistics.mean(done) if done else float("nan")
        print(f"{name:>26} {sum(r['completed'] for r in cell):>4}/{len(cell):<4} "
              f"{sum(r['satisfied'] for r in cell):>4}/{len(cell):<4} {sum(r['wet'] for r in cell):8d} "
              f"{mean:9.1f} {mean / reference - 1.0:+8.1%} {sum(r['left'] for r in cell):4d}")


def main() -> None:
    """Run the cells, print each round, then the matrix."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper20.toml"))
    parser.add_argument("--seeds", type=int, default=5, help="seeds 1..N per cell (default 5)")
    parser.add_argument("--cells", nargs="+", default=list(CELLS), metavar="CELL",
                        help="cells to run, by name (default: all; see --list)")
    parser.add_argument("--list", action="store_true", help="list the cells and exit")
    add_rows_option(parser)
    args = parser.parse_args()
    if args.list:
        print("\n".join(CELLS))
        return
    unknown = [c for c in args.cells if c not in CELLS]
    if unknown:
        parser.error(f"unknown cell(s) {', '.join(map(repr, unknown))}; see --list")
    base = tomllib.loads(Path(args.scenario).read_text())
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, python {platform.python_version()}")
    tmp = Path(tempfile.mkdtemp(prefix="wetbed-faults-"))
    rows = load_rows(args.rows)
    for name in args.cells:
        done = {r["seed"] for r in rows if r["cell"] == name}
        for seed in range(1, args.seeds + 1):
            if seed not in done:
                rows += run_cell(base, name, [seed], tmp)
                save_rows(args.rows, rows)
    order = list(CELLS)
    table(sorted(rows, key=lambda r: (order.index(r["cell"]), r["seed"])))
    print(f"\nlogs in {tmp}")


if __name__ == "__main__":
    main()
