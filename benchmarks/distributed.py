"""Distributed-mode benchmark: paper20 against centralized mode, what each imperfection costs, and scaling.

Part 1 (--seeds N): for each seed, the joint plan run in centralized mode and in distributed mode as
the scenario has it, with UWB noise off, with clocks synchronised, and with both (and the network
ideal: no latency, no drops); mission and motion time per variant, mean and spread.
Part 2 (--robots 5 10 20 40 60 80 100 150): the real-time factor distributed mode reaches when asked for 10 times real
time, and whether it holds real time when asked for 1, against centralized mode, for a fixed stretch of
simulated time, as the number of noncooperative robot processes grows (on a floor grown so they fit).
Asking for far more than the machine can give makes every robot process spin to catch up, and on two
cores that starves Zenoh's own threads until leases expire. Beside each distributed run, where the time
went: the cores the physics server, the robot processes together and this process (the orchestrator,
with the Zenoh router) used over the round, from /proc, and the wall seconds outside the round (its
processes' start-up, the zygote's forks included, until simulated time first moves: "up s"; and their
stop, from the last simulated time seen to the return: "down s"). `--physics-hz` grows the floors with
cheaper physics (fewer, longer steps).

Run from the repository root: .venv/bin/python -m benchmarks.distributed [--seeds 5] [--robots 5 10 20 40]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import threading
import time
import tomllib
from pathlib import Path
from typing import Self

from planner.schemes import plan_scheme
from testbed.config.scenario import scenario_from_dict
from testbed.experiments.round import execute_round
from testbed.log.report import round_report
from testbed.runners.centralized import run_centralized
from testbed.runners.orchestrator import run_distributed

ROOT = Path(__file__).resolve().parents[1]
IDEAL = {
    "uwb": {"sigma_m": 0.0, "outlier_probability": 0.0, "dropout_probability": 0.0},
    "clocks": {"offset_ms_max": 0.0, "drift_ppm_max": 0.0, "jitter_ms": 0.0},
    "network": {"latency_ms": 0.0, "drop_probability": 0.0},
}
VARIANTS = {
    "as in the scenario": (),
    "no UWB noise": ("uwb",),
    "synchronised clocks": ("clocks",),
    "both, ideal network": ("uwb", "clocks", "network"),
}


def with_tables(data: dict, **tables: dict) -> dict:
    """The scenario data with some tables replaced or merged."""
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    for name, table in tables.items():
        out[name] = {**out.get(name, {}), **table}
    return out


def part1(base: dict, seeds: int, tmp: Path) -> None:
    """Centralized against distributed, and each imperfection switched off."""
    print(f"{'seed':>4} {'variant':>22} {'mission s':>9} {'motion s':>8} {'satisfied':>9} {'wet coll':>8} "
          f"{'uwb raw':>7} {'uwb filt':>8} {'rtf':>5}")
    rows: dict[str, list[dict]] = {"centralized": []}
    rows.update({v: [] for v in VARIANTS})
    for seed in range(1, seeds + 1):
        scenario = scenario_from_dict({**base, "seed": seed})
        plan = plan_scheme("joint", scenario.problem())
        runs = [("centralized", scenario)]
        for variant, ideal in VARIANTS.items():
            data = with_tables({**base, "seed": seed}, **{t: IDEAL[t] for t in ideal})
            runs.append((variant, scenario_from_dict(data)))
        for name, case in runs:
            if name == "centralized":
                record = run_centralized(case, plan, seed=seed, log_path=None)
            else:
                log = tmp / f"{seed}-{name.replace(' ', '_').replace(',', '')}.mcap"
                record = execute_round(case, plan, mode="distributed", seed=seed, log_path=str(log), speed=10.0,
                                       show_progress=False)
            entry = round_report(record)
            rows[name].append(entry)
            uwb = entry.get("uwb_rmse_m") or {}
            print(f"{seed:>4} {name:>22} {entry['mission_s']:9.1f} {entry['motion_s']:8.1f} "
                  f"{sum(entry['satisfied']):>4}/{len(entry['satisfied']):<4} {entry['collisions']['wet_robot']:8d} "
                  f"{uwb.get('raw', float('nan')):7.3f} {uwb.get('filtered', float('nan')):8.3f} "
                  f"{entry['realtime_factor']:5.1f}" + ("" if entry["completed"] else f"  FAULT {entry['fault']}"),
                  flush=True)
    print(f"\n{'variant':>22} {'mission mean':>12} {'sd':>5} {'motion mean':>11} {'sd':>5} {'all satisfied':>13} "
          f"{'wet coll':>8}")
    for name, entries in rows.items():
        missions = [e["mission_s"] for e in entries]
        motions = [e["motion_s"] for e in entries]
        print(f"{name:>22} {statistics.mean(missions):12.1f} {statistics.pstdev(missions):5.1f} "
              f"{statistics.mean(motions):11.1f} {statistics.pstdev(motions):5.1f} "
              f"{sum(all(e['satisfied']) for e in entries):>8}/{len(entries):<4} "
              f"{sum(e['collisions']['wet_robot'] for e in entries):8d}")


class CoreUse:
    """Samples the CPU time of this process's children by kind (physics server, robots) from /proc."""

    def __init__(self, period_s: float = 0.25) -> None:
        self._period = period_s
        self._seen: dict[int, tuple[str, float]] = {}  # pid -> (kind, cpu seconds so far)
        self.samples: list[tuple[float, float, float, float]] = []  # (wall, physics, robots, self)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> Self:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        tick = os.sysconf("SC_CLK_TCK")
        me = os.getpid()
        while not self._stop.is_set():
            stats: dict[int, list[str]] = {}
            for name in os.listdir("/proc"):
                if name.isdigit():
                    try:
                        stats[int(name)] = Path(f"/proc/{name}/stat").read_text().rsplit(")", 1)[1].split()
                    except (OSError, IndexError):
                        continue
            for pid, stat in stats.items():
                # This process's children and grandchildren (the robots are the zygote's children).
                parent = int(stat[1])
                if me not in (parent, int(stats.get(parent, ["", "0"])[1])):
                    continue
                try:
                    cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").split()
                except OSError:
                    continue
                kind = "physics" if b"physics" in cmd else "robots" if b"agent" in cmd or b"testbed.runners.zygote" in cmd \
                    else None
                if kind is not None:
                    self._seen[pid] = (kind, (int(stat[11]) + int(stat[12])) / tick)
            times = os.times()
            self.samples.append((time.monotonic(),
                                 sum(c for k, c in self._seen.values() if k == "physics"),
                                 sum(c for k, c in self._seen.values() if k == "robots"),
                                 times.user + times.system))
            self._stop.wait(self._period)

    def cores(self, since: float) -> tuple[float, float, float]:
        """Cores used by the physics server, the robots and this process from wall time `since` on."""
        start = min(self.samples, key=lambda s: abs(s[0] - since))
        end = self.samples[-1]
        span = max(end[0] - start[0], 1e-9)
        physics, robots, orchestrator = ((b - a) / span for a, b in zip(start[1:], end[1:], strict=True))
        return physics, robots, orchestrator


