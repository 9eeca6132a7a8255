"""The round's planner service: a new plan for what the harvesters still miss, from where the WET robot
stands to home, when closed-loop charging asks for one (agents.wet.ReplanRequest).

A function call in the centralized loop; in a distributed round the orchestrator answers the robot's
Zenoh query with it (the robot's process never imports the planner's search).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from agents.wet import ReplanRequest
from planner.plan import Plan, make_plan, plan_to_json
from planner.schemes import plan_scheme
from testbed.config.roster import WET_ID, home_of, missing_j, wet_ids
from testbed.config.scenario import Scenario


def replan(scenario: Scenario, request: ReplanRequest, seed: int,
           home: tuple[float, float] | None = None) -> Plan | None:
    """A joint plan (a `wetbed.plan/1` with `end`) from the robot's position to home (its start: `home`,
    wet0's by default) for each harvester's missing energy (requirement less its latest report); None
    when none is missing."""
    base = scenario.problem()
    missing = missing_j(scenario, request.energy_j)
    short = np.nonzero(missing > 1e-12)[0]
    if not len(short):
        return None
    start = np.asarray(request.position, float)
    # The workers of a sweep or of the CLI plan rounds; a re-plan is small and runs where it is asked.
    budget = dataclasses.replace(base.budget, workers=1)
    end = base.home if home is None else np.asarray(home, float)
    whole = dataclasses.replace(base, start=start, end=end, budget=budget, seed=seed)
    part = dataclasses.replace(whole, harvesters=base.harvesters[short], requirement_j=missing[short])
    plan = plan_scheme("joint", part, seed=seed)
    # The same stops and dwell as a plan of the whole floor: energies for every harvester, scenario order.
    return make_plan(whole, "joint", plan.anchors, plan.dwell_s, solve_s=plan.solve_s)


def replan_json(scenario: Scenario, request: dict, seed: int) -> dict | None:
    """replan() for a request as JSON ({"position": [x, y], "energy_j": [...], "robot": "wet1"}, the robot
    wet0 when not named; it goes home to its own start): the plan's JSON, or None."""
    robot = request.get("robot", WET_ID)
    home = home_of(scenario, robot) if robot in wet_ids(scenario) else None
    plan = replan(scenario, ReplanRequest(tuple(request["position"]), tuple(request["energy_j"])), seed, home=home)
    return None if plan is None else plan_to_json(plan, scenario.name)
