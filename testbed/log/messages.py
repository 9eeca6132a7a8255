"""The typed messages of the log and of distributed mode's wire, one frozen dataclass per schema.

Each class mirrors one JSON Schema (`SCHEMA`, its name; the files are in testbed/schemas/, except
the robot's agent event, which is never logged: `AGENT_EVENT_SCHEMA` below). `to_json()` gives the
message as the log and the wire carry it, fields in the schema's order; `from_json(data)` reads it
back, and `from_json(m.to_json()) == m`. Neither validates: they run per message in the hot loops,
and both ends of every message are this code (tests validate `to_json()` against the schemas).

What the emulated network adds to a message travels in an `Envelope`, beside the payload:

    {"sent_sim_s": 12.34, "latency_s": 0.0105, "lost": false, "msg": {...the payload's to_json()...}}

- `sent_sim_s`: the simulated time at which the sender sent it (a robot: the simulated time as far as
  it can tell; the physics server: the world's);
- `latency_s`: the one-way latency the sender drew for it, in simulated seconds; the receiver holds
  the message until simulated time reaches `sent_sim_s + latency_s` (its emulated arrival);
- `lost`: the emulated network dropped it. Only a command travels lost: the physics server does not
  apply it but learns from it how far its robot has got. A lost fix or estimate is not sent at all.

Enveloped, one JSON object per Zenoh sample: `/robots/<id>/uwb` (a `UwbFix` with the compass
heading), `/robots/<id>/cmd_vel` (`CmdVel`), `/robots/<id>/estimate` and `/near/<cx>_<cy>/<id>`
(`Estimate`), `/robots/wet0/proximity` (`Proximity`). Bare, because a testbed sends them reliably: `/robots/wet0/events` (`AgentEventMessage`),
`/clock` and `/ctl/*`. The log never holds envelopes: it records each payload at the simulated time
it was sent, applied or received.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib import resources
from typing import Any, ClassVar, Generic, Protocol, Self, TypeVar

Json = dict[str, Any]


class TypedMessage(Protocol):
    """What every message class here has: its schema name and its JSON round trip."""

    SCHEMA: ClassVar[str]

    def to_json(self) -> Json:
        """The message as a JSON object."""
        ...

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Self:
        """The message from a JSON object."""
        ...


M = TypeVar("M", bound=TypedMessage)


# -- the robots' topics -------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class UwbFix:
    """A UWB position fix as the robot received it -> /robots/<id>/uwb.

    On the wire it also carries the robot's compass heading, read at the fix (`yaw_rad`); the log's
    fixes have none (None), as wetbed.UwbFix has no such field."""

    SCHEMA: ClassVar[str] = "wetbed.UwbFix"

    stamp_local_s: float
    x_m: float
    y_m: float
    outlier: bool
    yaw_rad: float | None = None

    @staticmethod
    def topic(robot_id: str) -> str:
        """The topic of a robot's fixes."""
        return f"/robots/{robot_id}/uwb"

    def to_json(self) -> Json:
        """The message as a JSON object (`yaw_rad` only when there is one)."""
        out = {"stamp_local_s": self.stamp_local_s, "x_m": self.x_m, "y_m": self.y_m, "outlier": self.outlier}
        if self.yaw_rad is not None:
            out["yaw_rad"] = self.yaw_rad
        return out

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Self:
        """The message from a JSON object."""
        return cls(data["stamp_local_s"], data["x_m"], data["y_m"], data["outlier"], data.get("yaw_rad"))


@dataclass(frozen=True, slots=True)
class Estimate:
    """A robot's filtered state estimate -> /robots/<id>/estimate (and its cell's /near topic)."""

    SCHEMA: ClassVar[str] = "wetbed.Estimate"

    stamp_local_s: float
    x_m: float
    y_m: float
    vx_mps: float
    vy_mps: float
    yaw_rad: float
    cov_xy: tuple[tuple[float, float], tuple[float, float]]  # of (x, y), m^2

    @staticmethod
    def topic(robot_id: str) -> str:
        """The log topic of a robot's estimates."""
        return f"/robots/{robot_id}/estimate"

    def to_json(self) -> Json:
        """The message as a JSON object."""
        (a, b), (c, d) = self.cov_xy
        return {"stamp_local_s": self.stamp_local_s, "x_m": self.x_m, "y_m": self.y_m, "vx_mps": self.vx_mps,
                "vy_mps": self.vy_mps, "yaw_rad": self.yaw_rad, "cov_xy": [[a, b], [c, d]]}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Self:
        """The message from a JSON object."""
        (a, b), (c, d) = data["cov_xy"]
        return cls(data["stamp_local_s"], data["x_m"], data["y_m"], data["vx_mps"], data["vy_mps"],
                   data["yaw_rad"], ((a, b), (c, d)))


