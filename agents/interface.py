"""What an agent sees and what it commands: the interface both runners drive."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

Vec = tuple[float, float]


@dataclass(frozen=True)
class Neighbour:
    """Another robot as this robot perceives it (true state centralized, estimate distributed)."""

    id: str
    position: Vec
    velocity: Vec
    radius_m: float


@dataclass(frozen=True)
class Report:
    """A harvester's report of its stored energy, as it arrives: quantised, stamped when read."""

    harvester: int  # index, scenario order
    energy_j: float
    stamp_s: float  # simulated time of the reading


@dataclass(frozen=True)
class Observation:
    """One control tick's view of the world from one robot.

    `proximity` is what the robot's short-range ring of range sensors sees: the nearest point of each
    body (robot, harvester, wall) within its range, in the robot's own frame (x ahead, y left), exact in
    centralized mode and noisy in distributed mode; empty for robots that carry no such ring.
    `position_sigma_m` is the largest standard deviation of the robot's own position estimate (0 with
    perfect state). `reports` are the harvesters' energy reports heard since the last tick."""

    position: Vec
    yaw_rad: float
    velocity: Vec
    neighbours: tuple[Neighbour, ...] = ()
    proximity: tuple[Vec, ...] = ()
    position_sigma_m: float = 0.0
    reports: tuple[Report, ...] = ()  # harvesters' reports arrived since the last tick (the WET robot's)


@dataclass(frozen=True)
class Command:
    """Body velocity for a differential drive: forward speed and yaw rate."""

    v_mps: float = 0.0
    omega_rps: float = 0.0


@dataclass(frozen=True)
class Disc:
    """A static round obstacle (a harvester, a cylinder)."""

    position: Vec
    radius_m: float


@dataclass(frozen=True)
class Floor:
    """The static map every agent knows from the scenario: walls on the border, fixed discs (harvesters,
    cylinders) and convex polygons (boxes and polygon obstacles, corners counter-clockwise)."""

    size_m: Vec
    obstacles: tuple[Disc, ...] = field(default=())
    polygons: tuple[tuple[Vec, ...], ...] = field(default=())


@dataclass(frozen=True)
class AgentEvent:
    """Something an agent did in a tick that the round's record needs (see /round in docs/formats.md)."""

    kind: str  # "arrive", "dwell_start", "dwell_end", "end"
    stop: int | None = None
    detail: str = ""


@runtime_checkable
class Agent(Protocol):
    """A robot brain: a plain object stepped at the control rate by either runner."""

    id: str

    def step(self, observation: Observation, local_time_s: float) -> Command:
        """The command for this tick, given the observation and the robot's own clock."""
        ...

    def drain_events(self) -> list[AgentEvent]:
        """Events since the last call, oldest first."""
        ...

    @property
    def done(self) -> bool:
        """Whether the agent has finished its mission (a wandering robot never has)."""
        ...
