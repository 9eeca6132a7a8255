"""Who is on the floor: robot ids, start poses and agents, built the same way for both modes."""

from __future__ import annotations

import inspect
from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.interface import Agent, Disc, Floor
from agents.noncooperative import NoncooperativeAgent, WanderConfig
from agents.orca import OrcaParams
from agents.paths import floor_paths
from agents.wet import WetAgent, WetConfig, dwell_roles, home_via, stops_from_plan
from planner.errors import BadInputError
from planner.plan import Plan
from planner.plugins import PluginError, load_reference
from testbed.config.bodies import HARVESTER_RADIUS_M
from testbed.config.scenario import Scenario
from testbed.config.starts import noncooperative_starts

WET_ID = "wet0"
FLEET_SEED_BASE = 1_000_000  # robot seeds of wet1, wet2, ...: far from the noncooperative robots' 1 + n
# Keyword arguments a WET agent gets only under closed-loop charging (so older plug-ins keep working).
CLOSED_LOOP_KWARGS = ("charging", "requirement_j")


def wet_ids(scenario: Scenario) -> list[str]:
    """The WET robots: wet0, or a fleet's wet0, wet1, ... (`[wet_robot] starts`)."""
    return [f"wet{i}" for i in range(len(scenario.wet_robot.homes))]


def is_wet(robot_id: str) -> bool:
    """Whether a robot id names a WET robot (wet0, wet1, ...: a fleet's)."""
    return robot_id.startswith("wet")


def home_of(scenario: Scenario, robot_id: str) -> tuple[float, float]:
    """Where a WET robot starts and ends: its entry of `[wet_robot] starts`, or `start`."""
    return scenario.wet_robot.homes[wet_ids(scenario).index(robot_id)]


def robot_ids(scenario: Scenario) -> list[str]:
    """The WET robots (wet0, ...), then nc0, nc1, ... (docs/formats.md)."""
    return wet_ids(scenario) + [f"nc{i}" for i in range(scenario.noncooperative.count)]


def floor_of(scenario: Scenario) -> Floor:
    """The static map every agent knows: the walls of the area, the harvesters and cylinders as discs,
    and the other obstacles as convex polygons."""
    discs = [Disc((float(x), float(y)), HARVESTER_RADIUS_M) for x, y in scenario.harvesters.positions]
    polygons = []
    for body in scenario.obstacle_bodies():
        if body.kind == "cylinder":
            discs.append(Disc(body.core[0], body.radius_m))
        else:
            polygons.append(body.core)
    return Floor(scenario.area.size_m, tuple(discs), tuple(polygons))


def robot_seed(seed: int, robot_id: str) -> int:
    """A robot's own seed, drawn from the round's seed and its id (the same in every mode)."""
    # wet0 and nc<n> keep the streams they had before fleets; a fleet's other robots draw apart from both.
    index = (0 if robot_id == WET_ID else FLEET_SEED_BASE + int(robot_id[3:])) if is_wet(robot_id) else 1 + int(robot_id[2:])
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def robot_starts(scenario: Scenario, seed: int) -> dict[str, tuple[float, float, float]]:
    """Start poses: each WET robot at its start facing +x, the others seeded at random."""
    homes = scenario.wet_robot.homes
    others = noncooperative_starts(scenario.area.size_m, homes, scenario.harvester_array(),
                                   scenario.noncooperative.count, seed, scenario.obstacle_bodies())
    wet = {robot: (float(x), float(y), 0.0) for robot, (x, y) in zip(wet_ids(scenario), homes, strict=True)}
    return wet | dict(zip(robot_ids(scenario)[len(homes):], others))


def orca_params(scenario: Scenario, robot_id: str) -> OrcaParams:
    """The paper's RVO parameters with each robot's own top speed."""
    top = scenario.wet_robot.max_speed_mps if is_wet(robot_id) else scenario.noncooperative.max_speed_mps
    return OrcaParams(max_speed_mps=top)


def agent_kwargs(scenario: Scenario, plan: Plan, robot_id: str, seed: int,
                 shared: Sequence[int] = ()) -> dict[str, Any]:
    """The keyword arguments a robot's agent class is constructed with: the built-in one's or a plug-in's.
    A WET robot's `plan` is its own (a fleet's: its tour); `shared`, the harvesters a fleet's other
    robots also charge (see wet_stops)."""
    floor = floor_of(scenario)
    period = 1.0 / scenario.testbed.control_hz
    if is_wet(robot_id):
        if robot_id not in wet_ids(scenario):
            raise BadInputError(f"no robot {robot_id!r} in scenario {scenario.name}")
        # Against robots that do not avoid, the WET robot takes the whole avoidance on itself; its
        # fleet's other robots avoid it in turn, so each takes half.
        share = 0.5 if scenario.noncooperative.behaviour == "reciprocal" else 1.0
        responsibility = {i: 0.5 if is_wet(i) else share for i in robot_ids(scenario) if i != robot_id}
        config = WetConfig(arrival_tolerance_m=scenario.testbed.arrival_tolerance_m,
                           orca=orca_params(scenario, robot_id), control_period_s=period)
        closed = scenario.wet_robot.charging == "closed-loop"
        kwargs = {"stops": wet_stops(scenario, plan, shared=shared),
                  "start": tuple(home_of(scenario, robot_id)), "floor": floor, "config": config,
                  "responsibility": responsibility, "robot_id": robot_id,
                  "seed": robot_seed(seed, robot_id), "paths": floor_paths(floor, config.orca.radius_m),
                  "home_via": home_via(plan)}
        if closed:
            kwargs |= {"charging": "closed-loop",
                       "requirement_j": (scenario.harvesters.requirement_j,) * len(scenario.harvesters.positions)}
        return kwargs
    if robot_id not in robot_ids(scenario):
        raise BadInputError(f"no robot {robot_id!r} in scenario {scenario.name}")
    wander = WanderConfig(behaviour=scenario.noncooperative.behaviour, orca=orca_params(scenario, robot_id),
                          control_period_s=period)
    return {"robot_id": robot_id, "floor": floor, "seed": robot_seed(seed, robot_id), "config": wander,
            "paths": floor_paths(floor, wander.orca.radius_m)}