@dataclass(frozen=True, slots=True)
class CmdVel:
    """A velocity command a robot sent to its base -> /robots/<id>/cmd_vel."""

    SCHEMA: ClassVar[str] = "wetbed.CmdVel"

    stamp_local_s: float
    v_mps: float
    omega_rps: float

    @staticmethod
    def topic(robot_id: str) -> str:
        """The topic of a robot's commands."""
        return f"/robots/{robot_id}/cmd_vel"

    def to_json(self) -> Json:
        """The message as a JSON object."""
        return {"stamp_local_s": self.stamp_local_s, "v_mps": self.v_mps, "omega_rps": self.omega_rps}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Self:
        """The message from a JSON object."""
        return cls(data["stamp_local_s"], data["v_mps"], data["omega_rps"])


def wire_schema(name: str) -> Json:
    """The schema of a message that travels only on the wire: it ships beside the log's (testbed/schemas/)."""
    return json.loads((resources.files("testbed") / "schemas" / f"{name}.json").read_text(encoding="utf-8"))


# The robot's agent event travels only on the wire (the physics server logs it as a RoundEvent),
# so its schema is not among the log's files; nor is the proximity reading's, never logged.
AGENT_EVENT_SCHEMA: Json = wire_schema("wetbed.AgentEvent")


@dataclass(frozen=True, slots=True)
class AgentEventMessage:
    """An event of the WET robot's agent as it sends it -> /robots/wet0/events (wire only)."""

    SCHEMA: ClassVar[str] = "wetbed.AgentEvent"

    kind: str
    stop: int | None
    detail: str
    stamp_local_s: float

    @staticmethod
    def topic(robot_id: str) -> str:
        """The topic of a robot's agent events."""
        return f"/robots/{robot_id}/events"

    def to_json(self) -> Json:
        """The message as a JSON object."""
        return {"kind": self.kind, "stop": self.stop, "detail": self.detail, "stamp_local_s": self.stamp_local_s}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Self:
        """The message from a JSON object."""
        return cls(data["kind"], data["stop"], data.get("detail", ""), data["stamp_local_s"])


PROXIMITY_SCHEMA: Json = wire_schema("wetbed.Proximity")


@dataclass(frozen=True, slots=True)
class Proximity:
    """What a robot's proximity ring sees -> /robots/<id>/proximity (wire only, the WET robot's)."""

    SCHEMA: ClassVar[str] = "wetbed.Proximity"

    stamp_local_s: float
    points: tuple[tuple[float, float], ...]

    @staticmethod
    def topic(robot_id: str) -> str:
        """The topic of a robot's proximity readings."""
        return f"/robots/{robot_id}/proximity"

    def to_json(self) -> Json:
        """The message as a JSON object."""
        return {"stamp_local_s": self.stamp_local_s, "points": [list(p) for p in self.points]}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Self:
        """The message from a JSON object."""
        return cls(data["stamp_local_s"], tuple((float(x), float(y)) for x, y in data["points"]))


# -- the harvesters' and the round's topics ------------------------------------------------------


@dataclass(frozen=True, slots=True)
class HarvesterEnergy:
    """Energy harvested so far, per harvester in scenario order, J -> /harvesters/energy."""

    SCHEMA: ClassVar[str] = "wetbed.HarvesterEnergy"
    TOPIC: ClassVar[str] = "/harvesters/energy"

    energy_j: tuple[float, ...]

    def to_json(self) -> Json:
        """The message as a JSON object."""
        return {"energy_j": list(self.energy_j)}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Self:
        """The message from a JSON object."""
        return cls(tuple(data["energy_j"]))


@dataclass(frozen=True, slots=True)
class HarvesterReport:
    """A harvester's report of its stored energy, logged when it reaches the WET robot -> /harvesters/report."""

    SCHEMA: ClassVar[str] = "wetbed.HarvesterReport"
    TOPIC: ClassVar[str] = "/harvesters/report"

    harvester: int
    energy_j: float
    stamp_s: float  # simulated time of the reading

    def to_json(self) -> Json:
        """The message as a JSON object."""
        return {"harvester": self.harvester, "energy_j": self.energy_j, "stamp_s": self.stamp_s}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Self:
        """The message from a JSON object."""
        return cls(int(data["harvester"]), float(data["energy_j"]), float(data["stamp_s"]))


@dataclass(frozen=True, slots=True)
class HarvesterPower:
    """Received RF and harvested DC power, per harvester in scenario order, W -> /harvesters/power."""

    SCHEMA: ClassVar[str] = "wetbed.HarvesterPower"
    TOPIC: ClassVar[str] = "/harvesters/power"

    p_in_w: tuple[float, ...]
    p_dc_w: tuple[float, ...]
    los: tuple[bool, ...] = ()  # line of sight per harvester; empty in logs from before the radio model

    def to_json(self) -> Json:
        """The message as a JSON object."""
        return {"p_in_w": list(self.p_in_w), "p_dc_w": list(self.p_dc_w), "los": list(self.los)}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Self:
        """The message from a JSON object."""
        return cls(tuple(data["p_in_w"]), tuple(data["p_dc_w"]), tuple(data.get("los", ())))


