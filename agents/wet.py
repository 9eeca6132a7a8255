"""The WET robot's brain: drive to each anchor, turn to each planned beam, dwell, and return."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from agents.drive import DriveLimits, turn_command, velocity_command, wrap_angle
from agents.interface import AgentEvent, Command, Floor, Observation, Report
from agents.orca import OrcaParams, orca_velocity
from agents.paths import FloorPaths, Pursuit
from agents.safety import (
    SafetyConfig,
    brake,
    evasion,
    locate,
    sensed_obstacles,
    static_margin,
    threat,
)
from planner.plan import Plan

Vec = tuple[float, float]


@dataclass(frozen=True)
class Dwell:
    """One beam of one stop: the heading that realises it and how long to hold it. Under closed-loop
    charging, `serves`: the harvesters it is planned to charge (it ends early once they report full and
    is skipped if they already are); `finishes`: those it is their last planned charge for (it is held
    past its seconds while one of them reports short)."""

    beam: int
    heading_rad: float
    seconds: float
    serves: tuple[int, ...] = ()
    finishes: tuple[int, ...] = ()


@dataclass(frozen=True)
class Stop:
    """An anchor and its dwells, in the plan's order; `via`: the corners the leg to it turns at."""

    anchor: Vec
    dwells: tuple[Dwell, ...]
    via: tuple[Vec, ...] = ()


@dataclass(frozen=True)
class WetConfig:
    """How the WET robot follows a plan."""

    arrival_tolerance_m: float = 0.1
    # A dwell starts once the heading is this close to the beam's middle.
    heading_tolerance_rad: float = math.radians(2.0)
    # Within this distance of a goal the robot slows down in proportion, so it does not overshoot.
    approach_m: float = 0.3
    # Symmetric ORCA scenes deadlock without a little noise on the preferred velocity.
    noise_mps: float = 0.01
    # Farther than this from its anchor (pushed, or after an evasion) the robot drives back first.
    # Well beyond the arrival tolerance plus the estimate's noise: at 0.2 m, UWB noise alone cut
    # 7 dwells of one distributed round on paper20 short (true distances 0.12 to 0.19 m).
    return_m: float = 0.4
    # The next corner of a planned leg is skipped once the one after it is in sight with this much
    # more room from the obstacles than the robot's radius (the plan's corners keep 0.3 m more).
    corner_berth_m: float = 0.15
    orca: OrcaParams = field(default_factory=OrcaParams)
    drive: DriveLimits = field(default_factory=DriveLimits)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    control_period_s: float = 0.1
    # Closed-loop charging (WetAgent's `charging`): a dwell is held past its planned seconds by at most
    # as many again plus this, while a harvester it finishes reports short ...
    hold_extra_s: float = 10.0
    # ... after the plan, the robot waits this long for the last dwells' reports before it decides ...
    report_wait_s: float = 1.5
    # ... and asks for at most this many new plans in a round.
    max_replans: int = 3


# A dwell "serves" a harvester it is planned to give at least this share of its requirement.
SERVE_SHARE = 0.1


@dataclass(frozen=True)
class ReplanRequest:
    """What the WET robot asks its round's planner for: a plan from here, for what is still missing."""

    position: Vec
    energy_j: tuple[float, ...]  # each harvester's latest report (0 where none arrived), scenario order


def dwell_roles(contribution: np.ndarray, need_j: np.ndarray | float) -> list[list[tuple[tuple[int, ...], tuple[int, ...]]]]:
    """Per stop and dwelled beam, in plan order, (serves, finishes) from the planned energies
    `contribution[k, m, n]` (harvester k from stop m on beam n) against what each harvester needs from
    the plan (its requirement, or for a new plan what it still misses)."""
    k, m, n = contribution.shape
    need = np.broadcast_to(np.asarray(need_j, float), (k,))
    significant = (contribution >= SERVE_SHARE * need[:, None, None]) & (need[:, None, None] > 0)
    order = [(i, b) for i in range(m) for b in range(n) if contribution[:, i, b].any()]
    last = {h: max((pos for pos, (i, b) in enumerate(order) if significant[h, i, b]), default=-1) for h in range(k)}
    roles: list[list[tuple[tuple[int, ...], tuple[int, ...]]]] = [[] for _ in range(m)]
    for pos, (i, b) in enumerate(order):
        serves = tuple(int(h) for h in np.nonzero(significant[:, i, b])[0])
        roles[i].append((serves, tuple(h for h in serves if last[h] == pos)))
    return roles


