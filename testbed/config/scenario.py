"""Scenario files (TOML): strict loading into frozen dataclasses and the planner's input.

The format is documented key by key in docs/scenario.md. Project additions: [planner]
wall_clearance_m, dbscan_eps_m, grid_spacing_m, search_kicks, search_moves_per_pass,
time_limit_s, the table [uav] (speed_mps, power_w) for the UAV baseline, and [wet_robot] agent,
[noncooperative] agent (plug-in agent classes).

Every key is one dataclass field: its type, and a KeySpec in its metadata (unit, meaning,
bounds, checks against keys read before it), say what the file may hold. One walker reads a
TOML table against a dataclass; `scenario_keys()` lists every key for the documentation. What a
check cannot see (two keys of one table, two items of one list) is left to the RULES, run on the
whole scenario once it is read.
"""

from __future__ import annotations

import json
import math
import numbers
import re
import tomllib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import MISSING, Field, dataclass, field, fields, is_dataclass, replace
from datetime import date, time
from functools import cache
from pathlib import Path
from types import UnionType
from typing import Any, NamedTuple, Union, get_args, get_origin, get_type_hints

import numpy as np

from planner import floor
from planner.errors import BadInputError
from planner.fleet_plan import FLEET_FORMAT, FleetPlan, fleet_from_json
from planner.kinematic import Kinematics, traffic_fraction
from planner.models import Channel, Codebook, EnergyModel, HarvesterCurve, MotionModel, harvested_energy_j
from planner.plan import Plan, plan_from_json
from planner.plugins import PluginError, split_reference
from planner.problem import Problem, SearchBudget
from planner.radio import (
    LOS_EXPONENT,
    MATERIALS,
    NLOS_EXPONENT,
    SHADOWING_SIGMA_DB,
    Blockage,
    los_pathloss_1m_db,
    material_loss_db,
    nlos_pathloss_1m_db,
)
from testbed.config.bodies import HARVESTER_RADIUS_M, ROBOT_RADIUS_M
from testbed.config.starts import START_GAP_M, NoRoom, fleet_starts, noncooperative_starts

Point = tuple[float, float]

BEHAVIOURS = ("reciprocal", "oblivious")
RF_MODELS = ("ideal", "3gpp-inh")
BLOCKERS = ("obstacles", "robots")
SMALL_SCALE = ("none", "rician")
CHARGING = ("open-loop", "closed-loop")
MOTION_MODELS = ("straight", "kinematic")

# The unit of a key that has none (counts, ratios, names, seeds).
UNITLESS = "-"

# Marks a required key (as a default) and an absent value (as what was got).
_MISSING: Any = object()
_MAX_SHOWN = 120
# TOML's integers are 64-bit; tomllib reads longer ones, which would overflow a float downstream.
_INT64 = (-(2**63), 2**63 - 1)
MAX_NONCOOPERATIVE = 1000  # the floor check places every robot when the scenario is read


def free_space_pathloss_1m_db(frequency_hz: float) -> float:
    """Pathloss at 1 m used when [channel] pathloss_1m_db is not given: 32.4 + 20 log10(f / 1 GHz)."""
    ghz = frequency_hz / 1e9
    return 32.4 + 20.0 * (math.log10(ghz) if ghz > 0.0 else math.log10(frequency_hz) - 9.0)  # 5e-324 Hz


def _show(value: object) -> str:
    """What was found, as one short line."""
    if value is _MISSING:
        return "nothing"
    try:
        text = value.isoformat() if isinstance(value, (date, time)) else " ".join(repr(value).split())
    except RecursionError:
        text = f"a {type(value).__name__} nested too deeply to show"
    return text if len(text) <= _MAX_SHOWN else text[: _MAX_SHOWN - 3] + "..."


class ScenarioError(BadInputError):
    """A scenario that cannot be used; str() is one line naming the file and the dotted key."""

    def __init__(
        self,
        file: str,
        key: str | None = None,
        expected: str | None = None,
        got: object = _MISSING,
        *,
        reason: str | None = None,
        default: bool = False,
    ) -> None:
        self.file = file
        self.key = key
        self.expected = expected
        self.got = None if got is _MISSING else got
        self.reason = reason
        if key is None:
            message = f"{file}: {reason}"
        else:
            message = f"{file}: {key}: expected {expected}, got {_show(got)}" + (" (the default)" * default)
        super().__init__(" ".join(message.split()))


# --- how keys are declared --------------------------------------------------------------------

# A cross-key check: (the value read, the scenario's tables read so far) -> None when fine, else
# what was expected.
Check = Callable[[Any, Mapping[str, Any]], str | None]


@dataclass(frozen=True)
class KeySpec:
    """How one key is read beyond its field's type: unit, meaning, bounds, choices and a check."""

    unit: str
    doc: str
    gt: float | None = None  # bounds and check apply to each item of a list of any length
    ge: float | None = None
    le: float | None = None
    lt: float | None = None
    choices: tuple[str, ...] = ()
    check: Check | None = None
    unless: str | None = None  # a key of the same table that stands in for this one: one of them is required
    toml: str | None = None  # the key's name in the file, when not the field's
    read_as: Any = None  # the type the file holds, when `build` makes the field's value of it
    build: Callable[[Any], Any] | None = None
    unbuild: Callable[[Any], Any] | None = None  # back to what the file holds, for scenario_keys()


@dataclass(frozen=True)
class TableSpec:
    """How a sub-table fills absent keys: from the table read at dotted `same_as`, or from `base`."""

    same_as: str | None = None
    base: Callable[[Mapping[str, Any]], Any] | None = None


def spec(unit: str, doc: str, **rules: Any) -> dict[str, KeySpec]:
    """Field metadata declaring a key: spec("m/s", "top speed", gt=0.0)."""
    return {"spec": KeySpec(unit, doc, **rules)}


def table_spec(**rules: Any) -> dict[str, TableSpec]:
    """Field metadata for a sub-table whose absent keys come from elsewhere."""
    return {"spec": TableSpec(**rules)}


@dataclass(frozen=True)
class TablesSpec:
    """How an array of tables ([[name]]) is read: each item a table of the list's dataclass, then `check`.

    `check(item, tables)` returns None when the item is fine, else (key within the item, expected, got)."""

    doc: str
    check: Callable[[Any, Mapping[str, Any]], tuple[str, str, object] | None] | None = None


def tables_spec(doc: str, **rules: Any) -> dict[str, TablesSpec]:
    """Field metadata for an array of tables: [[obstacles]]."""
    return {"spec": TablesSpec(doc, **rules)}


# Fields the file does not hold.
_NOT_A_KEY: dict[str, None] = {"spec": None}


# --- checks across keys -----------------------------------------------------------------------


def _inside_walls(radius: float, body: str) -> Check:
    """A check that a body of `radius` centred on the point stands inside the area, clear of its walls."""
    def check(point: Point, tables: Mapping[str, Any]) -> str | None:
        w, h = tables["area"].size_m
        if radius <= point[0] <= w - radius and radius <= point[1] <= h - radius:
            return None
        return (f"a point at least {radius:g} m ({body}'s radius) inside the walls of area.size_m, "
                f"in [{radius:g}, {w - radius:g}] x [{radius:g}, {h - radius:g}]")
    return check


_robot_inside_walls = _inside_walls(ROBOT_RADIUS_M, "the WET robot")
_harvester_inside_walls = _inside_walls(HARVESTER_RADIUS_M, "a harvester")