@dataclass(frozen=True, slots=True)
class RoundEvent:
    """A step of the round (start, arrive, dwell_start, dwell_end, end, fault) -> /round."""

    SCHEMA: ClassVar[str] = "wetbed.RoundEvent"
    TOPIC: ClassVar[str] = "/round"

    round: int
    event: str
    stop: int | None
    detail: str
    robot: str | None = None  # a fleet's WET robot; None for one WET robot and for the round's own steps

    def to_json(self) -> Json:
        """The message as a JSON object."""
        out: Json = {"round": self.round, "event": self.event, "stop": self.stop, "detail": self.detail}
        return out if self.robot is None else out | {"robot": self.robot}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Self:
        """The message from a JSON object."""
        return cls(data["round"], data["event"], data["stop"], data.get("detail", ""), data.get("robot"))


@dataclass(frozen=True, slots=True)
class Collisions:
    """Collision counts of a round: the WET robot's and all robots'."""

    wet_robot: int
    total: int

    def to_json(self) -> Json:
        """The counts as a JSON object."""
        return {"wet_robot": self.wet_robot, "total": self.total}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Self:
        """The counts from a JSON object."""
        return cls(data["wet_robot"], data["total"])


@dataclass(frozen=True, slots=True)
class ProcessEntry:
    """One process of a round: its name and its pid."""

    name: str
    pid: int

    def to_json(self) -> Json:
        """The entry as a JSON object."""
        return {"name": self.name, "pid": self.pid}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Self:
        """The entry from a JSON object."""
        return cls(data["name"], data["pid"])


@dataclass(frozen=True, slots=True)
class RoundSummary:
    """What the physics measured so far that no other topic carries -> /round/summary."""

    SCHEMA: ClassVar[str] = "wetbed.RoundSummary"
    TOPIC: ClassVar[str] = "/round/summary"

    round: int
    completed: bool
    fault: str | None
    collisions: Collisions
    min_clearance_m: float
    requirement_j: tuple[float, ...]
    sim_s: float
    wall_s: float
    processes: tuple[ProcessEntry, ...] = ()
    replans: int | None = None  # new plans made under closed-loop charging; None under open-loop

    def to_json(self) -> Json:
        """The message as a JSON object."""
        out = {"round": self.round, "completed": self.completed, "fault": self.fault,
               "collisions": self.collisions.to_json(), "min_clearance_m": self.min_clearance_m,
               "requirement_j": list(self.requirement_j), "sim_s": self.sim_s, "wall_s": self.wall_s,
               "processes": [p.to_json() for p in self.processes]}
        return out if self.replans is None else out | {"replans": self.replans}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Self:
        """The message from a JSON object."""
        return cls(data["round"], data["completed"], data["fault"], Collisions.from_json(data["collisions"]),
                   data["min_clearance_m"], tuple(data["requirement_j"]), data["sim_s"], data["wall_s"],
                   tuple(ProcessEntry.from_json(p) for p in data["processes"]), data.get("replans"))


# -- the network's bookkeeping -------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Envelope(Generic[M]):
    """A message as the emulated network carries it: the payload, when it was sent, its latency,
    and whether the network lost it (see the module docstring for the wire format)."""

    msg: M
    sent_sim_s: float
    latency_s: float
    lost: bool = False

    @property
    def arrive_s(self) -> float:
        """The simulated time at which the message arrives."""
        return self.sent_sim_s + self.latency_s

    def to_json(self) -> Json:
        """The envelope and its payload as one JSON object."""
        return {"sent_sim_s": self.sent_sim_s, "latency_s": self.latency_s, "lost": self.lost,
                "msg": self.msg.to_json()}

    @classmethod
    def from_json(cls, data: Mapping[str, Any], payload: type[M]) -> Envelope[M]:
        """The envelope from a JSON object, its payload read as a `payload`."""
        return cls(payload.from_json(data["msg"]), data["sent_sim_s"], data["latency_s"], data["lost"])

    @staticmethod
    def reader(payload: type[M]) -> Callable[[Mapping[str, Any]], Envelope[M]]:
        """A function reading an envelope whose payload is a `payload`."""
        return lambda data: Envelope.from_json(data, payload)


def clock_tick(data: Mapping[str, Any]) -> tuple[float, float]:
    """A bare `/clock` message read as (simulated seconds, speed asked)."""
    return float(data["sim_s"]), float(data["speed"])


LOGGED: tuple[type[TypedMessage], ...] = (UwbFix, Estimate, CmdVel, HarvesterEnergy, HarvesterPower, HarvesterReport,
                                     RoundEvent, RoundSummary)
