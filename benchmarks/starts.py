"""Start-up benchmark: many consecutive distributed round starts, counting those that fail.

Each start runs a short round of a small scenario (the tests' 5 m floor, two noncooperative robots
unless `--robots` says otherwise, on a floor grown so they fit): every process starts, the round
begins, runs `--sim-s` simulated seconds and ends at `testbed.max_round_s`. A start succeeds when
that is how the round ended (every process came up and stayed up, and the world's clock ran); any
other end, or an exception, is a failure, printed with its message. Beside each start: how many times
a process's liveliness token went (its lease ran out) and came back within the grace period, which
the orchestrator logs and which before the seventh session ended the round.

Run from the repository root: .venv/bin/python -m benchmarks.starts [--starts 200] [--robots 40]
"""

from __future__ import annotations

import argparse
import logging
import os
import platform
import time
from dataclasses import dataclass

from planner.errors import WetbedError
from planner.plan import Plan
from planner.schemes import plan_scheme
from testbed.config.scenario import Scenario, scenario_from_dict
from testbed.runners.orchestrator import run_distributed


@dataclass(frozen=True)
class Start:
    """The outcome of one start: `failure` None for a success, else what went wrong."""

    failure: str | None
    wall_s: float
    comebacks: tuple[str, ...] = ()


class Comebacks(logging.Handler):
    """Collects the orchestrator's messages about processes that came back after their token went."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        """Keep one message."""
        self.messages.append(record.getMessage())


def scenario(robots: int, sim_s: float) -> Scenario:
    """The tests' small scenario with `robots` noncooperative robots and a round of `sim_s` seconds."""
    side = max(5.0, 10.0 * (robots / 5) ** 0.5) if robots > 2 else 5.0
    return scenario_from_dict({
        "name": f"starts-{robots}", "seed": 4, "area": {"size_m": [side, side]},
        "wet_robot": {"start": [0.5, 0.5]},
        "harvesters": {"positions": [[1.5, 2.0], [1.8, 2.3], [3.8, 3.9], [4.0, 3.5]]},
        "noncooperative": {"count": robots}, "planner": {"search_kicks": 2},
        "testbed": {"max_round_s": sim_s},
    }, file=f"starts-{robots}.toml")


def one_start(case: Scenario, plan: Plan, seed: int, speed: float) -> Start:
    """Run one short round: a failure's message, or None when it ran to its time limit."""
    handler = Comebacks()
    logger = logging.getLogger("testbed.runners.orchestrator")
    logger.addHandler(handler)
    t0 = time.monotonic()
    try:
        failure = _failure(case, plan, seed, speed)
    finally:
        logger.removeHandler(handler)
    return Start(failure, time.monotonic() - t0, tuple(handler.messages))


def _failure(case: Scenario, plan: Plan, seed: int, speed: float) -> str | None:
    """What went wrong in one short round, or None."""
    try:
        record = run_distributed(case, plan, seed=seed, log_path=None, speed=speed)
    except WetbedError as exc:
        return f"{type(exc).__name__}: {exc}"
    limit = case.testbed.max_round_s
    if record.fault is None or "max_round_s" not in record.fault:
        return f"the round ended otherwise: {record.fault or 'completed'}"
    if record.sim_s < limit:
        return f"the world's clock reached {record.sim_s:g} s of {limit:g}"
    return None


def main() -> None:
    """Run the starts, print each failure and a final count."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--starts", type=int, default=200)
    parser.add_argument("--robots", type=int, default=2, help="noncooperative robot processes per round")
    parser.add_argument("--sim-s", type=float, default=1.0, help="simulated seconds per round")
    parser.add_argument("--speed", type=float, default=5.0, help="asked-for ratio of simulated to wall time")
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}; "
          f"{args.starts} starts of 1 + {args.robots + 1} processes", flush=True)
    logging.getLogger("testbed.runners.orchestrator").setLevel(logging.INFO)
    case = scenario(args.robots, args.sim_s)
    plan = plan_scheme("joint", case.problem())
    starts = []
    for i in range(1, args.starts + 1):
        start = one_start(case, plan, seed=i, speed=args.speed)
        starts.append(start)
        status = "ok" if start.failure is None else f"FAILED: {start.failure}"
        print(f"start {i}: {status} ({start.wall_s:.1f} s)", flush=True)
        for message in start.comebacks:
            print(f"  {message}", flush=True)
    summarize(starts)


def summarize(starts: list[Start]) -> None:
    """The final count."""
    failures = sum(s.failure is not None for s in starts)
    walls = sorted(s.wall_s for s in starts)
    disturbed = sum(bool(s.comebacks) for s in starts)
    print(f"{failures} failures in {len(starts)} starts; {sum(len(s.comebacks) for s in starts)} tokens came "
          f"back within the grace in {disturbed} starts; wall s per start: median {walls[len(walls) // 2]:.1f}, "
          f"max {walls[-1]:.1f}", flush=True)


if __name__ == "__main__":
    main()