def _clear_of_start(point: Point, tables: Mapping[str, Any]) -> str | None:
    """A harvester not under a WET robot at its start."""
    robot, gap = tables["wet_robot"], ROBOT_RADIUS_M + HARVESTER_RADIUS_M
    for i, start in enumerate(robot.homes):
        if math.dist(point, start) < gap:
            key = "wet_robot.start" if robot.starts is None else f"wet_robot.starts[{i}]"
            return (f"a point at least {gap:g} m from {key} {_show(list(start))} "
                    f"(the WET robot's {ROBOT_RADIUS_M:g} m radius plus the harvester's {HARVESTER_RADIUS_M:g} m)")
    return None


def _harvester_place(point: Point, tables: Mapping[str, Any]) -> str | None:
    """A harvester clear of the walls and of the WET robot's start."""
    return _harvester_inside_walls(point, tables) or _clear_of_start(point, tables)


def _fits_on_floor(count: int, tables: Mapping[str, Any]) -> str | None:
    """Whether the start placement of the roster finds room for `count` robots with the scenario's seed."""
    seed, harvesters = tables["seed"], np.array(tables["harvesters"].positions, dtype=float)
    bodies = [item.body() for item in tables.get("obstacles", ())]
    try:
        noncooperative_starts(tables["area"].size_m, tables["wet_robot"].homes, harvesters, count, seed, bodies)
    except NoRoom as full:
        return (f"at most {full.placed}: no room on the floor for more with seed {seed} "
                f"(area.size_m, harvesters.positions, wet_robot.start, obstacles; each starts {START_GAP_M:g} m "
                f"from the walls, obstacles and harvesters and {2 * START_GAP_M:g} m from the other robots)")
    return None


def _below_physics_rate(rate: float, tables: Mapping[str, Any]) -> str | None:
    """A UWB fix rate the physics steps can serve."""
    physics = tables["testbed"].physics_hz
    return None if rate <= physics else f"at most testbed.physics_hz ({physics}): one fix per physics step"


def _beam_sector(sector: Point, tables: Mapping[str, Any]) -> str | None:
    lo, hi = sector
    return None if lo < hi <= lo + 360.0 else "a beam sector [lo, hi] with lo < hi <= lo + 360"


def _margin_fits_beams(margin: float, tables: Mapping[str, Any]) -> str | None:
    narrowest = min(hi - lo for lo, hi in tables["transmitter"].codebook.sectors_deg)
    if narrowest - 2.0 * margin > 0.0:
        return None
    return (f"a margin leaving every beam sector a positive width "
            f"(narrowest {narrowest:g} deg, so < {narrowest / 2.0:g})")


def _clear_of_walls(clearance: float, tables: Mapping[str, Any]) -> str | None:
    shorter = min(tables["area"].size_m)
    if ROBOT_RADIUS_M <= clearance and 2.0 * clearance < shorter:
        return None
    return (f"a clearance of at least the WET robot's radius ({ROBOT_RADIUS_M:g} m: it stands on its "
            f"anchors) and below half the area's shorter side ({shorter / 2.0:g} m)")


def _clear_of_harvesters(clearance: float, tables: Mapping[str, Any]) -> str | None:
    gap = ROBOT_RADIUS_M + HARVESTER_RADIUS_M
    return None if clearance >= gap else (
        f"a clearance of at least {gap:g} m, the WET robot's {ROBOT_RADIUS_M:g} m radius plus a harvester's "
        f"{HARVESTER_RADIUS_M:g} m (the robot stands on its anchors)")


def _plugin_class(ref: str, tables: Mapping[str, Any]) -> str | None:
    try:
        split_reference(ref)
    except PluginError:
        return "a plug-in class as 'package.module:Class' or 'path/to/file.py:Class'"
    return None


def _free_space_channel(tables: Mapping[str, Any]) -> Channel:
    return Channel(free_space_pathloss_1m_db(tables["transmitter"].frequency_hz))


_AGENT_DOC = ("agent plug-in class, 'package.module:Class' or 'path/to/file.py:Class' (a file "
              "relative to the scenario file's directory); absent: the built-in agent")


# --- the tables -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Area:
    """The rectangle from (0, 0) to size_m; walls on its border."""

    size_m: Point = field(metadata=spec("m", "floor size [width, height]; walls on its border", gt=0.0))


@dataclass(frozen=True)
class WetRobot:
    """The charging robot: where it starts (and ends), how fast it moves, what moving costs."""

    start: Point | None = field(default=None, metadata=spec(
        "m", "where the robot starts and ends its round [x, y], inside the area", check=_robot_inside_walls,
        unless="starts"))
    starts: tuple[Point, ...] | None = field(default=None, metadata=spec(
        "m", "a fleet: each WET robot's start (and end) [[x, y], ...], ids wet0, wet1, ...; instead of start",
        check=_robot_inside_walls))
    max_speed_mps: float = field(default=0.2, metadata=spec("m/s", "top speed", gt=0.0))
    motion_power_w: float = field(default=9.3, metadata=spec("W", "power drawn while moving", gt=0.0))
    agent: str | None = field(default=None, metadata=spec(UNITLESS, _AGENT_DOC, check=_plugin_class))
    charging: str = field(default="open-loop", metadata=spec(
        UNITLESS, "open-loop: dwell the planned seconds; closed-loop: dwell until the harvesters in the beam "
        "report their requirement (at most a cap), skip stops whose harvesters are full, re-plan for what is "
        "still missing", choices=CHARGING))

    @property
    def homes(self) -> tuple[Point, ...]:
        """Every WET robot's start, wet0 first: `starts`, or `start` alone (empty while being read)."""
        return self.starts or ((self.start,) if self.start is not None else ())

    @property
    def home(self) -> Point:
        """The first WET robot's start: the one robot's, or wet0's in a fleet."""
        return self.homes[0]


@dataclass(frozen=True)
class Transmitter:
    """The robot's transmitter: EIRP, carrier frequency and beam sectors."""

    power_w: float = field(default=3.0, metadata=spec("W", "EIRP", gt=0.0))
    frequency_hz: float = field(default=915e6, metadata=spec("Hz", "carrier frequency", gt=0.0))
    codebook: Codebook = field(default_factory=Codebook, metadata=spec(
        "deg", "beam sectors [lo, hi], world frame, counter-clockwise from +x", check=_beam_sector,
        toml="beams_deg", read_as=tuple[Point, ...], build=Codebook,
        unbuild=lambda codebook: codebook.sectors_deg))


@dataclass(frozen=True)
class Feedback:
    """Harvesters' reports of their stored energy to the WET robot, over their own radio."""

    period_s: float = field(default=1.0, metadata=spec("s", "time between two reports of one harvester", gt=0.0))
    bits: int = field(default=8, metadata=spec(
        UNITLESS, "a report's resolution: energy quantised down over [0, 2 x requirement_j]", ge=1, le=32))
    drop_probability: float = field(default=0.05, metadata=spec(
        UNITLESS, "probability that a report is lost", ge=0.0, lt=1.0))
    latency_ms: float = field(default=50.0, metadata=spec("ms", "a report's delay, reading to arrival", ge=0.0))


