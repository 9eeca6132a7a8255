"""Scenario files (TOML): strict loading into frozen dataclasses and the planner's input.

The format is fixed by CONTRACTS.md, "Scenario file (TOML)". Project additions: [planner]
wall_clearance_m, dbscan_eps_m, grid_spacing_m, search_kicks, search_moves_per_pass,
time_limit_s, and the table [uav] (speed_mps, power_w) for the UAV baseline.
"""

from __future__ import annotations

import json
import math
import numbers
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from planner.errors import BadInputError
from planner.models import Channel, Codebook, EnergyModel, HarvesterCurve, MotionModel
from planner.problem import Problem, SearchBudget

Point = tuple[float, float]

BEHAVIOURS = ("reciprocal", "oblivious")

# Marks a required key (as a default) and an absent value (as what was got).
_MISSING: Any = object()
_MAX_SHOWN = 120


def free_space_pathloss_1m_db(frequency_hz: float) -> float:
    """Pathloss at 1 m used when [channel] pathloss_1m_db is not given: 32.4 + 20 log10(f / 1 GHz)."""
    return 32.4 + 20.0 * math.log10(frequency_hz / 1e9)


def _show(value: object) -> str:
    """What was found, as one short line."""
    if value is _MISSING:
        return "nothing"
    text = " ".join(repr(value).split())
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
    ) -> None:
        self.file = file
        self.key = key
        self.expected = expected
        self.got = None if got is _MISSING else got
        self.reason = reason
        if key is None:
            message = f"{file}: {' '.join(str(reason).split())}"
        else:
            message = f"{file}: {key}: expected {expected}, got {_show(got)}"
        super().__init__(message)


# --- the tables -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Area:
    """The rectangle from (0, 0) to size_m; walls on its border."""

    size_m: Point


@dataclass(frozen=True)
class WetRobot:
    """The charging robot: where it starts (and ends), how fast it moves, what moving costs."""

    start: Point
    max_speed_mps: float = 0.2
    motion_power_w: float = 9.3


@dataclass(frozen=True)
class Transmitter:
    """The robot's transmitter: EIRP, carrier frequency and beam sectors."""

    power_w: float = 3.0
    frequency_hz: float = 915e6
    codebook: Codebook = field(default_factory=Codebook)


@dataclass(frozen=True)
class Harvesters:
    """Where the harvesters are, what each must receive and their harvesting curve."""

    positions: tuple[Point, ...]
    requirement_j: float = 0.02
    model: HarvesterCurve = field(default_factory=HarvesterCurve)


@dataclass(frozen=True)
class Noncooperative:
    """The robots that share the floor without cooperating."""

    count: int = 5
    max_speed_mps: float = 0.2
    behaviour: str = "reciprocal"


@dataclass(frozen=True)
class PlannerConfig:
    """Planner settings beyond the models."""

    beam_margin_deg: float = Problem.beam_margin_deg
    min_anchor_clearance_m: float = Problem.min_anchor_clearance_m
    wall_clearance_m: float = Problem.wall_clearance_m
    dbscan_eps_m: tuple[float, ...] = Problem.dbscan_eps_m
    grid_spacing_m: float = Problem.grid_spacing_m
    search_kicks: int = SearchBudget.kicks
    search_moves_per_pass: int = SearchBudget.moves_per_pass
    time_limit_s: float | None = SearchBudget.time_limit_s


@dataclass(frozen=True)
class TestbedConfig:
    """Simulation rates and round limits."""

    __test__ = False  # not a pytest test class despite its name

    physics_hz: int = 240
    control_hz: int = 10
    arrival_tolerance_m: float = 0.1
    max_round_s: float = 1800.0


@dataclass(frozen=True)
class UwbConfig:
    """UWB ranging (distributed mode)."""

    rate_hz: float = 10.0
    sigma_m: float = 0.10
    outlier_probability: float = 0.02
    outlier_bias_m: float = 0.5
    dropout_probability: float = 0.02


@dataclass(frozen=True)
class ClockConfig:
    """Per-process clock imperfections (distributed mode)."""

    offset_ms_max: float = 50.0
    drift_ppm_max: float = 100.0
    jitter_ms: float = 2.0


