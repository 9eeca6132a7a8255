"""Hardware-in-the-loop rounds: plan, execute in the testbed, refit the models from the round's log, plan again.

Each round writes its own MCAP log; the next round's models come from the logs alone (testbed/log/replay.py
reads the measurements, planner/hil.py refits): measured legs become edges of the motion-time model and
the rest are scaled by a fitted factor, the channel and harvester curves are fitted to the logged power
samples, and the candidate list is refined around the last plan and away from slow legs.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.anchors import Candidates, candidate_anchors
from planner.fleet_plan import FleetPlan
from planner.hil import (
    Measurements,
    combine,
    plan_changed,
    radio_models,
    refine_candidates,
    refit,
    with_radio_models,
)
from planner.joint import plan_joint
from planner.plan import Plan, make_plan
from planner.problem import Problem
from planner.schemes import plan_scheme
from testbed.config.scenario import Scenario
from testbed.experiments.round import execute_round
from testbed.log.reader import read_log
from testbed.log.replay import measurements, record_from_log
from testbed.log.report import RoundRecord


@dataclass(frozen=True)
class HilRound:
    """One round: the plan it ran (as planned, with the models of that round) and what it measured."""

    plan: Plan | FleetPlan
    record: RoundRecord
    problem: Problem


@dataclass(frozen=True)
class HilResult:
    """Every round, and why the rounds stopped."""

    rounds: tuple[HilRound, ...]
    stopped: str


def plan_from_json(problem: Problem, plan: Mapping) -> Plan:
    """A Plan value from its JSON form (to refine candidates around a logged plan)."""
    anchors = np.array([s["anchor"] for s in plan["stops"]], float).reshape(-1, 2)
    dwell = np.zeros((len(anchors), problem.energy.codebook.size))
    for i, stop in enumerate(plan["stops"]):
        for d in stop["dwell"]:
            dwell[i, d["beam"]] += d["seconds"]
    return make_plan(problem, plan.get("scheme", "joint"), anchors, dwell)


def refit_through_file(base: Problem, measured: Measurements, path: Path) -> Problem:
    """The next round's problem refitted to what was measured; its radio models written to `path` (JSON,
    docs/formats.md) and read back from there, so the file is what the next plan is made with."""
    problem = refit(base, measured)
    path.write_text(json.dumps(radio_models(problem.energy, measured), indent=1) + "\n")
    return dataclasses.replace(problem, energy=with_radio_models(problem.energy, json.loads(path.read_text())))


def run_hil(scenario: Scenario, *, mode: str, rounds: int, seed: int, log_dir: str | Path,
            from_log: str | None = None, speed: float = 10.0, show_progress: bool = True,
            announce: Callable[[str], None] | None = None, scheme: str = "joint") -> HilResult:
    """HIL rounds until `rounds` have run or the plan stops changing (never fewer than two, unless one).

    The first round runs `scheme`'s plan; every re-plan is the joint planner's over the refined candidates.
    A fleet (`[wet_robot] starts`) plans every round with the fleet planner instead (run_fleet_hil)."""
    log_dir = Path(log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    if len(scenario.wet_robot.homes) > 1:
        return run_fleet_hil(scenario, mode=mode, rounds=rounds, seed=seed, log_dir=log_dir, from_log=from_log,
                             speed=speed, show_progress=show_progress, announce=announce, scheme=scheme)
    base = dataclasses.replace(scenario.problem(), seed=seed)
    harvesters = scenario.harvester_array()
    problem = base
    candidates: Candidates = candidate_anchors(problem)
    measured: Measurements | None = None
    if from_log is not None:
        log = read_log(from_log)
        measured = measurements(log, harvesters)
        problem = refit_through_file(base, measured, log_dir / "models-round0.json")
        candidates = refine_candidates(problem, plan_from_json(problem, record_from_log(log).plan), measured,
                                       candidates)
    done: list[HilRound] = []
    plan = plan_joint(problem, candidates) if scheme == "joint" else plan_scheme(scheme, problem)
    stopped = f"{rounds} rounds run"
    for number in range(1, rounds + 1):
        if announce is not None:
            announce(f"round {number}: {len(plan.anchors)} stops, {plan.total_s:.1f} s planned")
        log_path = str(log_dir / f"round{number}.mcap")
        record = execute_round(scenario, plan, mode=mode, seed=seed,
                               log_path=log_path, round_no=number, speed=speed, show_progress=show_progress)
        done.append(HilRound(plan, record, problem))
        if not record.completed:
            stopped = f"round {number} did not complete: {record.fault}"
            break
        if number == rounds:
            break
        this = measurements(read_log(log_path), harvesters)
        measured = this if measured is None else combine(measured, this)
        # Refit from the scenario's own problem with everything measured so far: edges accumulate.
        problem = refit_through_file(base, measured, log_dir / f"models-round{number}.json")
        candidates = refine_candidates(problem, plan, this, candidates)
        following = plan_joint(problem, candidates)
        if number >= 2 and not plan_changed(plan, following):
            stopped = f"the plan stopped changing after round {number}"
            break
        plan = following
    return HilResult(tuple(done), stopped)


def run_fleet_hil(scenario: Scenario, *, mode: str, rounds: int, seed: int, log_dir: Path,
                  from_log: str | None = None, speed: float = 10.0, show_progress: bool = True,
                  announce: Callable[[str], None] | None = None, scheme: str = "joint") -> HilResult:
    """HIL rounds of a fleet: every round's fleet plan made with the models refitted from all rounds so
    far (legs of every robot; power samples where one robot's beam alone holds a harvester)."""
    from planner.fleet import FLEET_SCHEMES, plan_fleet

    base = dataclasses.replace(scenario.problem(), seed=seed)
    starts = np.array(scenario.wet_robot.homes, float)
    harvesters = scenario.harvester_array()
    half = scenario.world_energy().codebook.half_width_rad
    problem = base
    measured: Measurements | None = None
    if from_log is not None:
        measured = measurements(read_log(from_log), harvesters, half)
        problem = refit_through_file(base, measured, log_dir / "models-round0.json")
    plan = plan_fleet(problem, starts, scheme) if scheme in FLEET_SCHEMES else \
        plan_fleet(problem, starts, "split", region_scheme=scheme)
    done: list[HilRound] = []
    stopped = f"{rounds} rounds run"
    for number in range(1, rounds + 1):
        if announce is not None:
            announce(f"round {number}: {len(plan.tours)} robots, {sum(len(t.anchors) for t in plan.tours)} stops, "
                     f"{plan.makespan_s:.1f} s planned")
        log_path = str(log_dir / f"round{number}.mcap")
        record = execute_round(scenario, plan, mode=mode, seed=seed, log_path=log_path, round_no=number,
                               speed=speed, show_progress=show_progress)
        done.append(HilRound(plan, record, problem))
        if not record.completed:
            stopped = f"round {number} did not complete: {record.fault}"
            break
        if number == rounds:
            break
        this = measurements(read_log(log_path), harvesters, half)
        measured = this if measured is None else combine(measured, this)
        problem = refit_through_file(base, measured, log_dir / f"models-round{number}.json")
        following = plan_fleet(problem, starts, "joint")
        if number >= 2 and not fleet_changed(plan, following):
            stopped = f"the plan stopped changing after round {number}"
            break
        plan = following
    return HilResult(tuple(done), stopped)


def fleet_changed(a: FleetPlan, b: FleetPlan) -> bool:
    """Whether two fleet plans differ: in any tour, as plan_changed has it."""
    return len(a.tours) != len(b.tours) or any(plan_changed(x, y) for x, y in zip(a.tours, b.tours, strict=True))