@dataclass(frozen=True)
class Harvesters:
    """Where the harvesters are, what each must receive and their harvesting curve."""

    positions: tuple[Point, ...] = field(metadata=spec(
        "m", "harvester positions [[x, y], ...], inside the area", check=_harvester_place))
    requirement_j: float = field(default=0.02, metadata=spec(
        "J", "energy each harvester must harvest", gt=0.0))
    model: HarvesterCurve = field(default_factory=HarvesterCurve)
    feedback: Feedback = field(default_factory=Feedback)


@dataclass(frozen=True)
class Noncooperative:
    """The robots that share the floor without cooperating."""

    count: int = field(default=5, metadata=spec(
        UNITLESS, "how many", ge=0, le=MAX_NONCOOPERATIVE, check=_fits_on_floor))
    max_speed_mps: float = field(default=0.2, metadata=spec("m/s", "top speed", gt=0.0))
    behaviour: str = field(default="reciprocal", metadata=spec(
        UNITLESS, "reciprocal: they avoid everything; oblivious: only static obstacles",
        choices=BEHAVIOURS))
    agent: str | None = field(default=None, metadata=spec(UNITLESS, _AGENT_DOC, check=_plugin_class))


@dataclass(frozen=True)
class PlannerConfig:
    """Planner settings beyond the models."""

    beam_margin_deg: float = field(default=Problem.beam_margin_deg, metadata=spec(
        "deg", "margin taken off both sides of every beam sector when planning", ge=0.0,
        check=_margin_fits_beams))
    min_anchor_clearance_m: float = field(default=Problem.min_anchor_clearance_m, metadata=spec(
        "m", "least distance from a charging anchor to any harvester", ge=0.0, check=_clear_of_harvesters))
    wall_clearance_m: float = field(default=Problem.wall_clearance_m, metadata=spec(
        "m", "least distance from a charging anchor to the walls", ge=0.0, check=_clear_of_walls))
    dbscan_eps_m: tuple[float, ...] = field(default=Problem.dbscan_eps_m, metadata=spec(
        "m", "DBSCAN radii tried when clustering harvesters into anchor candidates", gt=0.0))
    grid_spacing_m: float = field(default=Problem.grid_spacing_m, metadata=spec(
        "m", "spacing of the grid of anchor candidates", gt=0.0))
    search_kicks: int = field(default=SearchBudget.kicks, metadata=spec(
        UNITLESS, "kicks of the joint local search", ge=0))
    search_moves_per_pass: int = field(default=SearchBudget.moves_per_pass, metadata=spec(
        UNITLESS, "moves per pass of the joint local search", ge=1))
    time_limit_s: float | None = field(default=SearchBudget.time_limit_s, metadata=spec(
        "s", "anytime planning: search this long and keep the best plan found (more time never "
        "gives a worse one); absent: the iteration budget decides (the seed alone fixes the plan)", gt=0.0))
    motion_model: str = field(default="straight", metadata=spec(
        UNITLESS, "straight: path length over speed (the paper's); kinematic: also the turns, speeding up "
        "and approach of the robot's drive", choices=MOTION_MODELS))
    fade_margin_db: float = field(default=0.0, metadata=spec(
        "dB", "plan every link this much weaker than the channel model says (against fading)", ge=0.0))


@dataclass(frozen=True)
class TestbedConfig:
    """Simulation rates and round limits."""

    __test__ = False  # not a pytest test class despite its name

    physics_hz: int = field(default=240, metadata=spec("Hz", "physics step rate", ge=1))
    control_hz: int = field(default=10, metadata=spec("Hz", "robot control rate", ge=1))
    arrival_tolerance_m: float = field(default=0.1, metadata=spec(
        "m", "distance at which a robot has reached its waypoint", gt=0.0))
    max_round_s: float = field(default=1800.0, metadata=spec(
        "s", "simulated time after which a round is given up", gt=0.0))
    stall_s: float = field(default=120.0, metadata=spec(
        "s", "a round without progress this long ends with a fault naming the stuck robot", gt=0.0))


@dataclass(frozen=True)
class UwbConfig:
    """UWB ranging (distributed mode)."""

    rate_hz: float = field(default=10.0, metadata=spec(
        "Hz", "position fix rate", gt=0.0, check=_below_physics_rate))
    sigma_m: float = field(default=0.10, metadata=spec("m", "noise std of each coordinate", ge=0.0))
    outlier_probability: float = field(default=0.02, metadata=spec(
        UNITLESS, "probability that a fix is an outlier", ge=0.0, lt=1.0))
    outlier_bias_m: float = field(default=0.5, metadata=spec(
        "m", "how far off an outlier is, in a random direction", ge=0.0))
    dropout_probability: float = field(default=0.02, metadata=spec(
        UNITLESS, "probability that a fix is lost", ge=0.0, lt=1.0))


@dataclass(frozen=True)
class ClockConfig:
    """Per-process clock imperfections (distributed mode)."""

    offset_ms_max: float = field(default=50.0, metadata=spec(
        "ms", "largest clock offset (drawn uniformly in +-)", ge=0.0))
    drift_ppm_max: float = field(default=100.0, metadata=spec(
        "ppm", "largest clock drift (drawn uniformly in +-); 1e6 would stop a clock", ge=0.0, lt=1e6))
    jitter_ms: float = field(default=2.0, metadata=spec("ms", "std of the tick jitter", ge=0.0))


@dataclass(frozen=True)
class NetworkConfig:
    """Per-message network imperfections (distributed mode)."""

    latency_ms: float = field(default=10.0, metadata=spec("ms", "one-way message latency", ge=0.0))
    drop_probability: float = field(default=0.01, metadata=spec(
        UNITLESS, "probability that a message is lost", ge=0.0, lt=1.0))


@dataclass(frozen=True)
class RfConfig:
    """The world's radio: today's ideal channel, or TR 38.901 InH-office with blockage and fading."""

    model: str = field(default="ideal", metadata=spec(
        UNITLESS, "ideal: the [world] (else [channel]) log-distance line on every link; 3gpp-inh: TR 38.901 "
        "InH-office LOS/NLOS per link by ray tests, penetration losses, shadow and small-scale fading",
        choices=RF_MODELS))
    blockers: tuple[str, ...] = field(default=BLOCKERS, metadata=spec(
        UNITLESS, "bodies that block a link (ray tests from the antenna to the harvester)", choices=BLOCKERS))
    shadowing_sigma_db: Point = field(default=SHADOWING_SIGMA_DB, metadata=spec(
        "dB", "log-normal shadow fading's spread [LOS, NLOS]; [0.0, 0.0] for none", ge=0.0))
    decorrelation_m: Point = field(default=(10.0, 6.0), metadata=spec(
        "m", "shadow fading's correlation distance [LOS, NLOS]", gt=0.0))
    robot_loss_db: float = field(default=10.0, metadata=spec(
        "dB", "loss through a robot's body (a judgement, not the standard's)", ge=0.0))
    small_scale: str = field(default="none", metadata=spec(
        UNITLESS, "none, or rician: Rician with k_factor_db on LOS links, Rayleigh on NLOS links",
        choices=SMALL_SCALE))
    k_factor_db: float = field(default=7.0, metadata=spec("dB", "Rician K-factor of LOS links"))
    coherence_s: float = field(default=0.7, metadata=spec(
        "s", "how often a link's small-scale fade is redrawn", gt=0.0))


@dataclass(frozen=True)
class WorldConfig:
    """What the physics really does where it differs from the planner's models (None: the same)."""

    channel: Channel | None = field(default=None, metadata=table_spec(same_as="channel"))
    harvester_model: HarvesterCurve | None = field(default=None, metadata=table_spec(
        same_as="harvesters.model"))
    rf: RfConfig = field(default_factory=RfConfig)