class Phases:
    """When a distributed round's simulated time first moved and when it was last seen (wall, monotonic):
    its start-up ends at the first, its stop begins at the last."""

    def __init__(self) -> None:
        self.first: float | None = None
        self.last: float | None = None

    def __call__(self, sim_s: float) -> None:
        if sim_s > 0.0:
            now = time.monotonic()
            self.first = now if self.first is None else self.first
            self.last = now


def part2(base: dict, robots: list[int], sim_s: float, tmp: Path, physics_hz: int | None = None,
          asks: tuple[float, ...] = (10.0, 1.0)) -> None:
    """Real-time factor against the number of robot processes."""
    print(f"\n{'robots':>6} {'floor m':>7} {'centralized x':>13} {'asked':>5} {'distributed x':>13} "
          f"{'completed':>9} {'wall s':>6} {'up s':>5} {'down s':>6} {'physics cores':>13} {'robot cores':>11} "
          f"{'orchestrator':>12}")
    for count in robots:
        side = max(10.0, 10.0 * (count / 5) ** 0.5)
        testbed = {"max_round_s": sim_s} | ({"physics_hz": physics_hz} if physics_hz else {})
        data = with_tables(base, noncooperative={"count": count}, testbed=testbed, area={"size_m": [side, side]})
        scenario = scenario_from_dict(data)
        plan = plan_scheme("joint", scenario.problem())
        central = run_centralized(scenario, plan, seed=1, log_path=None)
        for asked in asks:
            t0 = time.monotonic()
            phases = Phases()
            with CoreUse() as use:
                dist = run_distributed(scenario, plan, seed=1, progress=phases,
                                       log_path=str(tmp / f"scale-{count}-{asked:g}.mcap"), speed=asked)
                ended = time.monotonic()
            wall = ended - t0
            up = (phases.first or ended) - t0
            down = ended - (phases.last or ended)
            # Over the round itself (its wall time counts from its start), not the processes' start-up.
            physics, robot, orchestrator = use.cores(ended - dist.wall_s)
            # The round ends at max_round_s by design; any other end is a fault of the run.
            ran = dist.fault is not None and "max_round_s" in dist.fault
            print(f"{count:>6} {side:7.1f} {central.sim_s / central.wall_s:13.2f} {asked:5.0f} "
                  f"{dist.sim_s / max(dist.wall_s, 1e-9):13.2f} {'yes' if ran else 'no':>9} {wall:6.1f} "
                  f"{up:5.1f} {down:6.1f} {physics:13.2f} {robot:11.2f} {orchestrator:12.2f}"
                  + ("" if ran else f"  ({dist.fault})"), flush=True)


def main() -> None:
    """Print part 1, then part 2."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper20.toml"))
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--robots", type=int, nargs="*", default=[5, 10, 20, 40])
    parser.add_argument("--scale-sim-s", type=float, default=30.0, help="simulated seconds per scaling run")
    parser.add_argument("--physics-hz", type=int, default=None,
                        help="scaling: the floors' [testbed] physics_hz (default the scenario's)")
    parser.add_argument("--asks", type=float, nargs="+", default=[10.0, 1.0],
                        help="scaling: the speeds asked of distributed mode (default 10 and 1)")
    args = parser.parse_args()
    base = tomllib.loads(Path(args.scenario).read_text())
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, python {platform.python_version()}")
    tmp = Path(tempfile.mkdtemp(prefix="wetbed-dist-"))
    if args.seeds:
        part1(base, args.seeds, tmp)
    if args.robots:
        part2(base, args.robots, args.scale_sim_s, tmp, args.physics_hz, tuple(args.asks))


if __name__ == "__main__":
    main()
