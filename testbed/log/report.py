"""A round's record and the wetbed.report/1 JSON built from it, whichever mode or log it came from."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from itertools import pairwise

import numpy as np

REPORT_FORMAT = "wetbed.report/1"
FIRST_WET = "wet0"
ROUND_EVENTS = ("start", "arrive", "dwell_start", "dwell_end", "end", "fault")


@dataclass(frozen=True)
class Event:
    """One /round event at a simulated time."""

    t_s: float
    kind: str
    stop: int | None = None
    detail: str = ""
    robot: str | None = None  # a fleet's WET robot; None for one WET robot and the round's own steps

    def of(self, robot: str) -> bool:
        """Whether this is a step of `robot` (one WET robot's steps name none: they are wet0's)."""
        return (self.robot or FIRST_WET) == robot


@dataclass(frozen=True)
class RoundRecord:
    """What one round measured: the plan it ran, its events and the physics' totals."""

    round: int
    plan: Mapping
    events: tuple[Event, ...]
    energy_j: np.ndarray
    requirement_j: np.ndarray
    collisions: Mapping[str, int]
    min_clearance_m: float
    sim_s: float
    wall_s: float
    completed: bool
    fault: str | None = None
    processes: tuple[tuple[str, int], ...] = ()
    log: str | None = None
    uwb_rmse_m: Mapping[str, float] | None = field(default=None)
    replans: int | None = None  # under closed-loop charging: the new plans the round made

    @property
    def mission_s(self) -> float:
        """Simulated seconds from the round's start to arrival back at the start (a fleet's last robot's)."""
        return mission_times(self)[0]

    @property
    def motion_s(self) -> float:
        """Mission time not spent dwelling (turning included; a fleet's summed over its robots)."""
        return mission_times(self)[1]

    @property
    def charging_s(self) -> float:
        """Time spent dwelling (a fleet's summed over its robots)."""
        return mission_times(self)[2]

    @property
    def robots_mission_s(self) -> float:
        """Every WET robot's own mission summed (one robot's: its mission): what moving costs energy for."""
        return sum(robot_times(self, robot)[0] for robot in self.robots)

    @property
    def robots(self) -> list[str]:
        """The WET robots of the round's plan: wet0, or a fleet's."""
        return [robot for robot, _ in tours(self.plan)]

    @property
    def satisfied(self) -> tuple[bool, ...]:
        """Per harvester, in scenario order: whether it received its requirement."""
        # Within a part in a million of the requirement counts: the plan's own LP tolerance.
        return tuple(bool(e >= r * (1 - 1e-6)) for e, r in zip(np.asarray(self.energy_j, float),
                                                                 self.requirement_j, strict=True))

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall second."""
        return self.sim_s / self.wall_s if self.wall_s > 0 else 0.0

    @property
    def legs(self) -> list[dict]:
        """Each leg driven, planned against measured (the report's `legs`)."""
        return legs(self)

    def to_json(self) -> dict:
        """This round as an entry of a wetbed.report/1 document's `rounds`."""
        return round_report(self)


def tours(plan: Mapping) -> list[tuple[str, Mapping]]:
    """Each WET robot's tour of a plan document (start, stops, predicted legs_s, optional paths):
    wet0's plan/1 itself, or every tour of a plan/2."""
    if "tours" in plan:
        return [(str(t["robot"]), t) for t in plan["tours"]]
    return [(FIRST_WET, plan)]


def planned_mission_s(plan: Mapping) -> float:
    """The mission a plan document predicts: plan/1's total, a fleet's makespan."""
    return float(plan["predicted"]["makespan_s" if "tours" in plan else "total_s"])


def mission_times(record: RoundRecord) -> tuple[float, float, float]:
    """(mission, motion, charging) seconds: the mission ends when the (last) WET robot is back at its
    start; a fleet's motion and charging are its robots' summed."""
    times = [robot_times(record, robot) for robot in record.robots]
    return max(t[0] for t in times), sum(t[1] for t in times), sum(t[2] for t in times)


def robot_times(record: RoundRecord, robot: str) -> tuple[float, float, float]:
    """(mission, motion, charging) seconds of one WET robot: its mission ends on its arrival back home."""
    charging = 0.0
    started: float | None = None
    for e in record.events:
        if not e.of(robot):
            continue
        if e.kind == "dwell_start":
            started = e.t_s
        elif e.kind == "dwell_end" and started is not None:
            charging += e.t_s - started
            started = None
    home = [e.t_s for e in record.events if e.kind == "arrive" and e.stop is None and e.of(robot)]
    mission = home[0] if home else record.sim_s
    return mission, max(mission - charging, 0.0), charging


def leg_spans(record: RoundRecord, robot: str = FIRST_WET) -> list[tuple[float, float]]:
    """(start, end) simulated time of each leg of the plan one WET robot drove: from the end of a
    stop's last dwell (or the round's start) to the next stop's first dwell (or arrival back at the
    start). Under closed-loop charging the legs end at a stop passed over, and the way home after a
    re-plan (its stops numbered on from the plan's) is no leg of the plan."""
    stops = len(dict(tours(record.plan))[robot]["stops"])
    mine = [e for e in record.events if e.of(robot)]
    replanned = any(e.stop is not None and e.stop >= stops for e in mine)
    leaving = {-1: 0.0}
    reaching: dict[int, float] = {}
    for e in mine:
        if e.kind == "dwell_start" and e.stop is not None and e.stop < stops and e.stop not in reaching:
            reaching[e.stop] = e.t_s
        elif e.kind == "dwell_end" and e.stop is not None:
            leaving[e.stop] = e.t_s
        elif e.kind == "arrive" and e.stop is None and not replanned:
            reaching[stops] = e.t_s
    spans = []
    for i in range(stops + 1):
        if i - 1 not in leaving or i not in reaching:
            break
        spans.append((leaving[i - 1], reaching[i]))
    return spans


def leg_points(plan: Mapping) -> list[tuple[list[float], list[float]]]:
    """(from, to) of every leg of a plan (or of a fleet's tour): start, the stops in order, start again."""
    start = list(plan["start"])
    points = [start] + [list(s["anchor"]) for s in plan["stops"]] + [start]
    return list(pairwise(points))


def legs(record: RoundRecord, robot: str | None = None) -> list[dict]:
    """Each leg driven, planned against measured: one WET robot's, or (robot None) every robot's, each
    leg of a fleet naming its robot."""
    fleet = "tours" in record.plan
    out = []
    for who, tour in tours(record.plan):
        if robot is not None and who != robot:
            continue
        planned = tour["predicted"]["legs_s"]
        ends = leg_points(tour)
        out += [{"from": ends[i][0], "to": ends[i][1], "planned_s": float(planned[i]), "measured_s": max(b - a, 0.0)}
                | ({"robot": who} if fleet else {}) for i, (a, b) in enumerate(leg_spans(record, who))]
    return out


def round_report(record: RoundRecord) -> dict:
    """One entry of the report's `rounds` (docs/formats.md)."""
    mission, motion, charging = mission_times(record)
    energy = np.asarray(record.energy_j, float)
    entry = {
        "round": record.round,
        "plan": dict(record.plan),
        "completed": record.completed,
        "fault": record.fault,
        "mission_s": mission,
        "motion_s": motion,
        "charging_s": charging,
        "legs": legs(record),
        "energy_j": [float(e) for e in energy],
        "satisfied": list(record.satisfied),
        "collisions": {"wet_robot": int(record.collisions["wet_robot"]), "total": int(record.collisions["total"])},
        "min_clearance_m": float(record.min_clearance_m),
        "processes": [{"name": n, "pid": int(p)} for n, p in record.processes],
        "sim_s": record.sim_s,
        "wall_s": record.wall_s,
        "realtime_factor": record.realtime_factor,
        "log": record.log,
    }
    if record.uwb_rmse_m is not None:
        entry["uwb_rmse_m"] = dict(record.uwb_rmse_m)
    if record.replans is not None:
        entry["replans"] = record.replans
    if "tours" in record.plan:
        entry["robots"] = [{"id": robot, "mission_s": robot_times(record, robot)[0], "legs": legs(record, robot)}
                           for robot in record.robots]
    return entry


def report(scenario: str, mode: str, seed: int, rounds: Sequence[RoundRecord]) -> dict:
    """The wetbed.report/1 document."""
    return {"format": REPORT_FORMAT, "scenario": scenario, "mode": mode, "seed": seed,
            "rounds": [round_report(r) for r in rounds]}


def leg_table(entry: Mapping) -> str:
    """Planned against measured, per leg and in total, as a short text table."""
    lines = [f"  {'leg':>3}  {'from':>12}  {'to':>12}  {'planned s':>9}  {'measured s':>10}  {'ratio':>5}"]
    counts: dict[str | None, int] = {}
    for leg in entry["legs"]:
        ratio = leg["measured_s"] / leg["planned_s"] if leg["planned_s"] > 0 else float("nan")
        counts[leg.get("robot")] = i = counts.get(leg.get("robot"), 0) + 1
        name = f"{leg['robot']}:{i}" if "robot" in leg else f"{i}"
        lines.append(f"  {name:>3}  ({leg['from'][0]:4.1f}, {leg['from'][1]:4.1f})  "
                     f"({leg['to'][0]:4.1f}, {leg['to'][1]:4.1f})  {leg['planned_s']:9.2f}  "
                     f"{leg['measured_s']:10.2f}  {ratio:5.2f}")
    plan = entry["plan"]
    predicted = plan["predicted"]
    if "tours" in plan:  # a fleet: motion and charging summed over its tours, the mission its makespan
        predicted = {"motion_s": sum(t["predicted"]["motion_s"] for t in plan["tours"]),
                     "charging_s": sum(t["predicted"]["charging_s"] for t in plan["tours"]),
                     "total_s": predicted["makespan_s"]}
    rows = [("motion", predicted["motion_s"], entry["motion_s"]),
            ("charging", predicted["charging_s"], entry["charging_s"]),
            ("mission", predicted["total_s"], entry["mission_s"])]
    for name, plan_s, real_s in rows:
        ratio = real_s / plan_s if plan_s > 0 else float("nan")
        lines.append(f"  {name:>33}  {plan_s:9.2f}  {real_s:10.2f}  {ratio:5.2f}")
    return "\n".join(lines)


def record_to_json(record: RoundRecord) -> dict:
    """A round record as plain JSON, to pass between processes."""
    return {"round": record.round, "plan": dict(record.plan),
            "events": [[e.t_s, e.kind, e.stop, e.detail, e.robot] for e in record.events],
            "energy_j": [float(v) for v in record.energy_j],
            "requirement_j": [float(v) for v in record.requirement_j],
            "collisions": dict(record.collisions), "min_clearance_m": record.min_clearance_m,
            "sim_s": record.sim_s, "wall_s": record.wall_s, "completed": record.completed,
            "fault": record.fault, "processes": [list(p) for p in record.processes], "log": record.log,
            "uwb_rmse_m": None if record.uwb_rmse_m is None else dict(record.uwb_rmse_m),
            "replans": record.replans}


def record_from_json(data: Mapping) -> RoundRecord:
    """The inverse of record_to_json."""
    return RoundRecord(
        round=int(data["round"]), plan=data["plan"],
        events=tuple(Event(float(e[0]), e[1], None if e[2] is None else int(e[2]), e[3], e[4] if len(e) > 4 else None)
                     for e in data["events"]),
        energy_j=np.asarray(data["energy_j"], float), requirement_j=np.asarray(data["requirement_j"], float),
        collisions={k: int(v) for k, v in data["collisions"].items()},
        min_clearance_m=float(data["min_clearance_m"]), sim_s=float(data["sim_s"]),
        wall_s=float(data["wall_s"]), completed=bool(data["completed"]), fault=data["fault"],
        processes=tuple((str(n), int(p)) for n, p in data["processes"]), log=data["log"],
        uwb_rmse_m=data["uwb_rmse_m"], replans=data.get("replans"))