@dataclass(frozen=True)
class UavConfig:
    """The UAV baseline's vehicle."""

    speed_mps: float = field(default=5.0, metadata=spec("m/s", "cruise speed", gt=0.0))
    power_w: float = field(default=100.0, metadata=spec("W", "power drawn while flying", gt=0.0))


_SHAPE_KEYS = {"box": ("center", "size_m", "yaw_deg"), "cylinder": ("center", "radius_m"), "polygon": ("points",)}


@dataclass(frozen=True)
class ObstacleTable:
    """One [[obstacles]] table: a static box, upright cylinder or convex polygon."""

    kind: str = field(metadata=spec(UNITLESS, "box, cylinder or polygon", choices=floor.KINDS))
    center: Point | None = field(default=None, metadata=spec("m", "box and cylinder: centre [x, y]"))
    size_m: Point | None = field(default=None, metadata=spec(
        "m", "box: [length along yaw_deg, width]", gt=0.0))
    yaw_deg: float | None = field(default=None, metadata=spec(
        "deg", "box: direction of its length, counter-clockwise from +x; absent: 0"))
    radius_m: float | None = field(default=None, metadata=spec("m", "cylinder: radius", gt=0.0))
    points: tuple[Point, ...] | None = field(default=None, metadata=spec(
        "m", "polygon: its corners [[x, y], ...], convex, in either orientation"))
    height_m: float = field(default=1.0, metadata=spec("m", "height", gt=0.0))
    material: str | None = field(default=None, metadata=spec(
        UNITLESS, "what a radio link through it loses (TR 38.901 Table 7.4.3-1); absent: concrete",
        choices=tuple(MATERIALS)))
    loss_db: float | None = field(default=None, metadata=spec(
        "dB", "a link's loss through it, instead of its material's", ge=0.0))

    def penetration_loss_db(self, frequency_hz: float) -> float:
        """What a link through this obstacle loses at this frequency, dB."""
        return self.loss_db if self.loss_db is not None else material_loss_db(self.material or "concrete", frequency_hz)

    def body(self) -> floor.Obstacle:
        """The obstacle as the planner, the agents and the physics see it."""
        if self.kind == "box":
            assert self.center is not None and self.size_m is not None
            return floor.box(self.center, self.size_m, self.yaw_deg or 0.0, self.height_m)
        if self.kind == "cylinder":
            assert self.center is not None and self.radius_m is not None
            return floor.cylinder(self.center, self.radius_m, self.height_m)
        assert self.points is not None
        return floor.convex_polygon(self.points, self.height_m)


def _obstacle_shape(item: ObstacleTable, tables: Mapping[str, Any]) -> tuple[str, str, object] | None:
    """The keys its kind needs, no others, a convex polygon, and a body inside the area."""
    wanted = _SHAPE_KEYS[item.kind]
    if item.material is not None and item.loss_db is not None:
        return "loss_db", "either material or loss_db, not both (loss_db replaces the material's loss)", item.loss_db
    for key in ("center", "size_m", "yaw_deg", "radius_m", "points"):
        value = getattr(item, key)
        if key not in wanted and value is not None:
            return key, f"no {key} in a {item.kind} (its keys: {', '.join(wanted)}, height_m)", value
        if key in wanted and key != "yaw_deg" and value is None:
            rules = _spec(ObstacleTable, _field(key))
            assert isinstance(rules, KeySpec)
            return key, f"{_expected(_hints(ObstacleTable)[key], rules)} (a {item.kind} needs it)", _MISSING
    try:
        body = item.body()
    except ValueError as exc:
        return "points", f"a convex polygon ({exc})", [list(p) for p in item.points or ()]
    w, h = tables["area"].size_m
    outline = body.outline()
    if outline.min() < -1e-9 or np.any(outline.max(axis=0) > np.array([w, h]) + 1e-9):
        key = "points" if item.kind == "polygon" else "center"
        return key, f"an obstacle inside the area [0, {w:g}] x [0, {h:g}] (it may touch a wall)", \
            [list(p) for p in item.points] if item.points else list(item.center or ())
    return None


def _field(name: str) -> Field:
    return next(f for f in fields(ObstacleTable) if f.name == name)


# The planner's model dataclasses carry no metadata; their keys are declared here.
_MODEL_KEYS: dict[type, dict[str, KeySpec]] = {
    Channel: {
        "pathloss_1m_db": KeySpec("dB", "pathloss at 1 m; in [channel], free space at "
                                  "transmitter.frequency_hz unless given"),
        "exponent": KeySpec(UNITLESS, "pathloss exponent", gt=0.0),
        "rx_gain_dbi": KeySpec("dBi", "harvester antenna gain"),
    },
    HarvesterCurve: {
        "p_max_w": KeySpec("W", "largest harvested power", gt=0.0),
        "p0_w": KeySpec("W", "sensitivity: received power below which nothing is harvested", ge=0.0),
        "tau": KeySpec("1/W", "steepness of the logistic curve", gt=0.0),
        "nu": KeySpec(UNITLESS, "offset of the logistic curve"),
    },
}


