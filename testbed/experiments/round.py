"""One round in either mode, with its progress bar: the single entry point the commands use."""

from __future__ import annotations

import platform
import sys
from collections.abc import Sequence
from dataclasses import replace
from importlib import metadata
from pathlib import Path

from planner.fleet_plan import FleetPlan
from planner.plan import Plan
from testbed.config.roster import check_agent_classes, robot_ids
from testbed.config.scenario import Scenario
from testbed.log.report import RoundRecord
from testbed.runners.centralized import run_centralized
from testbed.runners.orchestrator import run_distributed
from testbed.viz.progress import ProgressBar


def run_metadata(scenario: Scenario, mode: str, seed: int, round_no: int) -> dict:
    """The MCAP `run` metadata record: what ran, how, and with which versions."""
    versions = {name: metadata.version(name) for name in ("wetbed", "pybullet", "eclipse-zenoh", "mcap")}
    return {"name": f"{scenario.name}-{mode}-seed{seed}-round{round_no}", "mode": mode, "seed": seed,
            "round": round_no, "python": platform.python_version(), "versions": versions,
            "processes": [{"name": "wetbed", "role": "centralized runner"}] if mode == "centralized"
            else [{"name": "orchestrator"}, {"name": "physics"}] + [{"name": i} for i in robot_ids(scenario)]}


def execute_round(scenario: Scenario, plan: Plan | FleetPlan, *, mode: str, seed: int, log_path: str | None,
                  round_no: int = 1, gui: bool = False, show_progress: bool = True, speed: float = 10.0,
                  external: Sequence[str] = (), listen: str | None = None, live: str | None = None) -> RoundRecord:
    """Run one round of the plan in the testbed and return what it measured; `live` (HOST:PORT): serve it
    over Foxglove's WebSocket protocol while it runs, from the process that owns the physics (a
    centralized round then paced at `speed` too, as a distributed one always is)."""
    check_agent_classes(scenario)  # a bad agent plug-in is bad input, before any process starts
    expected = plan.makespan_s if isinstance(plan, FleetPlan) else plan.total_s
    bar = ProgressBar(expected, label=f"round {round_no}") if show_progress else None
    meta = run_metadata(scenario, mode, seed, round_no)
    try:
        if mode == "centralized":
            record = run_centralized(scenario, plan, seed=seed, round_no=round_no, log_path=log_path,
                                     run_meta=meta, gui=gui, progress=bar.update if bar else None, live=live,
                                     speed=speed if live is not None else None)  # paced to be watched
        elif mode == "distributed":
            record = run_distributed(scenario, plan, seed=seed, round_no=round_no, log_path=log_path,
                                     run_meta=meta, speed=speed, external=external, listen=listen, live=live,
                                     progress=bar.update if bar else None,
                                     announce=lambda text: print(text, file=sys.stderr, flush=True))
        else:
            raise ValueError(f"unknown mode {mode!r}")
    finally:
        if bar is not None:
            bar.close(bar.last_s)
    if log_path is not None and Path(log_path).exists():
        # The report comes from the log, as `wetbed replay` rebuilds it: one way to measure a round.
        from testbed.log.reader import read_log
        from testbed.log.replay import record_from_log

        from_log = record_from_log(read_log(log_path))
        record = replace(from_log, log=log_path, processes=record.processes or from_log.processes)
    return record
