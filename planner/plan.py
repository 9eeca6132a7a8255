"""A charging policy: stops in visiting order, dwell per beam, and what the models predict of it."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from planner.errors import BadInputError
from planner.kinematic import leg_times_s
from planner.models import MotionModel, harvested_energy_j, motion_times
from planner.problem import Problem

PLAN_FORMAT = "wetbed.plan/1"

# Dwell below this is solver noise, not a beam worth turning to.
MIN_DWELL_S = 1e-6


@dataclass(frozen=True)
class Plan:
    """Anchors in visiting order (start excluded), dwell seconds per (stop, beam), predictions."""

    scheme: str
    start: np.ndarray  # (2,)
    anchors: np.ndarray  # (S, 2)
    dwell_s: np.ndarray  # (S, N)
    legs_s: np.ndarray  # (S + 1,)
    energy_j: np.ndarray  # (K,)
    velocity_mps: float
    candidates: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    solve_s: float = 0.0
    extra: dict = field(default_factory=dict)
    scenario: str = ""  # the problem's name: what plan_to_json writes as "scenario" unless told
    # One polyline per leg (start first, each leg's end last) around the floor's obstacles; () for straight legs.
    paths: tuple[tuple[tuple[float, float], ...], ...] = ()
    end: np.ndarray | None = None  # (2,): where the route ends; None: back at the start

    @property
    def home(self) -> np.ndarray:
        """Where the route ends: `end`, or the start."""
        return np.asarray(self.start if self.end is None else self.end, float)

    @property
    def motion_s(self) -> float:
        """Planned time in motion."""
        return float(np.sum(self.legs_s))

    @property
    def charging_s(self) -> float:
        """Planned time dwelling."""
        return float(np.sum(self.dwell_s))

    @property
    def total_s(self) -> float:
        """Planned mission time."""
        return self.motion_s + self.charging_s


def route_paths(motion: MotionModel, start: np.ndarray, anchors: np.ndarray, end: np.ndarray | None = None) -> tuple:
    """Each leg's shortest path around the obstacles of `motion.floor`; () without obstacles."""
    if motion.floor is None or not motion.floor.obstacles:
        return ()
    stops = np.vstack([start, np.asarray(anchors, float).reshape(-1, 2), start if end is None else end])
    return tuple(tuple(motion.floor.path(a, b)) for a, b in zip(stops[:-1], stops[1:], strict=True))


def route_legs_s(motion: MotionModel, start: np.ndarray, anchors: np.ndarray,
                 headings: Sequence[Sequence[float]] | None = None, end: np.ndarray | None = None) -> np.ndarray:
    """Planned time of each leg of start -> anchors... -> end (default the start); with a kinematic model
    and the beam headings served at each stop (`headings[j]` for anchor j, radians in serving order), exact turns."""
    stops = np.vstack([start, np.asarray(anchors, float).reshape(-1, 2), start if end is None else end])
    if motion.kinematics is None or headings is None:
        times = motion_times(motion, stops[:-1], stops[1:])
        return np.diag(times).copy()
    legs = route_paths(motion, start, anchors, end) or tuple(zip(stops[:-1], stops[1:], strict=True))
    # The robot starts facing +x; on the way home nothing is left to turn to.
    return leg_times_s(motion.kinematics, motion.velocity_mps * 1.0 / motion.scale,
                       [np.asarray(leg) for leg in legs], [[0.0], *headings, []])


def make_plan(
    problem: Problem,
    scheme: str,
    anchors: np.ndarray,
    dwell_s: np.ndarray,
    *,
    motion: MotionModel | None = None,
    candidates: np.ndarray | None = None,
    solve_s: float = 0.0,
    extra: dict | None = None,
) -> Plan:
    """Assemble a plan, dropping stops with no dwell and recomputing legs and energy."""
    anchors = np.asarray(anchors, float).reshape(-1, 2)
    dwell = np.asarray(dwell_s, float).reshape(len(anchors), problem.energy.codebook.size)
    dwell = np.where(dwell > MIN_DWELL_S, dwell, 0.0)
    keep = dwell.sum(axis=1) > 0
    anchors, dwell = anchors[keep], dwell[keep]
    motion = motion or problem.motion
    middles = np.radians(problem.energy.codebook.middles_deg())
    headings = [[float(middles[n]) for n in range(len(d)) if d[n] > 0] for d in dwell]
    return Plan(
        scheme=scheme,
        start=np.asarray(problem.start, float),
        anchors=anchors,
        dwell_s=dwell,
        legs_s=route_legs_s(motion, problem.start, anchors, headings, problem.end),
        energy_j=harvested_energy_j(problem.planning_energy, problem.harvesters, anchors, dwell),
        velocity_mps=motion.velocity_mps,
        candidates=np.zeros((0, 2)) if candidates is None else np.asarray(candidates, float),
        solve_s=solve_s,
        extra=dict(extra or {}),
        scenario=problem.name,
        paths=route_paths(motion, problem.start, anchors, problem.end),
        end=None if problem.end is None else np.asarray(problem.end, float),
    )