def stops_from_plan(plan: Plan, beams_deg: Sequence[Sequence[float]],
                    roles: Sequence[Sequence[tuple[tuple[int, ...], tuple[int, ...]]]] | None = None
                    ) -> tuple[Stop, ...]:
    """The plan's stops with each beam turned into the heading that faces its middle, and each leg's
    corners (the plan's paths, ends dropped); `roles` (dwell_roles) for closed-loop charging."""
    middles = [math.radians((lo + hi) / 2.0) for lo, hi in beams_deg]
    stops = []
    for i, (anchor, dwell) in enumerate(zip(plan.anchors, plan.dwell_s, strict=True)):
        beams = [n for n, s in enumerate(dwell) if s > 0]
        role = list(roles[i]) if roles is not None else [((), ())] * len(beams)
        stops.append(Stop((float(anchor[0]), float(anchor[1])),
                          tuple(Dwell(n, middles[n], float(dwell[n]), *role[j]) for j, n in enumerate(beams)),
                          tuple(plan.paths[i][1:-1]) if plan.paths else ()))
    return tuple(stops)


def home_via(plan: Plan) -> tuple[Vec, ...]:
    """The corners of the plan's last leg, back to the start."""
    return tuple(plan.paths[-1][1:-1]) if plan.paths else ()


def _side(side: Command | None, command: Command) -> Command:
    """The evasion's side after `command`: its signs, a zero keeping the side's sign before."""
    old = side or Command()
    return Command(command.v_mps or old.v_mps, command.omega_rps or old.omega_rps)