@dataclass(frozen=True)
class Scenario:
    """One scenario file, validated; `path` and `text` are kept for logging and for plug-in files."""

    name: str = field(metadata=spec(UNITLESS, "scenario name, in logs and reports"))
    area: Area
    wet_robot: WetRobot
    harvesters: Harvesters
    seed: int = field(default=1, metadata=spec(
        UNITLESS, "seed of the plan and the round; a --seed given to a command wins", ge=0))
    obstacles: tuple[ObstacleTable, ...] = field(default=(), metadata=tables_spec(
        "static obstacles: boxes, cylinders and convex polygons", check=_obstacle_shape))
    transmitter: Transmitter = field(default_factory=Transmitter)
    channel: Channel = field(default_factory=Channel, metadata=table_spec(base=_free_space_channel))
    noncooperative: Noncooperative = field(default_factory=Noncooperative)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    testbed: TestbedConfig = field(default_factory=TestbedConfig)
    uwb: UwbConfig = field(default_factory=UwbConfig)
    clocks: ClockConfig = field(default_factory=ClockConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    world: WorldConfig = field(default_factory=WorldConfig)
    uav: UavConfig = field(default_factory=UavConfig)
    path: str | None = field(default=None, compare=False, metadata=_NOT_A_KEY)
    text: str = field(default="", compare=False, repr=False, metadata=_NOT_A_KEY)

    def plan_from_json(self, data: Mapping) -> Plan:
        """A `wetbed.plan/1` document for this scenario as the typed plan (as written, not recomputed)."""
        plan = plan_from_json(data, beams=self.transmitter.codebook.size, harvesters=len(self.harvesters.positions))
        if self.obstacles and not plan.paths:
            raise BadInputError(f"plan for {self.name}: the scenario has obstacles, so the plan needs paths "
                                "(one polyline per leg round them)")
        return plan

    def round_plan_from_json(self, data: Mapping) -> Plan | FleetPlan:
        """What a round drives: a `wetbed.plan/1` (plan_from_json), or a fleet's `wetbed.plan/2` with each
        tour's own energy computed by the planning model (plan/2 carries only the fleet's)."""
        if data.get("format") != FLEET_FORMAT:
            return self.plan_from_json(data)
        fleet = fleet_from_json(data, beams=self.transmitter.codebook.size, harvesters=len(self.harvesters.positions))
        if self.obstacles and not all(t.paths for t in fleet.tours if len(t.anchors)):
            raise BadInputError(f"plan for {self.name}: the scenario has obstacles, so every tour needs paths "
                                "(one polyline per leg round them)")
        energy, harvesters = self.planning_energy(), self.harvester_array()
        tours = tuple(replace(t, energy_j=harvested_energy_j(energy, harvesters, t.anchors, t.dwell_s)
                              if len(t.anchors) else np.zeros(len(t.energy_j))) for t in fleet.tours)
        return replace(fleet, tours=tours)

    def base_dir(self) -> Path:
        """Where a relative plug-in file is looked for: the scenario file's directory, else "."."""
        return Path(self.path).parent if self.path else Path(".")

    def obstacle_bodies(self) -> tuple[floor.Obstacle, ...]:
        """The [[obstacles]] as bodies, in file order."""
        return tuple(item.body() for item in self.obstacles)

    def traffic(self) -> float:
        """The kinematic model's expected hold-up fraction from the noncooperative robots' density on the
        floor the obstacles leave free."""
        free = self.area.size_m[0] * self.area.size_m[1] - sum(body.area_m2() for body in self.obstacle_bodies())
        return traffic_fraction(self.noncooperative.count, max(free, 1.0))

    def planning_energy(self) -> EnergyModel:
        """The energy model plans are made with (Problem.planning_energy), without building the problem."""
        energy = self.energy()
        return replace(energy, codebook=energy.codebook.narrowed(self.planner.beam_margin_deg))

    def with_fleet(self, robots: int) -> Scenario:
        """This scenario with `robots` WET robots: the first of its starts, and where it has fewer, more
        spread along the walls (testbed.config.starts.fleet_starts); NoRoom if the walls hold no more."""
        starts = fleet_starts(self.area.size_m, self.wet_robot.homes, robots, self.harvester_array(),
                              self.obstacle_bodies())
        return replace(self, wet_robot=replace(self.wet_robot, start=None, starts=tuple(starts)))

    def harvester_array(self) -> np.ndarray:
        """Harvester positions, shape (K, 2)."""
        return np.array(self.harvesters.positions, dtype=float).reshape(-1, 2)

    def energy(self) -> EnergyModel:
        """The energy model the planner believes (full beams): [channel] on open links, and under the
        3gpp-inh radio, through a static obstacle, the NLOS line plus its penetration loss."""
        t = self.transmitter
        return EnergyModel(t.power_w, self.channel, self.harvesters.model, t.codebook, self.blockage(),
                           self.planner.fade_margin_db)

    def blockage(self) -> Blockage | None:
        """The static obstacles as the planner's radio sees them, where the world's radio has them block."""
        rf = self.world.rf
        if rf.model != "3gpp-inh" or "obstacles" not in rf.blockers or not self.obstacles:
            return None
        f = self.transmitter.frequency_hz
        return Blockage(self.obstacle_bodies(), tuple(o.penetration_loss_db(f) for o in self.obstacles),
                        nlos_pathloss_1m_db(f), NLOS_EXPONENT,
                        tuple("loss_db" if o.loss_db is not None else o.material or "concrete" for o in self.obstacles))

    def world_energy(self) -> EnergyModel:
        """The energy model the physics uses on open links: [world] channel and curve where given, else the
        planner's; under the 3gpp-inh radio, its LOS line (testbed.sim.radio adds the rest)."""
        t = self.transmitter
        channel = self.world.channel or self.channel
        if self.world.rf.model == "3gpp-inh":
            channel = Channel(los_pathloss_1m_db(t.frequency_hz), LOS_EXPONENT, self.channel.rx_gain_dbi)
        curve = self.world.harvester_model or self.harvesters.model
        return EnergyModel(t.power_w, channel, curve, t.codebook)

    def problem(self) -> Problem:
        """The planner's input for this scenario."""
        harvesters = self.harvester_array()
        p = self.planner
        problem = Problem(
            name=self.name,
            harvesters=harvesters,
            requirement_j=np.full(len(harvesters), self.harvesters.requirement_j),
            start=np.array(self.wet_robot.home, dtype=float),
            area_m=self.area.size_m,
            energy=self.energy(),
            motion=MotionModel(velocity_mps=self.wet_robot.max_speed_mps, kinematics=Kinematics(
                arrival_m=self.testbed.arrival_tolerance_m, traffic=self.traffic())
                if p.motion_model == "kinematic" else None),
            beam_margin_deg=p.beam_margin_deg,
            min_anchor_clearance_m=p.min_anchor_clearance_m,
            wall_clearance_m=p.wall_clearance_m,
            dbscan_eps_m=p.dbscan_eps_m,
            grid_spacing_m=p.grid_spacing_m,
            seed=self.seed,
            budget=SearchBudget(p.search_kicks, p.search_moves_per_pass, p.time_limit_s),
            motion_power_w=self.wet_robot.motion_power_w,
            uav_speed_mps=self.uav.speed_mps,
            uav_power_w=self.uav.power_w,
            obstacles=self.obstacle_bodies(),
            robot_radius_m=ROBOT_RADIUS_M,
        )
        if not problem.obstacles:
            return problem
        return replace(problem, motion=replace(problem.motion, floor=problem.floor_map()))


# --- strict reading: one walker over the dataclasses ------------------------------------------


def _is_number(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _is_integer(value: object) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _fits_toml(value: object) -> bool:
    """Whether a number can be TOML's: an integer of 64 bits (a longer one would overflow a float)."""
    return not isinstance(value, numbers.Integral) or _INT64[0] <= int(value) <= _INT64[1]


def _within(value: float, rules: KeySpec) -> bool:
    return ((rules.gt is None or value > rules.gt) and (rules.ge is None or value >= rules.ge)
            and (rules.le is None or value <= rules.le) and (rules.lt is None or value < rules.lt))


def _number(x: float) -> str:
    """A bound as written in messages: 1000000, not 1e+06."""
    return str(int(x)) if x == int(x) and abs(x) < 1e15 else f"{x:g}"


def _describe(what: str, rules: KeySpec) -> str:
    gt, ge, le, lt = (None if b is None else _number(b) for b in (rules.gt, rules.ge, rules.le, rules.lt))
    if ge is not None and (le is not None or lt is not None):
        return f"{what} in [{ge}, {le}]" if le is not None else f"{what} in [{ge}, {lt})"
    parts = [f"> {gt}" if gt is not None else "", f">= {ge}" if ge is not None else ""]
    parts += [f"<= {le}" if le is not None else "", f"< {lt}" if lt is not None else ""]
    bounds = " and ".join(p for p in parts if p)
    return f"{what} {bounds}" if bounds else what


def _optional(hint: Any) -> tuple[Any, bool]:
    """The type without None, and whether None was allowed."""
    args = get_args(hint)
    if get_origin(hint) in (Union, UnionType) and type(None) in args:
        (inner,) = (a for a in args if a is not type(None))
        return inner, True
    return hint, False


def _is_list(hint: Any) -> bool:
    """Whether a type is a list of any length, tuple[X, ...]."""
    return get_origin(hint) is tuple and get_args(hint)[-1:] == (Ellipsis,)


def _plural(hint: Any) -> str:
    if get_origin(hint) is tuple:
        n = len(get_args(hint))
        return "[x, y] pairs" if n == 2 else f"lists of {n} numbers"
    return {int: "integers", str: "strings"}.get(hint, "numbers")


def _expected(hint: Any, rules: KeySpec) -> str:
    """What a key of this type and spec may hold, as the error messages say it."""
    hint, _ = _optional(hint)
    if _is_list(hint):
        return f"a non-empty list of {_plural(get_args(hint)[0])}"
    if get_origin(hint) is tuple:
        positive = (rules.gt, rules.ge, rules.le, rules.lt) == (0.0, None, None, None)
        return f"a list of {len(get_args(hint))} " + ("positive numbers" if positive
                                                       else _describe("numbers", rules))
    if hint is bool:
        return "true or false"
    if hint is str:
        return "one of " + ", ".join(map(json.dumps, rules.choices)) if rules.choices \
            else "a non-empty string"
    return _describe("an integer" if hint is int else "a number", rules)


def _is_text(value: str) -> bool:
    """Whether a string can be written out (as UTF-8): TOML's \\ud800 escapes read as lone surrogates."""
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def _convert(hint: Any, rules: KeySpec, raw: Any) -> Any:
    """`raw` as a value of `hint` within the bounds and choices, or _MISSING."""
    if get_origin(hint) is tuple:
        if not isinstance(raw, (list, tuple)) or len(raw) != len(get_args(hint)):
            return _MISSING
        items = tuple(_convert(h, rules, v) for h, v in zip(get_args(hint), raw, strict=True))
        return _MISSING if any(v is _MISSING for v in items) else items
    if hint is bool:
        return raw if isinstance(raw, bool) else _MISSING
    if hint is str:
        fits = isinstance(raw, str) and raw and _is_text(raw) and (not rules.choices or raw in rules.choices)
        return raw if fits else _MISSING
    if hint is int:
        return int(raw) if _is_integer(raw) and _fits_toml(raw) and _within(raw, rules) else _MISSING
    if hint is float:
        fits = _is_number(raw) and _fits_toml(raw) and math.isfinite(raw) and _within(raw, rules)
        return float(raw) if fits else _MISSING
    raise TypeError(f"a scenario key cannot be of type {hint!r}")


@dataclass(frozen=True)
class _At:
    """Where the walker is: the file, the dotted table, and the scenario's tables read so far."""

    file: str
    prefix: str
    tables: Mapping[str, Any]

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def fail(self, name: str, expected: str, got: object = _MISSING) -> ScenarioError:
        return ScenarioError(self.file, self.key(name), expected, got)

    def inside(self, name: str) -> _At:
        return _At(self.file, self.key(name), self.tables)


@cache
def _hints(cls: type) -> dict[str, Any]:
    return get_type_hints(cls)


def _key_fields(cls: type) -> list[Field]:
    """The fields a table of `cls` holds, in order."""
    return [f for f in fields(cls) if "spec" not in f.metadata or f.metadata["spec"] is not None]


def _spec(cls: type, f: Field) -> KeySpec | TableSpec | TablesSpec:
    if f.metadata.get("spec") is not None:
        return f.metadata["spec"]
    if f.name in _MODEL_KEYS.get(cls, {}):
        return _MODEL_KEYS[cls][f.name]
    if is_dataclass(_optional(_hints(cls)[f.name])[0]):
        return TableSpec()
    raise TypeError(f"{cls.__name__}.{f.name}: a scenario field needs a spec(...) in its metadata")


def _toml_name(f: Field, rules: KeySpec | TableSpec | TablesSpec) -> str:
    return rules.toml or f.name if isinstance(rules, KeySpec) else f.name


def _has_default(f: Field) -> bool:
    return f.default is not MISSING or f.default_factory is not MISSING


def _default(f: Field) -> Any:
    return f.default_factory() if callable(f.default_factory) else f.default


def _read_table(cls: type, data: Mapping[str, Any], at: _At, base: Any = None,
                into: dict[str, Any] | None = None) -> Any:
    """A `cls` from one TOML table: each field read by its type and spec, then no key left over."""
    values = {} if into is None else into
    names = []
    for f in _key_fields(cls):
        rules = _spec(cls, f)
        names.append(_toml_name(f, rules))
        raw = data.get(names[-1], _MISSING)
        if isinstance(rules, TableSpec):
            values[f.name] = _read_subtable(f, _hints(cls)[f.name], rules, raw, at)
        elif isinstance(rules, TablesSpec):
            values[f.name] = _read_tables(f, _hints(cls)[f.name], rules, raw, at)
        else:
            values[f.name] = _read_key(f, _hints(cls)[f.name], rules, raw, at, base, data)
    for name, value in data.items():
        if name not in names:  # named as TOML would write it: quoted unless bare
            shown = name if isinstance(name, str) and _BARE_KEY.fullmatch(name) else json.dumps(str(name))
            raise at.fail(shown, f"a known key ({', '.join(names)})", value)
    return cls(**values)


def _read_subtable(f: Field, hint: Any, rules: TableSpec, raw: Any, at: _At) -> Any:
    cls, optional = _optional(hint)
    if raw is _MISSING:
        if optional:
            return _default(f)
        if not _has_default(f):
            raise at.fail(f.name, "a table (the key is required)")
        raw = {}
    elif not isinstance(raw, Mapping):
        raise at.fail(f.name, "a table", raw)
    return _read_table(cls, raw, at.inside(f.name), _base(rules, at.tables))


def _read_tables(f: Field, hint: Any, rules: TablesSpec, raw: Any, at: _At) -> tuple:
    """An array of tables: each item read as a table of the list's dataclass, then checked."""
    if raw is _MISSING:
        return _default(f)
    if not isinstance(raw, (list, tuple)) or not all(isinstance(item, Mapping) for item in raw):
        raise at.fail(f.name, f"an array of tables ([[{f.name}]] ...)", raw)
    cls = get_args(hint)[0]
    items = []
    for i, item in enumerate(raw):
        inner = at.inside(f"{f.name}[{i}]")
        value = _read_table(cls, item, inner)
        problem = rules.check(value, at.tables) if rules.check else None
        if problem is not None:
            raise inner.fail(*problem)
        items.append(value)
    return tuple(items)


def _base(rules: TableSpec, tables: Mapping[str, Any]) -> Any:
    """The value whose fields fill a sub-table's absent keys (None: the fields' defaults)."""
    if rules.same_as is None:
        return rules.base(tables) if rules.base else None
    first, *rest = rules.same_as.split(".")
    value = tables[first]
    for name in rest:
        value = getattr(value, name)
    return value


def _read_key(f: Field, hint: Any, rules: KeySpec, raw: Any, at: _At, base: Any,
              siblings: Mapping[str, Any]) -> Any:
    name = _toml_name(f, rules)
    hint = rules.read_as or hint
    if rules.unless is not None:
        if raw is not _MISSING and rules.unless in siblings:
            raise at.fail(rules.unless, f"either {at.key(name)} or {at.key(rules.unless)}, not both",
                          siblings[rules.unless])
        if raw is _MISSING and rules.unless not in siblings and base is None:
            raise at.fail(name, f"{_expected(hint, rules)} (the key is required, or {at.key(rules.unless)})")
    if raw is not _MISSING:
        value = _read_value(hint, rules, raw, at, name)
        return rules.build(value) if rules.build else value
    if base is None and not _has_default(f):
        raise at.fail(name, f"{_expected(hint, rules)} (the key is required)")
    value = getattr(base, f.name) if base is not None else _default(f)
    if rules.check and value is not None:  # a default, too, must fit the keys given before it
        try:
            _read_value(hint, rules, rules.unbuild(value) if rules.unbuild else value, at, name)
        except ScenarioError as err:
            raise ScenarioError(err.file, err.key, err.expected, err.got, default=True) from None
    return value


def _read_value(hint: Any, rules: KeySpec, raw: Any, at: _At, name: str) -> Any:
    """One value from the file: typed, bounded and checked, or a ScenarioError naming `name`."""
    hint, _ = _optional(hint)
    if _is_list(hint):
        if not isinstance(raw, (list, tuple)) or not raw:
            raise at.fail(name, _expected(hint, rules), raw)
        item = get_args(hint)[0]
        return tuple(_read_value(item, rules, v, at, f"{name}[{i}]") for i, v in enumerate(raw))
    value = _convert(hint, rules, raw)
    if value is _MISSING:
        too_long = "" if _fits_toml(raw) else " (TOML's integers are of 64 bits)"
        raise at.fail(name, _expected(hint, rules) + too_long, raw)
    problem = rules.check(value, at.tables) if rules.check else None
    if problem:
        raise at.fail(name, problem, raw)
    return value


# --- rules: what the checks cannot see, on the whole scenario ---------------------------------


class Conflict(NamedTuple):
    """A key that fits alone but not with others: the key, what was expected (naming them), its value."""

    key: str
    expected: str
    got: object


def _first_overlap(points: tuple[Point, ...], gap: float) -> tuple[int, int] | None:
    """(i, j), i < j, of the first point j closer than `gap` to an earlier point i (a grid of cells of `gap`)."""
    cells: dict[tuple[int, int], list[int]] = {}
    for j, (x, y) in enumerate(points):
        cell = (math.floor(min(x / gap, 1e300)), math.floor(min(y / gap, 1e300)))  # x / gap may overflow
        near = [i for dx in (-1, 0, 1) for dy in (-1, 0, 1) for i in cells.get((cell[0] + dx, cell[1] + dy), ())]
        close = [i for i in near if math.dist(points[i], (x, y)) < gap]
        if close:
            return min(close), j
        cells.setdefault(cell, []).append(j)
    return None


def _harvesters_apart(s: Scenario) -> Conflict | None:
    """No two harvesters on one spot or overlapping."""
    return _apart(s.harvesters.positions, "harvesters.positions", 2 * HARVESTER_RADIUS_M,
                  f"two harvesters' {HARVESTER_RADIUS_M:g} m radii")


def _apart(points: tuple[Point, ...], key: str, gap: float, why: str) -> Conflict | None:
    """The first point of `key` nearer than `gap` to an earlier one, as a conflict naming both."""
    pair = _first_overlap(points, gap)
    if pair is None:
        return None
    i, j = pair
    return Conflict(f"{key}[{j}]", f"a point at least {gap:g} m from {key}[{i}] {_show(list(points[i]))} ({why})",
                    list(points[j]))


def _control_in_physics_steps(s: Scenario) -> Conflict | None:
    """Every control tick a whole number of physics steps."""
    physics, control = s.testbed.physics_hz, s.testbed.control_hz
    if physics % control == 0:
        return None
    return Conflict("testbed.control_hz", f"a divisor of testbed.physics_hz ({physics}), so that every control "
                    "tick is a whole number of physics steps", control)


def _stall_beyond_a_tick(s: Scenario) -> Conflict | None:
    """A stall longer than one control tick, in which no robot can make progress."""
    tick = 1.0 / s.testbed.control_hz
    if s.testbed.stall_s > tick:
        return None
    return Conflict("testbed.stall_s", f"more than one control tick (1 / testbed.control_hz = {tick:g} s)",
                    s.testbed.stall_s)


def _start_off_obstacles(s: Scenario) -> Conflict | None:
    """No WET robot starts inside or on an obstacle."""
    for j, start in enumerate(s.wet_robot.homes):
        for i, item in enumerate(s.obstacles):
            if item.body().distance(np.array([start], float))[0] < ROBOT_RADIUS_M:
                return Conflict(_home_key(s, j), f"a point at least {ROBOT_RADIUS_M:g} m (the WET robot's radius) "
                                f"from obstacles[{i}]", list(start))
    return None


def _home_key(s: Scenario, index: int) -> str:
    """The key that gives WET robot `index`'s start."""
    return "wet_robot.start" if s.wet_robot.starts is None else f"wet_robot.starts[{index}]"


def _wet_starts_apart(s: Scenario) -> Conflict | None:
    """A fleet's robots start apart, as the roster places the noncooperative ones."""
    return _apart(s.wet_robot.homes, "wet_robot.starts", 2 * START_GAP_M,
                  f"two robots start twice {START_GAP_M:g} m apart")


def _one_world_channel(s: Scenario) -> Conflict | None:
    """The 3gpp-inh radio brings its own channel: no [world] channel beside it."""
    if s.world.rf.model != "3gpp-inh" or s.world.channel is None:
        return None
    return Conflict("world.channel", 'no [world] channel with world.rf.model = "3gpp-inh" (the radio model '
                    "gives the world's channel)", "a [world] channel table")


def _harvesters_off_obstacles(s: Scenario) -> Conflict | None:
    """No harvester inside an obstacle (one may stand against its face)."""
    points = s.harvester_array()
    for i, item in enumerate(s.obstacles):
        inside = np.nonzero(item.body().distance(points) < HARVESTER_RADIUS_M - 1e-9)[0]
        if len(inside):
            j = int(inside[0])
            return Conflict(f"harvesters.positions[{j}]", f"a point at least {HARVESTER_RADIUS_M:g} m (a harvester's "
                            f"radius) from obstacles[{i}]", list(s.harvesters.positions[j]))
    return None


RULES: tuple[Callable[[Scenario], Conflict | None], ...] = (
    _harvesters_apart, _control_in_physics_steps, _stall_beyond_a_tick, _start_off_obstacles, _wet_starts_apart,
    _harvesters_off_obstacles, _one_world_channel)


def _check_rules(scenario: Scenario, file: str) -> None:
    """The first conflict any rule finds, as a ScenarioError."""
    for rule in RULES:
        conflict = rule(scenario)
        if conflict is not None:
            raise ScenarioError(file, conflict.key, conflict.expected, conflict.got)


def _build(data: Mapping[str, Any], file: str, path: str | None, text: str) -> Scenario:
    tables: dict[str, Any] = {}
    scenario = _read_table(Scenario, data, _At(file, "", tables), into=tables)
    _check_rules(scenario, file)
    return replace(scenario, path=path, text=text)


def _file_path(file: str) -> str | None:
    """The path a file name gives, None for a placeholder such as <text>."""
    return None if file.startswith("<") and file.endswith(">") else file


def load(path: str | Path) -> Scenario:
    """Read and validate a scenario file; every problem is a one-line ScenarioError."""
    file = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, ValueError) as exc:  # ValueError: not UTF-8, or a NUL in the path
        raise ScenarioError(file, reason=f"cannot read: {exc}") from exc
    return loads(text, file, path=file)


def loads(text: str, file: str = "<text>", *, path: str | None = None) -> Scenario:
    """Validate a scenario given as TOML text; `file` is also its `path` unless a <placeholder>."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(file, reason=f"not valid TOML: {exc}") from exc
    except ValueError as exc:  # Python's own limit on the digits of an integer
        raise ScenarioError(file, reason="not valid TOML: an integer of thousands of digits "
                            "(TOML's integers are of 64 bits)") from exc
    except RecursionError as exc:
        raise ScenarioError(file, reason="not valid TOML: arrays or tables nested too deeply") from exc
    return _build(data, file, path if path is not None else _file_path(file), text)


def scenario_from_dict(data: Mapping[str, Any], file: str = "<dict>") -> Scenario:
    """Validate a scenario given as nested dicts (lists or tuples for arrays); text is its TOML."""
    if not isinstance(data, Mapping):
        raise ScenarioError(file, reason=f"not a table of scenario keys: {_show(data)}")
    return replace(_build(data, file, None, ""), text=to_toml(data))


def with_overrides(scenario: Scenario, overrides: Mapping[str, Any], file: str | None = None) -> Scenario:
    """The scenario with dotted keys set (`{"noncooperative.count": 2}`), validated as a whole; an
    unknown key or a bad value is a ScenarioError naming `file` (default: the scenario's) and the key."""
    data = tomllib.loads(scenario.text)
    where = file or scenario.path or f"<{scenario.name}>"
    for dotted, value in overrides.items():
        *tables, key = dotted.split(".")
        table = data
        for i, name in enumerate(tables):
            inner = table.setdefault(name, {})
            if not isinstance(inner, dict):
                raise ScenarioError(where, ".".join(tables[: i + 1]), "a table to set a key in", inner)
            table = inner
        table[key] = value
    text = to_toml(data)
    return replace(_build(data, where, scenario.path, text), text=text)


# --- the list of keys -------------------------------------------------------------------------


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


# The default of a key the file must give.
REQUIRED: Any = _Required()


@dataclass(frozen=True)
class SameAs:
    """The default of a key that takes another key's value when absent."""

    key: str

    def __str__(self) -> str:
        return f"same as {self.key}"


class KeyInfo(NamedTuple):
    """One scenario key: dotted name, default (a value, REQUIRED or SameAs), unit and meaning."""

    key: str
    default: Any
    unit: str
    doc: str

    @property
    def expected(self) -> str:
        """What the key may hold, as the loader's error messages say it."""
        hint, rules = _leaf_types()[self.key]
        return _expected(hint, rules)


class _Leaf(NamedTuple):
    key: str
    field: Field
    hint: Any
    rules: KeySpec
    same_as: str | None  # the dotted table whose value this key takes when absent


def _leaves(cls: type, prefix: str = "", same_as: str | None = None) -> Iterator[_Leaf]:
    """Every key under a table of `cls`, depth first in field order."""
    for f in _key_fields(cls):
        rules = _spec(cls, f)
        name = _toml_name(f, rules)
        if isinstance(rules, TableSpec):
            inner = rules.same_as or (same_as and f"{same_as}.{name}")
            yield from _leaves(_optional(_hints(cls)[f.name])[0], f"{prefix}{name}.", inner)
        elif isinstance(rules, TablesSpec):  # each item of [[name]]: keys listed as name[].key
            yield from _leaves(get_args(_hints(cls)[f.name])[0], f"{prefix}{name}[].")
        else:
            yield _Leaf(prefix + name, f, rules.read_as or _hints(cls)[f.name], rules, same_as)


@cache
def _leaf_types() -> dict[str, tuple[Any, KeySpec]]:
    return {leaf.key: (leaf.hint, leaf.rules) for leaf in _leaves(Scenario)}


def _shown_default(leaf: _Leaf) -> Any:
    if leaf.same_as is not None:
        return SameAs(f"{leaf.same_as}.{_toml_name(leaf.field, leaf.rules)}")
    if not _has_default(leaf.field) or leaf.rules.unless is not None:  # required, or another key instead
        return REQUIRED
    value = _default(leaf.field)
    return leaf.rules.unbuild(value) if leaf.rules.unbuild else value


def scenario_keys() -> Iterator[KeyInfo]:
    """Every key a scenario file may hold, in file order, with its default, unit and meaning."""
    for leaf in _leaves(Scenario):
        yield KeyInfo(leaf.key, _shown_default(leaf), leaf.rules.unit, leaf.rules.doc)


# --- writing ----------------------------------------------------------------------------------

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _key(key: str) -> str:
    return key if _BARE_KEY.fullmatch(key) else json.dumps(key, ensure_ascii=False)


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if _is_integer(value):
        return str(int(value))
    if _is_number(value):
        return repr(float(value))
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{_key(k)} = {_value(v)}" for k, v in value.items()) + " }"
    if hasattr(value, "tolist"):
        return _value(value.tolist())
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} as TOML: {_show(value)}")