@dataclass(frozen=True)
class NetworkConfig:
    """Per-message network imperfections (distributed mode)."""

    latency_ms: float = 10.0
    drop_probability: float = 0.01


@dataclass(frozen=True)
class WorldConfig:
    """What the physics really does where it differs from the planner's models (None: the same)."""

    channel: Channel | None = None
    harvester_model: HarvesterCurve | None = None


@dataclass(frozen=True)
class UavConfig:
    """The UAV baseline's vehicle."""

    speed_mps: float = 5.0
    power_w: float = 100.0


@dataclass(frozen=True)
class Scenario:
    """One scenario file, validated; `path` and `text` are kept for logging."""

    name: str
    area: Area
    wet_robot: WetRobot
    harvesters: Harvesters
    seed: int = 1
    transmitter: Transmitter = field(default_factory=Transmitter)
    channel: Channel = field(default_factory=Channel)
    noncooperative: Noncooperative = field(default_factory=Noncooperative)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    testbed: TestbedConfig = field(default_factory=TestbedConfig)
    uwb: UwbConfig = field(default_factory=UwbConfig)
    clocks: ClockConfig = field(default_factory=ClockConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    world: WorldConfig = field(default_factory=WorldConfig)
    uav: UavConfig = field(default_factory=UavConfig)
    path: str | None = field(default=None, compare=False)
    text: str = field(default="", compare=False, repr=False)

    def harvester_array(self) -> np.ndarray:
        """Harvester positions, shape (K, 2)."""
        return np.array(self.harvesters.positions, dtype=float).reshape(-1, 2)

    def energy(self) -> EnergyModel:
        """The energy model the planner believes (full beams)."""
        t = self.transmitter
        return EnergyModel(t.power_w, self.channel, self.harvesters.model, t.codebook)

    def world_energy(self) -> EnergyModel:
        """The energy model the physics uses: [world] channel and curve where given, else the planner's."""
        t = self.transmitter
        channel = self.world.channel or self.channel
        curve = self.world.harvester_model or self.harvesters.model
        return EnergyModel(t.power_w, channel, curve, t.codebook)

    def problem(self) -> Problem:
        """The planner's input for this scenario."""
        harvesters = self.harvester_array()
        p = self.planner
        return Problem(
            name=self.name,
            harvesters=harvesters,
            requirement_j=np.full(len(harvesters), self.harvesters.requirement_j),
            start=np.array(self.wet_robot.start, dtype=float),
            area_m=self.area.size_m,
            energy=self.energy(),
            motion=MotionModel(velocity_mps=self.wet_robot.max_speed_mps),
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
        )


# --- strict reading ---------------------------------------------------------------------------


def _is_number(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _is_integer(value: object) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _bounds_ok(value: float, gt: float | None, ge: float | None, le: float | None) -> bool:
    return (
        (gt is None or value > gt) and (ge is None or value >= ge) and (le is None or value <= le)
    )


def _describe(what: str, gt: float | None, ge: float | None, le: float | None) -> str:
    if ge is not None and le is not None:
        return f"{what} in [{ge:g}, {le:g}]"
    parts = [f"> {gt:g}" if gt is not None else "", f">= {ge:g}" if ge is not None else ""]
    parts.append(f"<= {le:g}" if le is not None else "")
    bounds = " and ".join(p for p in parts if p)
    return f"{what} {bounds}" if bounds else what


class _Table:
    """One TOML table with its dotted prefix: typed getters that record keys, then done()."""

    def __init__(self, data: Mapping[str, Any], prefix: str, file: str, present: bool = True):
        self.data = data
        self.prefix = prefix
        self.file = file
        self.present = present
        self.known: list[str] = []

    def name(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def fail(self, key: str, expected: str, got: object) -> ScenarioError:
        return ScenarioError(self.file, self.name(key), expected, got)

    def _get(self, key: str, default: Any, expected: str) -> Any:
        self.known.append(key)
        value = self.data.get(key, _MISSING)
        if value is _MISSING and default is _MISSING:
            raise self.fail(key, f"{expected} (the key is required)", _MISSING)
        return value

    def number(self, key: str, default: Any = _MISSING, *, gt: float | None = None,
               ge: float | None = None, le: float | None = None) -> Any:
        expected = _describe("a number", gt, ge, le)
        value = self._get(key, default, expected)
        if value is _MISSING:
            return default
        return self._number(key, value, expected, gt, ge, le)

    def _number(self, key: str, value: object, expected: str, gt: float | None = None,
                ge: float | None = None, le: float | None = None) -> float:
        if not _is_number(value) or not math.isfinite(value) or not _bounds_ok(value, gt, ge, le):
            raise self.fail(key, expected, value)
        return float(value)

    def integer(self, key: str, default: Any = _MISSING, *, ge: int | None = None) -> Any:
        expected = _describe("an integer", None, ge, None)
        value = self._get(key, default, expected)
        if value is _MISSING:
            return default
        if not _is_integer(value) or not _bounds_ok(value, None, ge, None):
            raise self.fail(key, expected, value)
        return int(value)

    def string(self, key: str, default: Any = _MISSING, *, choices: tuple[str, ...] = ()) -> Any:
        if choices:
            expected = "one of " + ", ".join(json.dumps(c) for c in choices)
        else:
            expected = "a non-empty string"
        value = self._get(key, default, expected)
        if value is _MISSING:
            return default
        if not isinstance(value, str) or not value or (choices and value not in choices):
            raise self.fail(key, expected, value)
        return value

    def point(self, key: str, default: Any = _MISSING, *, positive: bool = False) -> Any:
        value = self._get(key, default, "a list of 2 numbers")
        if value is _MISSING:
            return default
        return self._point(key, value, positive)

    def _point(self, key: str, value: object, positive: bool = False) -> Point:
        expected = "a list of 2 positive numbers" if positive else "a list of 2 numbers"
        if not isinstance(value, (list, tuple)) or len(value) != 2 or not all(
            _is_number(v) and math.isfinite(v) and (v > 0 or not positive) for v in value
        ):
            raise self.fail(key, expected, value)
        return (float(value[0]), float(value[1]))

    def points(self, key: str, default: Any = _MISSING) -> Any:
        expected = "a non-empty list of [x, y] pairs"
        value = self._get(key, default, expected)
        if value is _MISSING:
            return default
        if not isinstance(value, (list, tuple)) or not value:
            raise self.fail(key, expected, value)
        return tuple(self._point(f"{key}[{i}]", v) for i, v in enumerate(value))

    def numbers(self, key: str, default: Any = _MISSING, *, gt: float | None = None) -> Any:
        expected = "a non-empty list of numbers"
        value = self._get(key, default, expected)
        if value is _MISSING:
            return default
        if not isinstance(value, (list, tuple)) or not value:
            raise self.fail(key, expected, value)
        each = _describe("a number", gt, None, None)
        return tuple(self._number(f"{key}[{i}]", v, each, gt) for i, v in enumerate(value))

    def table(self, key: str, *, required: bool = False) -> _Table:
        value = self._get(key, _MISSING if required else None, "a table")
        if value is _MISSING or value is None:
            return _Table({}, self.name(key), self.file, present=False)
        if not isinstance(value, Mapping):
            raise self.fail(key, "a table", value)
        return _Table(value, self.name(key), self.file)

    def done(self) -> None:
        for key, value in self.data.items():
            if key not in self.known:
                raise self.fail(key, f"a known key ({', '.join(self.known)})", value)


def _inside(t: _Table, key: str, point: Point, area: Area) -> None:
    w, h = area.size_m
    if not (0.0 <= point[0] <= w and 0.0 <= point[1] <= h):
        raise t.fail(key, f"a point inside the area [0, {w:g}] x [0, {h:g}]", list(point))


def _channel(t: _Table, default: Channel) -> Channel:
    channel = Channel(
        pathloss_1m_db=t.number("pathloss_1m_db", default.pathloss_1m_db),
        exponent=t.number("exponent", default.exponent, gt=0.0),
        rx_gain_dbi=t.number("rx_gain_dbi", default.rx_gain_dbi),
    )
    t.done()
    return channel


def _curve(t: _Table, default: HarvesterCurve) -> HarvesterCurve:
    curve = HarvesterCurve(
        p_max_w=t.number("p_max_w", default.p_max_w, gt=0.0),
        p0_w=t.number("p0_w", default.p0_w, ge=0.0),
        tau=t.number("tau", default.tau, gt=0.0),
        nu=t.number("nu", default.nu),
    )
    t.done()
    return curve


def _build(data: Mapping[str, Any], file: str, path: str | None, text: str) -> Scenario:
    top = _Table(data, "", file)
    name = top.string("name")
    seed = top.integer("seed", Scenario.seed, ge=0)

    t = top.table("area", required=True)
    area = Area(t.point("size_m", positive=True))
    t.done()

    t = top.table("wet_robot", required=True)
    start = t.point("start")
    _inside(t, "start", start, area)
    wet_robot = WetRobot(
        start=start,
        max_speed_mps=t.number("max_speed_mps", WetRobot.max_speed_mps, gt=0.0),
        motion_power_w=t.number("motion_power_w", WetRobot.motion_power_w, gt=0.0),
    )
    t.done()

    t = top.table("transmitter")
    power_w = t.number("power_w", Transmitter.power_w, gt=0.0)
    frequency_hz = t.number("frequency_hz", Transmitter.frequency_hz, gt=0.0)
    sectors = t.points("beams_deg", Codebook().sectors_deg)
    for i, (lo, hi) in enumerate(sectors):
        if not lo < hi <= lo + 360.0:
            raise t.fail(f"beams_deg[{i}]", "a beam sector [lo, hi] with lo < hi <= lo + 360",
                         [lo, hi])
    transmitter = Transmitter(power_w, frequency_hz, Codebook(sectors))
    t.done()

    channel = _channel(top.table("channel"), Channel(free_space_pathloss_1m_db(frequency_hz)))

    t = top.table("harvesters")
    requirement_j = t.number("requirement_j", Harvesters.requirement_j, gt=0.0)
    positions = t.points("positions")
    for i, p in enumerate(positions):
        _inside(t, f"positions[{i}]", p, area)
    harvesters = Harvesters(positions, requirement_j, _curve(t.table("model"), HarvesterCurve()))
    t.done()

    t = top.table("noncooperative")
    noncooperative = Noncooperative(
        count=t.integer("count", Noncooperative.count, ge=0),
        max_speed_mps=t.number("max_speed_mps", Noncooperative.max_speed_mps, gt=0.0),
        behaviour=t.string("behaviour", Noncooperative.behaviour, choices=BEHAVIOURS),
    )
    t.done()

    t = top.table("planner")
    margin = t.number("beam_margin_deg", PlannerConfig.beam_margin_deg, ge=0.0)
    narrowest = min(hi - lo for lo, hi in sectors)
    if narrowest - 2.0 * margin <= 0.0:
        raise t.fail("beam_margin_deg", f"a margin leaving every beam sector a positive width "
                     f"(narrowest {narrowest:g} deg, so < {narrowest / 2.0:g})", margin)
    wall = t.number("wall_clearance_m", PlannerConfig.wall_clearance_m, ge=0.0)
    if 2.0 * wall >= min(area.size_m):
        raise t.fail("wall_clearance_m", f"a clearance below half the area's shorter side "
                     f"({min(area.size_m) / 2.0:g} m)", wall)
    planner = PlannerConfig(
        beam_margin_deg=margin,
        min_anchor_clearance_m=t.number(
            "min_anchor_clearance_m", PlannerConfig.min_anchor_clearance_m, ge=0.0),
        wall_clearance_m=wall,
        dbscan_eps_m=t.numbers("dbscan_eps_m", PlannerConfig.dbscan_eps_m, gt=0.0),
        grid_spacing_m=t.number("grid_spacing_m", PlannerConfig.grid_spacing_m, gt=0.0),
        search_kicks=t.integer("search_kicks", PlannerConfig.search_kicks, ge=0),
        search_moves_per_pass=t.integer(
            "search_moves_per_pass", PlannerConfig.search_moves_per_pass, ge=1),
        time_limit_s=t.number("time_limit_s", None, gt=0.0),
    )
    t.done()

    t = top.table("testbed")
    testbed = TestbedConfig(
        physics_hz=t.integer("physics_hz", TestbedConfig.physics_hz, ge=1),
        control_hz=t.integer("control_hz", TestbedConfig.control_hz, ge=1),
        arrival_tolerance_m=t.number(
            "arrival_tolerance_m", TestbedConfig.arrival_tolerance_m, gt=0.0),
        max_round_s=t.number("max_round_s", TestbedConfig.max_round_s, gt=0.0),
    )
    t.done()

    t = top.table("uwb")
    uwb = UwbConfig(
        rate_hz=t.number("rate_hz", UwbConfig.rate_hz, gt=0.0),
        sigma_m=t.number("sigma_m", UwbConfig.sigma_m, ge=0.0),
        outlier_probability=t.number(
            "outlier_probability", UwbConfig.outlier_probability, ge=0.0, le=1.0),
        outlier_bias_m=t.number("outlier_bias_m", UwbConfig.outlier_bias_m, ge=0.0),
        dropout_probability=t.number(
            "dropout_probability", UwbConfig.dropout_probability, ge=0.0, le=1.0),
    )
    t.done()

    t = top.table("clocks")
    clocks = ClockConfig(
        offset_ms_max=t.number("offset_ms_max", ClockConfig.offset_ms_max, ge=0.0),
        drift_ppm_max=t.number("drift_ppm_max", ClockConfig.drift_ppm_max, ge=0.0),
        jitter_ms=t.number("jitter_ms", ClockConfig.jitter_ms, ge=0.0),
    )
    t.done()

    t = top.table("network")
    network = NetworkConfig(
        latency_ms=t.number("latency_ms", NetworkConfig.latency_ms, ge=0.0),
        drop_probability=t.number(
            "drop_probability", NetworkConfig.drop_probability, ge=0.0, le=1.0),
    )
    t.done()

    t = top.table("world")
    world_channel = t.table("channel")
    world_curve = t.table("harvester_model")
    world = WorldConfig(
        channel=_channel(world_channel, channel) if world_channel.present else None,
        harvester_model=_curve(world_curve, harvesters.model) if world_curve.present else None,
    )
    t.done()

    t = top.table("uav")
    uav = UavConfig(
        speed_mps=t.number("speed_mps", UavConfig.speed_mps, gt=0.0),
        power_w=t.number("power_w", UavConfig.power_w, gt=0.0),
    )
    t.done()
    top.done()

    return Scenario(
        name=name, area=area, wet_robot=wet_robot, harvesters=harvesters, seed=seed,
        transmitter=transmitter, channel=channel, noncooperative=noncooperative,
        planner=planner, testbed=testbed, uwb=uwb, clocks=clocks, network=network,
        world=world, uav=uav, path=path, text=text,
    )


def load(path: str | Path) -> Scenario:
    """Read and validate a scenario file; every problem is a one-line ScenarioError."""
    file = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(file, reason=f"cannot read: {exc}") from exc
    return loads(text, file, path=file)


def loads(text: str, file: str = "<text>", *, path: str | None = None) -> Scenario:
    """Validate a scenario given as TOML text (as another process receives it)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(file, reason=f"not valid TOML: {exc}") from exc
    return _build(data, file, path, text)


def scenario_from_dict(data: Mapping[str, Any], file: str = "<dict>") -> Scenario:
    """Validate a scenario given as nested dicts (lists or tuples for arrays); text is its TOML."""
    if not isinstance(data, Mapping):
        raise ScenarioError(file, reason=f"not a table of scenario keys: {_show(data)}")
    return replace(_build(data, file, None, ""), text=to_toml(data))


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


def _emit(table: Mapping[str, Any], prefix: str, lines: list[str]) -> None:
    scalars = [(k, v) for k, v in table.items() if not isinstance(v, Mapping)]
    children = [(k, v) for k, v in table.items() if isinstance(v, Mapping)]
    if prefix and (scalars or not children):
        if lines:
            lines.append("")
        lines.append(f"[{prefix}]")
    lines.extend(f"{_key(k)} = {_value(v)}" for k, v in scalars)
    for k, v in children:
        _emit(v, f"{prefix}.{_key(k)}" if prefix else _key(k), lines)


def to_toml(data: Mapping[str, Any]) -> str:
    """TOML text for a scenario-shaped dict (nested tables of numbers, strings and lists)."""
    lines: list[str] = []
    _emit(data, "", lines)
    return "\n".join(lines) + "\n"