class WetAgent:
    """Follows the plan: drive (ORCA) to the next anchor, turn to each beam, dwell, next; then home.

    A robot on course to hit it, driving or at a stop, is evaded (agents/safety.py) until it has passed
    wide; an interrupted dwell drives back, turns to the beam again and dwells for the seconds left."""

    def __init__(self, stops: Sequence[Stop], start: Vec, floor: Floor, config: WetConfig = WetConfig(),
                 responsibility: Mapping[str, float] | None = None, robot_id: str = "wet0", seed: int = 0,
                 paths: FloorPaths | None = None, home_via: Sequence[Vec] = (), charging: str = "open-loop",
                 requirement_j: Sequence[float] = ()):
        self.id = robot_id
        self.pursuit = Pursuit(paths)
        self.home_via = tuple(home_via)
        self._via: list[Vec] = []  # corners of the leg being driven still ahead
        self._via_leg = -1  # the stop index the corners are those of
        self.rng = np.random.default_rng(seed)
        self.stops = tuple(stops)
        self.start = (float(start[0]), float(start[1]))
        self.floor = floor
        self.config = config
        self.responsibility = dict(responsibility or {})
        self._stop = 0  # index of the stop being driven to or served; len(stops) means home
        self._dwell = -1  # dwell being turned to or held; -1 while driving
        self._dwell_ends: float | None = None
        self._remaining: float | None = None  # seconds left of an interrupted dwell
        self._evade_until: float | None = None  # local time an evasion lasts to, unless threatened again
        self._side: Command | None = None  # the signs of the evasion's speed and turn so far, while it lasts
        self._events: list[AgentEvent] = []
        self._done = False
        # Closed-loop charging: each harvester's latest report (energy, reading time).
        self.closed_loop = charging == "closed-loop"
        self.requirement_j = tuple(float(r) for r in requirement_j)
        self.heard: dict[int, Report] = {}
        self.replan_request: ReplanRequest | None = None
        self.replans = 0
        self._planned_ends: float | None = None  # local time the dwell held now was planned to end
        self._plan_done_at: float | None = None  # local time the stops ran out

    def replanned(self, stops: Sequence[Stop], home_via: Sequence[Vec]) -> None:
        """The new plan asked for (ReplanRequest): its stops after the ones done, then home its way.
        No stops (nothing to plan, or the planner failed): home."""
        self.replan_request = None
        self.stops = self.stops + tuple(stops)
        self.home_via = tuple(home_via) if stops else self.home_via
        self._via_leg = -1
        self._plan_done_at = None

    def _hear(self, reports: Sequence[Report]) -> None:
        for r in reports:
            known = self.heard.get(r.harvester)
            if known is None or r.stamp_s >= known.stamp_s:
                self.heard[r.harvester] = r

    def _full(self, harvesters: Sequence[int]) -> bool:
        """Whether every one of these harvesters has reported its requirement."""
        return all(h in self.heard and self.heard[h].energy_j >= self.requirement_j[h] - 1e-12 for h in harvesters)

    def _short(self) -> list[int]:
        return [h for h in range(len(self.requirement_j)) if not self._full([h])]

    @property
    def done(self) -> bool:
        """Back at the start after the last stop."""
        return self._done

    def drain_events(self) -> list[AgentEvent]:
        """Events since the last call, oldest first."""
        events, self._events = self._events, []
        return events

    def step(self, observation: Observation, local_time_s: float) -> Command:
        """One control tick."""
        if self._done:
            return Command()
        self._hear(observation.reports)
        if self.replan_request is not None:
            return Command()  # holding still until the new plan comes
        # Every decision below sees the robots the ring senses where it senses them.
        located, gaps = locate(observation, self.floor, self.config.orca.radius_m, self.config.safety)
        observation = replace(observation, neighbours=located)
        if self._dwell >= 0:
            return self._serve(observation, gaps, local_time_s)
        if self.closed_loop:
            self._skip_full_stops()
            if self._stop >= len(self.stops) and self._ask(observation, local_time_s):
                return Command()
        goal = self.stops[self._stop].anchor if self._stop < len(self.stops) else self.start
        if math.dist(observation.position, goal) <= self.config.arrival_tolerance_m:
            self._via = []
            home = self._stop >= len(self.stops)
            self._events.append(AgentEvent("arrive", None if home else self._stop))
            if home:
                self._done = True
                return Command()
            self._dwell = 0
            return self._serve(observation, gaps, local_time_s)
        return self._move(observation, goal, self._evading(observation, gaps, local_time_s))

    def _skip_full_stops(self) -> None:
        """Closed loop: pass over the stops ahead whose every dwell's harvesters already report full."""
        while self._stop < len(self.stops) and all(d.serves and self._full(d.serves)
                                                   for d in self.stops[self._stop].dwells):
            self._stop += 1

    def _ask(self, observation: Observation, local_time_s: float) -> bool:
        """Closed loop, the stops done: whether to wait (for the last reports, or for a new plan asked
        for now because a harvester reports short) instead of going home."""
        if self.replans >= self.config.max_replans or not self._short():
            return False
        if self._plan_done_at is None:
            self._plan_done_at = local_time_s
        if local_time_s - self._plan_done_at < self.config.report_wait_s:
            return True
        if not self._short():
            return False
        self.replans += 1
        energy = tuple(self.heard[h].energy_j if h in self.heard else 0.0 for h in range(len(self.requirement_j)))
        self.replan_request = ReplanRequest(observation.position, energy)
        return True

    def _corner(self, position: Vec, goal: Vec) -> Vec:
        """The next corner of the planned leg to the goal, or the goal once none is left ahead."""
        if self._via_leg != self._stop:
            self._via_leg = self._stop
            self._via = list(self.stops[self._stop].via if self._stop < len(self.stops) else self.home_via)
        paths = self.pursuit.paths
        while self._via:
            after = self._via[1] if len(self._via) > 1 else goal
            passed = math.dist(position, self._via[0]) < self.pursuit.reached_m
            # Cut a corner only where the way on keeps a good berth from the obstacles.
            if not (passed or (paths is not None and paths.clear(position, after, self.config.corner_berth_m))):
                break
            self._via.pop(0)
        return self._via[0] if self._via else goal

    def _move(self, observation: Observation, goal: Vec, evading: bool) -> Command:
        """Toward the goal along the plan's path and the floor's, ORCA among robots, the safety layer below."""
        c = self.config
        margin = static_margin(observation.position_sigma_m, goal, self.floor, c.orca.radius_m, c.safety)
        corner = self._corner(observation.position, goal)
        target, final = self.pursuit.target(observation.position, corner, margin)
        final = final and corner == goal
        offset = np.subtract(target, observation.position)
        distance = float(np.hypot(*offset))
        speed = c.orca.max_speed_mps * (min(1.0, distance / c.approach_m) if final else 1.0)
        noise = self.rng.normal(0.0, c.noise_mps, 2) * speed / c.orca.max_speed_mps
        preferred = offset / max(distance, 1e-9) * speed + noise
        if evading:
            never_yield = [i for i, share in self.responsibility.items() if share >= 1.0]
            command = evasion(observation, target, self.floor, c.orca.radius_m, margin, c.drive, c.safety,
                              never_yield, self._side)
            self._side = _side(self._side, command)
            return command
        sensed = sensed_obstacles(observation.position, observation.yaw_rad, observation.proximity,
                                  observation.neighbours)
        # More room from robots that never yield (SafetyConfig.oblivious_room_m).
        neighbours = [replace(n, radius_m=n.radius_m + c.safety.oblivious_room_m)
                      if self.responsibility.get(n.id, 0.5) >= 1.0 else n for n in observation.neighbours]
        velocity = orca_velocity(observation.position, observation.velocity, preferred,
                                 neighbours, self.floor, c.orca, self.responsibility,
                                 time_step_s=c.control_period_s, static_margin_m=margin, sensed=sensed)
        return brake(velocity_command(velocity, observation.yaw_rad, c.drive), observation.proximity, c.safety)

    def _evading(self, observation: Observation, gaps: Mapping[str, float], local_time_s: float) -> bool:
        """Whether to evade: a robot is on course to hit this one or crowds it (`gaps`: what the ring
        measures to each robot it sees), or was within the last clear_s."""
        safety = self.config.safety
        # While evading, a robot stays a threat until it would pass evade_clear_m wider: without
        # this, ORCA takes over at the threat's edge and holds the robot there, just clear.
        extra = safety.evade_clear_m if self._evade_until is not None else 0.0
        if threat(observation.position, observation.neighbours, self.config.orca.radius_m + extra,
                  self.responsibility, safety, gaps, safety.crowd_gap_m + extra) is not None:
            self._evade_until = local_time_s + safety.clear_s
        elif self._evade_until is not None and local_time_s >= self._evade_until:
            self._evade_until, self._side = None, None
        return self._evade_until is not None

    def _serve(self, observation: Observation, gaps: Mapping[str, float], local_time_s: float) -> Command:
        """At a stop: evade a robot on course to hit, drive back if away, else turn and dwell."""
        anchor = self.stops[self._stop].anchor
        c = self.config
        evading = self._evading(observation, gaps, local_time_s)
        if evading or math.dist(observation.position, anchor) > c.return_m:
            self._interrupt(local_time_s)
            return self._move(observation, anchor, evading)
        return self._dwell_step(observation, local_time_s)

    def _interrupt(self, local_time_s: float) -> None:
        """End the dwell being held, if one is, keeping the seconds it has left."""
        if self._dwell_ends is None:
            return
        self._remaining = max(self._dwell_ends - local_time_s, 0.0)
        self._dwell_ends = None
        self._events.append(AgentEvent("dwell_end", self._stop, "interrupted"))

    def _dwell_step(self, observation: Observation, local_time_s: float) -> Command:
        """Turn to the current dwell's heading, hold it for its seconds, then the next dwell or stop."""
        dwell = self.stops[self._stop].dwells[self._dwell]
        full = self.closed_loop and bool(dwell.serves) and self._full(dwell.serves)
        error = abs(wrap_angle(dwell.heading_rad - observation.yaw_rad))
        if self._dwell_ends is None and not full:
            if error > self.config.heading_tolerance_rad:
                return turn_command(dwell.heading_rad, observation.yaw_rad, self.config.drive)
            seconds = dwell.seconds if self._remaining is None else self._remaining
            self._remaining = None
            self._dwell_ends = local_time_s + seconds
            self._planned_ends = self._dwell_ends
            self._events.append(AgentEvent("dwell_start", self._stop, f"beam {dwell.beam}"))
        if self._dwell_ends is not None and not full and self._hold(dwell, local_time_s):
            # Hold the heading: a push from another robot must not turn the beam away.
            return turn_command(dwell.heading_rad, observation.yaw_rad, self.config.drive)
        if self._dwell_ends is not None:
            # Closed loop, its harvesters full before its time: ended early, as an interruption.
            early = full and local_time_s < self._dwell_ends
            self._events.append(AgentEvent("dwell_end", self._stop, "interrupted" if early else f"beam {dwell.beam}"))
        self._dwell_ends = None
        self._remaining = None
        self._dwell += 1
        if self._dwell >= len(self.stops[self._stop].dwells):
            self._dwell = -1
            self._stop += 1
            return Command()
        return self._dwell_step(observation, local_time_s)

    def _hold(self, dwell: Dwell, local_time_s: float) -> bool:
        """Whether the dwell goes on: its seconds not yet up, or (closed loop) a harvester it finishes
        still reports short and the hold's cap is not reached."""
        assert self._dwell_ends is not None
        if local_time_s < self._dwell_ends:
            return True
        if not self.closed_loop or self._full(dwell.finishes):
            return False
        planned = self._planned_ends if self._planned_ends is not None else self._dwell_ends
        return local_time_s < planned + dwell.seconds + self.config.hold_extra_s