def _is_table_array(value: Any) -> bool:
    return isinstance(value, (list, tuple)) and bool(value) and all(isinstance(v, Mapping) for v in value)


def _emit(table: Mapping[str, Any], prefix: str, lines: list[str]) -> None:
    scalars = [(k, v) for k, v in table.items() if not isinstance(v, Mapping) and not _is_table_array(v)]
    children = [(k, v) for k, v in table.items() if isinstance(v, Mapping)]
    arrays = [(k, v) for k, v in table.items() if _is_table_array(v)]
    if prefix and (scalars or not (children or arrays)):
        if lines:
            lines.append("")
        lines.append(f"[{prefix}]")
    lines.extend(f"{_key(k)} = {_value(v)}" for k, v in scalars)
    for k, v in children:
        _emit(v, f"{prefix}.{_key(k)}" if prefix else _key(k), lines)
    for k, items in arrays:  # [[name]] tables, after every plain table: each one closes the one before
        for item in items:
            lines.extend(["", f"[[{prefix}.{_key(k)}]]" if prefix else f"[[{_key(k)}]]"])
            lines.extend(f"{_key(name)} = {_value(v)}" for name, v in item.items())


def _plain(value: Any) -> Any:
    """A key's value as TOML holds it: tuples as lists, all the way down."""
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _table_to_dict(value: Any) -> dict[str, Any]:
    """A table's dataclass back to the keys it was read from (absent values left out)."""
    out: dict[str, Any] = {}
    for f in _key_fields(type(value)):
        rules = _spec(type(value), f)
        item = getattr(value, f.name)
        if item is None:
            continue
        if isinstance(rules, TableSpec):
            out[f.name] = _table_to_dict(item)
        elif isinstance(rules, TablesSpec):
            if item:
                out[f.name] = [_table_to_dict(v) for v in item]
        else:
            out[_toml_name(f, rules)] = _plain(rules.unbuild(item) if rules.unbuild else item)
    return out


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """Every key of a scenario as a dict that `scenario_from_dict` reads back to an equal scenario (a
    scenario changed in Python, written for another process)."""
    return _table_to_dict(scenario)


def scenario_text(scenario: Scenario) -> str:
    """TOML that loads to this scenario: its file's own text while it still says so, else every key."""
    if scenario.text:
        try:
            if loads(scenario.text, path=scenario.path) == scenario:
                return scenario.text
        except BadInputError:
            pass
    return to_toml(scenario_to_dict(scenario))


def to_toml(data: Mapping[str, Any]) -> str:
    """TOML text for a scenario-shaped dict (nested tables of numbers, strings and lists)."""
    lines: list[str] = []
    _emit(data, "", lines)
    return "\n".join(lines) + "\n"
