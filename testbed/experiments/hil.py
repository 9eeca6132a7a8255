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
from testbed.log.reader import Log, read_log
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
    A fleet (`[wet_robot] starts`) is planned every round by the fleet planner instead, with the models
    refitted from every robot's legs and the power samples one robot's beam alone explains."""
    log_dir = Path(log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    base = dataclasses.replace(scenario.problem(), seed=seed)
    harvesters = scenario.harvester_array()
    fleet = len(scenario.wet_robot.homes) > 1
    half = scenario.world_energy().codebook.half_width_rad if fleet else None
    problem, measured = base, None
    log = read_log(from_log) if from_log is not None else None
    if log is not None:
        measured = measurements(log, harvesters, half)
        problem = refit_through_file(base, measured, log_dir / "models-round0.json")
    rounds_of: _FleetRounds | _OneRobotRounds = (_FleetRounds(scenario, scheme) if fleet
                                                 else _OneRobotRounds(scheme, problem, log, measured))
    plan: Plan | FleetPlan = rounds_of.first(problem)
    done: list[HilRound] = []
    stopped = f"{rounds} rounds run"
    for number in range(1, rounds + 1):
        if announce is not None:
            announce(f"round {number}: {rounds_of.describe(plan)}")
        log_path = str(log_dir / f"round{number}.mcap")
        record = execute_round(scenario, plan, mode=mode, seed=seed,
                               log_path=log_path, round_no=number, speed=speed, show_progress=show_progress)
        done.append(HilRound(plan, record, problem))
        if not record.completed:
            stopped = f"round {number} did not complete: {record.fault}"
            break
        if number == rounds:
            break
        this = measurements(read_log(log_path), harvesters, half)
        measured = this if measured is None else combine(measured, this)
        # Refit from the scenario's own problem with everything measured so far: edges accumulate.
        problem = refit_through_file(base, measured, log_dir / f"models-round{number}.json")
        following = rounds_of.next(problem, plan, this)
        if number >= 2 and not rounds_of.changed(plan, following):
            stopped = f"the plan stopped changing after round {number}"
            break
        plan = following
    return HilResult(tuple(done), stopped)


class _OneRobotRounds:
    """One WET robot's plans: the scheme's first, then the joint planner's over candidates refined
    around each plan and away from its slow legs."""

    def __init__(self, scheme: str, problem: Problem, log: Log | None, measured: Measurements | None) -> None:
        self.scheme = scheme
        self.candidates: Candidates = candidate_anchors(problem)
        if log is not None and measured is not None:
            self.candidates = refine_candidates(problem, plan_from_json(problem, record_from_log(log).plan), measured,
                                                self.candidates)

    def first(self, problem: Problem) -> Plan:
        return plan_joint(problem, self.candidates) if self.scheme == "joint" else plan_scheme(self.scheme, problem)

    def next(self, problem: Problem, plan: Plan | FleetPlan, this: Measurements) -> Plan:
        assert isinstance(plan, Plan)
        self.candidates = refine_candidates(problem, plan, this, self.candidates)
        return plan_joint(problem, self.candidates)

    @staticmethod
    def changed(a: Plan | FleetPlan, b: Plan | FleetPlan) -> bool:
        assert isinstance(a, Plan) and isinstance(b, Plan)
        return plan_changed(a, b)

    @staticmethod
    def describe(plan: Plan | FleetPlan) -> str:
        assert isinstance(plan, Plan)
        return f"{len(plan.anchors)} stops, {plan.total_s:.1f} s planned"


class _FleetRounds:
    """A fleet's plans: the scheme's first (a fleet scheme, or another per region), then the joint
    fleet planner's with the refitted models."""

    def __init__(self, scenario: Scenario, scheme: str) -> None:
        self.starts = np.array(scenario.wet_robot.homes, float)
        self.scheme = scheme

    def first(self, problem: Problem) -> FleetPlan:
        from planner.fleet import FLEET_SCHEMES, plan_fleet

        if self.scheme in FLEET_SCHEMES:
            return plan_fleet(problem, self.starts, self.scheme)
        return plan_fleet(problem, self.starts, "split", region_scheme=self.scheme)

    def next(self, problem: Problem, plan: Plan | FleetPlan, this: Measurements) -> FleetPlan:
        from planner.fleet import plan_fleet

        return plan_fleet(problem, self.starts, "joint")

    @staticmethod
    def changed(a: Plan | FleetPlan, b: Plan | FleetPlan) -> bool:
        """In any tour, as plan_changed has it."""
        assert isinstance(a, FleetPlan) and isinstance(b, FleetPlan)
        return len(a.tours) != len(b.tours) or any(plan_changed(x, y) for x, y in zip(a.tours, b.tours, strict=True))

    @staticmethod
    def describe(plan: Plan | FleetPlan) -> str:
        assert isinstance(plan, FleetPlan)
        return (f"{len(plan.tours)} robots, {sum(len(t.anchors) for t in plan.tours)} stops, "
                f"{plan.makespan_s:.1f} s planned")
