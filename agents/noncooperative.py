"""A noncooperative robot: random waypoints over the floor, avoiding with ORCA or ignoring robots."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agents.drive import DriveLimits, velocity_command
from agents.interface import AgentEvent, Command, Floor, Observation
from agents.orca import OrcaParams, orca_velocity
from agents.paths import FloorPaths, Pursuit, static_distance

BEHAVIOURS = ("reciprocal", "oblivious")


@dataclass(frozen=True)
class WanderConfig:
    """How a noncooperative robot wanders."""

    behaviour: str = "reciprocal"
    waypoint_tolerance_m: float = 0.3
    # A waypoint not reached in this long (blocked) is given up for a new one.
    patience_s: float = 60.0
    # Waypoints keep this far from walls and harvesters.
    margin_m: float = 0.4
    # Symmetric ORCA scenes deadlock without a little noise on the preferred velocity.
    noise_mps: float = 0.01
    orca: OrcaParams = field(default_factory=OrcaParams)
    drive: DriveLimits = field(default_factory=DriveLimits)
    control_period_s: float = 0.1


class NoncooperativeAgent:
    """Random waypoints at top speed; `reciprocal` avoids everything, `oblivious` only static obstacles."""

    def __init__(self, robot_id: str, floor: Floor, seed: int, config: WanderConfig = WanderConfig(),
                 paths: FloorPaths | None = None):
        if config.behaviour not in BEHAVIOURS:
            raise ValueError(f"behaviour must be one of {BEHAVIOURS}, got {config.behaviour!r}")
        self.id = robot_id
        self.floor = floor
        self.config = config
        self.rng = np.random.default_rng(seed)
        self._waypoint: np.ndarray | None = None
        self.pursuit = Pursuit(paths)
        self._since = 0.0

    @property
    def done(self) -> bool:
        """A wandering robot never finishes."""
        return False

    def drain_events(self) -> list[AgentEvent]:
        """No events: nobody keeps a record of where these robots mean to go."""
        return []

    def waypoint(self) -> np.ndarray:
        """A random free point on the floor."""
        size = np.asarray(self.floor.size_m, float)
        m = self.config.margin_m
        for _ in range(1000):
            p = self.rng.uniform(m, size - m)
            if static_distance(self.floor, p)[0] > m:
                return p
        return size / 2.0

    def step(self, observation: Observation, local_time_s: float) -> Command:
        """One control tick."""
        c = self.config
        here = np.asarray(observation.position, float)
        if (self._waypoint is None or np.linalg.norm(self._waypoint - here) < c.waypoint_tolerance_m
                or local_time_s - self._since > c.patience_s):
            self._waypoint = self.waypoint()
            self._since = local_time_s
        target, _ = self.pursuit.target(observation.position, self._waypoint)
        offset = np.asarray(target) - here
        preferred = offset / max(float(np.linalg.norm(offset)), 1e-9) * c.orca.max_speed_mps
        preferred = preferred + self.rng.normal(0.0, c.noise_mps, 2)
        velocity = orca_velocity(here, observation.velocity, preferred, observation.neighbours, self.floor,
                                 c.orca, time_step_s=c.control_period_s,
                                 include_robots=c.behaviour == "reciprocal")
        return velocity_command(velocity, observation.yaw_rad, c.drive)