def agent_reference(scenario: Scenario, robot_id: str) -> str | None:
    """The plug-in class a robot runs (`[wet_robot] agent` or `[noncooperative] agent`), None for the built-in."""
    table = scenario.wet_robot if is_wet(robot_id) else scenario.noncooperative
    return getattr(table, "agent", None)


def agent_class(scenario: Scenario, robot_id: str) -> type:
    """The class of a robot's agent: the built-in one, or the plug-in the scenario names."""
    ref = agent_reference(scenario, robot_id)
    if ref is None:
        return WetAgent if is_wet(robot_id) else NoncooperativeAgent
    cls = load_reference(ref, base_dir=scenario.base_dir())
    if not isinstance(cls, type):
        raise PluginError(f"agent plug-in {ref!r} is not a class")
    required = set(agent_kwargs_names(robot_id))
    if is_wet(robot_id) and scenario.wet_robot.charging != "closed-loop":
        required -= set(CLOSED_LOOP_KWARGS)
    try:
        inspect.signature(cls).bind(**dict.fromkeys(required))
    except TypeError as err:
        raise PluginError(f"agent plug-in {ref!r} must accept the keyword arguments "
                          f"{', '.join(sorted(required))}: {err}") from None
    for method in ("step", "drain_events"):
        if not callable(getattr(cls, method, None)):
            raise PluginError(f"agent plug-in {ref!r} has no method {method}()")
    return cls


def agent_kwargs_names(robot_id: str) -> tuple[str, ...]:
    """The names of the keyword arguments an agent class of this robot's role gets: the built-in's."""
    return tuple(inspect.signature(WetAgent if is_wet(robot_id) else NoncooperativeAgent).parameters)


def check_agent_classes(scenario: Scenario) -> None:
    """Resolve every agent plug-in the scenario names, so a bad one fails before anything starts."""
    for robot_id in [WET_ID] + [i for i in robot_ids(scenario) if not is_wet(i)][:1]:
        agent_class(scenario, robot_id)


def wet_stops(scenario: Scenario, plan: Plan, need_j: np.ndarray | None = None, shared: Sequence[int] = ()) -> tuple:
    """The WET agent's stops for a plan; under closed-loop charging with each dwell's harvesters (the
    planner's energy model: whom each dwell is planned to charge, and for whom it is the last), against
    what each harvester needs from the plan (`need_j`; default its requirement). A harvester in
    `shared` (a fleet's other robots charge it too) is never one a dwell finishes: the robot does not
    hold for energy another robot is to bring."""
    beams = scenario.transmitter.codebook.sectors_deg
    if scenario.wet_robot.charging != "closed-loop" or not len(plan.anchors):
        return stops_from_plan(plan, beams)
    table = scenario.planning_energy().power_table(scenario.harvester_array(), plan.anchors) * plan.dwell_s[None]
    need = scenario.harvesters.requirement_j if need_j is None else need_j
    roles = dwell_roles(table, need)
    if shared:
        others = set(shared)
        roles = [[(serves, tuple(k for k in finishes if k not in others)) for serves, finishes in stop] for stop in roles]
    return stops_from_plan(plan, beams, roles)


def missing_j(scenario: Scenario, energy_j: Sequence[float]) -> np.ndarray:
    """What each harvester still misses given the energies reported (0 where it is full), scenario order."""
    need = np.full(len(scenario.harvesters.positions), scenario.harvesters.requirement_j)
    return np.maximum(need - np.asarray(energy_j, float), 0.0)


def replan_need_j(scenario: Scenario, energy_j: Sequence[float], yield_ratio: float) -> np.ndarray:
    """What a re-plan is made for: each harvester's missing energy over the yield the harvesters have
    shown (testbed.runners.replanner.yield_ratio), scenario order."""
    return missing_j(scenario, energy_j) / yield_ratio


def make_agent(scenario: Scenario, plan: Plan, robot_id: str, seed: int, shared: Sequence[int] = ()) -> Agent:
    """The agent object for one robot: the same object in centralized and distributed mode."""
    return agent_class(scenario, robot_id)(**agent_kwargs(scenario, plan, robot_id, seed, shared))


def shared_harvesters(tours: Sequence[Plan], robot: int) -> tuple[int, ...]:
    """The harvesters a fleet's other robots' tours plan to charge (more than a millionth of a joule)."""
    others = [t.energy_j for i, t in enumerate(tours) if i != robot and len(t.anchors)]
    if not others:
        return ()
    return tuple(int(k) for k in np.nonzero(np.sum(others, axis=0) > 1e-6)[0])