def plan_to_json(plan: Plan, scenario: str | None = None) -> dict:
    """The plan in the `wetbed.plan/1` format (docs/formats.md); `scenario` defaults to the plan's own."""
    stops = []
    for anchor, dwell in zip(plan.anchors, plan.dwell_s):
        beams = [{"beam": int(n), "seconds": float(s)} for n, s in enumerate(dwell) if s > 0]
        stops.append({"anchor": [float(anchor[0]), float(anchor[1])], "dwell": beams})
    return {
        "format": PLAN_FORMAT,
        "scenario": plan.scenario if scenario is None else scenario,
        "scheme": plan.scheme,
        "start": [float(plan.start[0]), float(plan.start[1])],
        "velocity_mps": float(plan.velocity_mps),
        "stops": stops,
        "predicted": {
            "motion_s": plan.motion_s,
            "charging_s": plan.charging_s,
            "total_s": plan.total_s,
            "legs_s": [float(x) for x in plan.legs_s],
            "energy_j": [float(x) for x in plan.energy_j],
        },
        **({"paths": [[[float(x), float(y)] for x, y in leg] for leg in plan.paths]} if plan.paths else {}),
        **({"end": [float(plan.end[0]), float(plan.end[1])]} if plan.end is not None else {}),
    }


def plan_from_json(data: Mapping, *, beams: int, harvesters: int | None = None) -> Plan:
    """A `wetbed.plan/1` document as the typed plan, as it is (predictions read, not recomputed).

    `beams` is the codebook's size; a malformed document raises a BadInputError naming the field."""
    try:
        return _plan_from_json(data, beams, harvesters)
    except (KeyError, TypeError, ValueError, IndexError) as err:
        if isinstance(err, BadInputError):
            raise
        raise BadInputError(f"not a {PLAN_FORMAT} plan: {type(err).__name__}: {err}") from None


def _plan_from_json(data: Mapping, beams: int, harvesters: int | None) -> Plan:
    if data.get("format") != PLAN_FORMAT:
        raise BadInputError(f"plan format is {data.get('format')!r}, expected {PLAN_FORMAT!r}")
    stops = data["stops"]
    anchors = np.array([s["anchor"] for s in stops], float).reshape(-1, 2)
    dwell = np.zeros((len(stops), beams))
    for i, stop in enumerate(stops):
        for d in stop["dwell"]:
            if not 0 <= int(d["beam"]) < beams:
                raise BadInputError(f"plan stop {i + 1}: beam {d['beam']} is not one of the {beams} beams")
            dwell[i, int(d["beam"])] += float(d["seconds"])
    predicted = data["predicted"]
    legs = np.asarray(predicted["legs_s"], float)
    energy = np.asarray(predicted["energy_j"], float)
    if len(legs) != len(stops) + 1:
        raise BadInputError(f"plan predicted.legs_s has {len(legs)} legs for {len(stops)} stops")
    if harvesters is not None and len(energy) != harvesters:
        raise BadInputError(f"plan predicted.energy_j has {len(energy)} entries for {harvesters} harvesters")
    paths = tuple(tuple((float(x), float(y)) for x, y in leg) for leg in data.get("paths", ()))
    if paths and len(paths) != len(legs):
        raise BadInputError(f"plan paths has {len(paths)} legs for {len(stops)} stops")
    if any(len(leg) < 2 for leg in paths):
        raise BadInputError("plan paths: every leg needs at least its two ends")
    return Plan(scheme=str(data["scheme"]), start=np.asarray(data["start"], float), anchors=anchors,
                dwell_s=dwell, legs_s=legs, energy_j=energy, velocity_mps=float(data["velocity_mps"]),
                scenario=str(data.get("scenario", "")), paths=paths,
                end=np.asarray(data["end"], float).reshape(2) if "end" in data else None)
