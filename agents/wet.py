"""The WET robot's brain: drive to each anchor, turn to each planned beam, dwell, and return."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from agents.drive import DriveLimits, turn_command, velocity_command, wrap_angle
from agents.interface import AgentEvent, Command, Floor, Observation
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
    """One beam of one stop: the heading that realises it and how long to hold it."""

    beam: int
    heading_rad: float
    seconds: float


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


def stops_from_plan(plan: Plan, beams_deg: Sequence[Sequence[float]]) -> tuple[Stop, ...]:
    """The plan's stops with each beam turned into the heading that faces its middle, and each leg's
    corners (the plan's paths, ends dropped)."""
    middles = [math.radians((lo + hi) / 2.0) for lo, hi in beams_deg]
    return tuple(
        Stop((float(anchor[0]), float(anchor[1])),
             tuple(Dwell(n, middles[n], float(s)) for n, s in enumerate(dwell) if s > 0),
             tuple(plan.paths[i][1:-1]) if plan.paths else ())
        for i, (anchor, dwell) in enumerate(zip(plan.anchors, plan.dwell_s, strict=True)))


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
                 paths: FloorPaths | None = None, home_via: Sequence[Vec] = ()):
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
        # Every decision below sees the robots the ring senses where it senses them.
        located, gaps = locate(observation, self.floor, self.config.orca.radius_m, self.config.safety)
        observation = replace(observation, neighbours=located)
        if self._dwell >= 0:
            return self._serve(observation, gaps, local_time_s)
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
        error = abs(wrap_angle(dwell.heading_rad - observation.yaw_rad))
        if self._dwell_ends is None:
            if error > self.config.heading_tolerance_rad:
                return turn_command(dwell.heading_rad, observation.yaw_rad, self.config.drive)
            seconds = dwell.seconds if self._remaining is None else self._remaining
            self._remaining = None
            self._dwell_ends = local_time_s + seconds
            self._events.append(AgentEvent("dwell_start", self._stop, f"beam {dwell.beam}"))
        if local_time_s < self._dwell_ends:
            # Hold the heading: a push from another robot must not turn the beam away.
            return turn_command(dwell.heading_rad, observation.yaw_rad, self.config.drive)
        self._events.append(AgentEvent("dwell_end", self._stop, f"beam {dwell.beam}"))
        self._dwell_ends = None
        self._dwell += 1
        if self._dwell >= len(self.stops[self._stop].dwells):
            self._dwell = -1
            self._stop += 1
            return Command()
        return self._dwell_step(observation, local_time_s)
