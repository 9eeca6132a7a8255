"""The round's planner service: a new plan for what the harvesters still miss, from where the WET robot
stands to home, when closed-loop charging asks for one (agents.wet.ReplanRequest).

A call in the centralized loop; in a distributed round the orchestrator answers the robot's Zenoh
query with it (the robot's process never imports the planner's search). The service remembers what
the plan being driven was predicted to give and what the harvesters had when it was given, so each new
plan is made for the missing energy over the yield the harvesters have shown (`yield_ratio`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from agents.wet import ReplanRequest
from planner.fleet_plan import FleetPlan
from planner.plan import Plan, make_plan, plan_to_json
from planner.schemes import plan_scheme
from testbed.config.roster import WET_ID, home_of, missing_j, replan_need_j, wet_ids
from testbed.config.scenario import Scenario

# A new plan never asks for more than this many times the missing energy (a harvester that showed
# almost no yield is blocked or out of reach: planning 100 times its need would only waste the round).
MAX_BOOST = 10.0


def yield_ratio(predicted_j: np.ndarray, before_j: np.ndarray, reported_j: np.ndarray, short: np.ndarray) -> float:
    """What the harvesters still short received from the plan driven, over what it predicted for them
    (`before_j`: their reports when it was given): at most 1, at least 1 / MAX_BOOST; 1 where nothing
    was predicted for them. Reports of the short are below their requirement, so never saturated."""
    predicted = float(np.sum(predicted_j[short]))
    if predicted <= 0.0:
        return 1.0
    got = float(np.sum(np.maximum(reported_j[short] - before_j[short], 0.0)))
    return float(np.clip(got / predicted, 1.0 / MAX_BOOST, 1.0))


def replan(scenario: Scenario, request: ReplanRequest, seed: int,
           home: tuple[float, float] | None = None, need_j: np.ndarray | None = None) -> Plan | None:
    """A joint plan (a `wetbed.plan/1` with `end`) from the robot's position to home (its start: `home`,
    wet0's by default) for each harvester's `need_j` (default what it misses: requirement less its
    latest report); None when none is missing."""
    base = scenario.problem()
    need = missing_j(scenario, request.energy_j) if need_j is None else np.asarray(need_j, float)
    short = np.nonzero(need > 1e-12)[0]
    if not len(short):
        return None
    start = np.asarray(request.position, float)
    # The workers of a sweep or of the CLI plan rounds; a re-plan is small and runs where it is asked.
    budget = dataclasses.replace(base.budget, workers=1)
    end = base.home if home is None else np.asarray(home, float)
    whole = dataclasses.replace(base, start=start, end=end, budget=budget, seed=seed)
    part = dataclasses.replace(whole, harvesters=base.harvesters[short], requirement_j=need[short])
    plan = plan_scheme("joint", part, seed=seed)
    # The same stops and dwell as a plan of the whole floor: energies for every harvester, scenario order.
    return make_plan(whole, "joint", plan.anchors, plan.dwell_s, solve_s=plan.solve_s)


@dataclass(frozen=True)
class Answer:
    """A new plan (None: go home), the need it was made for and the yield that need assumed."""

    plan: Plan | None
    need_j: np.ndarray
    yield_ratio: float = 1.0


class Replanner:
    """One round's re-plans: the first WET robot to ask takes every re-plan (each covers all that is
    missing); another that asks is told to go home."""

    def __init__(self, scenario: Scenario, plan: Plan | FleetPlan, seed: int):
        self.scenario, self.seed = scenario, seed
        self.count = 0
        self.robot: str | None = None
        self._predicted = np.asarray(plan.energy_j, float)
        self._before = np.zeros_like(self._predicted)

    def answer(self, request: ReplanRequest, robot: str = WET_ID) -> Answer:
        """The new plan for this request of `robot`."""
        reported = np.asarray(request.energy_j, float)
        missing = missing_j(self.scenario, request.energy_j)
        if self.robot not in (None, robot):
            return Answer(None, missing)
        self.count += 1
        ratio = yield_ratio(self._predicted, self._before, reported, missing > 1e-12)
        need = replan_need_j(self.scenario, request.energy_j, ratio)
        home = home_of(self.scenario, robot) if robot in wet_ids(self.scenario) else None
        plan = replan(self.scenario, request, self.seed + self.count, home=home, need_j=need)
        if plan is not None:
            self.robot = robot
            self._predicted, self._before = np.asarray(plan.energy_j, float), reported
        return Answer(plan, need, ratio)

    def answer_json(self, request: dict) -> tuple[dict | None, float]:
        """answer() for a request as JSON ({"position": [x, y], "energy_j": [...], "robot": "wet1"}, the
        robot wet0 when not named): the plan's JSON or None, and the yield it assumed."""
        asked = ReplanRequest(tuple(request["position"]), tuple(request["energy_j"]))
        got = self.answer(asked, request.get("robot", WET_ID))
        return (None if got.plan is None else plan_to_json(got.plan, self.scenario.name)), got.yield_ratio
