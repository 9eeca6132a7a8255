"""A fleet's plan, `wetbed.plan/2`: one tour per WET robot, as typed data and as JSON. Light to import
(robot processes read plans): the search that makes one is planner.fleet."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from planner.errors import BadInputError
from planner.plan import Plan, plan_from_json, plan_to_json

FLEET_FORMAT = "wetbed.plan/2"


def robot_id(index: int) -> str:
    """A fleet's robot id: wet0, wet1, ..."""
    return f"wet{index}"


@dataclass(frozen=True)
class FleetPlan:
    """One tour per WET robot (robot i's is tours[i], a Plan from its start) and the fleet's energy."""

    scheme: str
    tours: tuple[Plan, ...]
    energy_j: np.ndarray  # (K,) every tour's dwells summed
    velocity_mps: float
    solve_s: float = 0.0
    scenario: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def robots(self) -> tuple[str, ...]:
        """The robots' ids, tour order."""
        return tuple(robot_id(i) for i in range(len(self.tours)))

    @property
    def makespan_s(self) -> float:
        """Planned time until the last robot is home."""
        return max(t.total_s for t in self.tours)

    @property
    def robots_total_s(self) -> float:
        """Every robot's planned mission summed: what moving costs energy for."""
        return sum(t.total_s for t in self.tours)

    @property
    def motion_s(self) -> float:
        """Planned time in motion, all robots."""
        return sum(t.motion_s for t in self.tours)


def fleet_to_json(plan: FleetPlan, scenario: str | None = None) -> dict:
    """The fleet plan in the `wetbed.plan/2` format (docs/formats.md)."""
    tours = []
    for robot, tour in zip(plan.robots, plan.tours, strict=True):
        one = plan_to_json(tour)
        predicted = {key: one["predicted"][key] for key in ("motion_s", "charging_s", "total_s", "legs_s")}
        tours.append({"robot": robot, "start": one["start"], "stops": one["stops"],
                      **({"paths": one["paths"]} if "paths" in one else {}), "predicted": predicted})
    return {
        "format": FLEET_FORMAT,
        "scenario": plan.scenario if scenario is None else scenario,
        "scheme": plan.scheme,
        "velocity_mps": float(plan.velocity_mps),
        "tours": tours,
        "predicted": {"makespan_s": plan.makespan_s, "energy_j": [float(x) for x in plan.energy_j]},
    }


def fleet_from_json(data: Mapping, *, beams: int, harvesters: int | None = None) -> FleetPlan:
    """A `wetbed.plan/2` document as the typed plan, predictions read as they are. plan/2 gives energy
    for the fleet only: each tour's own `energy_j` is zero. A malformed document raises BadInputError."""
    if data.get("format") != FLEET_FORMAT:
        raise BadInputError(f"plan format is {data.get('format')!r}, expected {FLEET_FORMAT!r}")
    try:
        energy = np.asarray(data["predicted"]["energy_j"], float)
        tours = []
        for i, tour in enumerate(data["tours"]):
            if tour["robot"] != robot_id(i):
                raise BadInputError(f"plan tours[{i}].robot is {tour['robot']!r}, expected {robot_id(i)!r}")
            one = {"format": "wetbed.plan/1", "scenario": data.get("scenario", ""), "scheme": data["scheme"],
                   "start": tour["start"], "velocity_mps": data["velocity_mps"], "stops": tour["stops"],
                   "predicted": {**tour["predicted"], "energy_j": [0.0] * len(energy)},
                   **({"paths": tour["paths"]} if "paths" in tour else {})}
            tours.append(plan_from_json(one, beams=beams, harvesters=harvesters))
        if not tours:
            raise BadInputError("plan tours is empty: a fleet plan has one tour per robot")
        return FleetPlan(str(data["scheme"]), tuple(tours), energy, float(data["velocity_mps"]),
                         scenario=str(data.get("scenario", "")))
    except (KeyError, TypeError, ValueError) as err:
        if isinstance(err, BadInputError):
            raise
        raise BadInputError(f"not a {FLEET_FORMAT} plan: {type(err).__name__}: {err}") from None
