"""The MCAP log writer: JSON messages with jsonschema schemas, as CONTRACTS.md ("Log (MCAP)") fixes them."""

from __future__ import annotations

import functools
import json
import math
import threading
from collections.abc import Iterable, Sequence
from importlib import metadata as _metadata
from importlib import resources
from os import PathLike
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from planner.floor import Obstacle
from testbed.config.bodies import HARVESTER_HEIGHT_M, HARVESTER_RADIUS_M, WALL_HEIGHT_M, WALL_THICKNESS_M
from testbed.log.messages import (
    CmdVel,
    Estimate,
    HarvesterEnergy,
    HarvesterPower,
    HarvesterReport,
    RoundEvent,
    TypedMessage,
    UwbFix,
)

# Schema name in the file -> vendored file in testbed/schemas/ (README.md there says where each came from).
SCHEMA_FILES: dict[str, str] = {
    "foxglove.PoseInFrame": "foxglove.PoseInFrame.json",
    "foxglove.SceneUpdate": "foxglove.SceneUpdate.json",
    "foxglove.Log": "foxglove.Log.json",
    "wetbed.UwbFix": "wetbed.UwbFix.json",
    "wetbed.Estimate": "wetbed.Estimate.json",
    "wetbed.CmdVel": "wetbed.CmdVel.json",
    "wetbed.HarvesterEnergy": "wetbed.HarvesterEnergy.json",
    "wetbed.HarvesterPower": "wetbed.HarvesterPower.json",
    "wetbed.HarvesterReport": "wetbed.HarvesterReport.json",
    "wetbed.plan/1": "wetbed.plan.json",
    "wetbed.RoundEvent": "wetbed.RoundEvent.json",
    "wetbed.RoundSummary": "wetbed.RoundSummary.json",
}

LOG_LEVELS: dict[str, int] = {"UNKNOWN": 0, "DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5}
ROUND_EVENTS = frozenset({"start", "arrive", "dwell_start", "dwell_end", "end", "fault"})
LOG_NAME = "wetbed"


@functools.cache
def schema_bytes(name: str) -> bytes:
    """The schema text registered under `name`, exactly as vendored."""
    try:
        filename = SCHEMA_FILES[name]
    except KeyError:
        raise ValueError(f"unknown schema {name!r}; known: {', '.join(SCHEMA_FILES)}") from None
    return (resources.files("testbed") / "schemas" / filename).read_bytes()


def schema(name: str) -> dict:
    """The schema registered under `name`, parsed."""
    return json.loads(schema_bytes(name))


def _json_default(obj: Any) -> Any:
    # Only reached for types json cannot encode itself: numpy scalars and arrays.
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot log a {type(obj).__name__} as JSON")


# One encoder for every message: json.dumps with arguments builds a new encoder on each call.
_encode = json.JSONEncoder(separators=(",", ":"), default=_json_default, check_circular=False).encode


def _ns(t_s: float) -> int:
    t_ns = round(t_s * 1e9)
    if t_ns < 0:
        raise ValueError(f"negative simulated time {t_s} s: log time counts from the start of the run")
    return t_ns


def _stamp(t_ns: int) -> dict:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def pose_dict(t_ns: int, x: float, y: float, yaw: float) -> dict:
    """The foxglove.PoseInFrame message of a planar pose: frame world, z = 0, yaw about +z."""
    half = 0.5 * float(yaw)
    return {
        "timestamp": _stamp(t_ns),
        "frame_id": "world",
        "pose": {
            "position": {"x": float(x), "y": float(y), "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)},
        },
    }


# pose_dict as _encode writes it (floats by repr, as json does), formatted directly: poses are most of a
# log, and this is a third of their cost. A test checks that both give the same bytes.
_POSE_JSON = (
    '{"timestamp":{"sec":%d,"nsec":%d},"frame_id":"world","pose":{"position":{"x":%r,"y":%r,"z":0.0},'
    '"orientation":{"x":0.0,"y":0.0,"z":%r,"w":%r}}}'
)


def pose_json(t_ns: int, x: float, y: float, yaw: float) -> bytes:
    """pose_dict(...) encoded as JSON bytes, fast."""
    x, y, half = float(x), float(y), 0.5 * float(yaw)
    if not math.isfinite(x + y + half):  # repr would write nan/inf, which is not JSON: json writes NaN
        return _encode(pose_dict(t_ns, x, y, yaw)).encode()
    return (_POSE_JSON % (t_ns // 1_000_000_000, t_ns % 1_000_000_000, x, y, math.sin(half), math.cos(half))).encode()


def _floats(values: Iterable[float]) -> list[float]:
    return np.asarray(values, dtype=float).reshape(-1).tolist()


def _string_values(record: dict) -> dict[str, str]:
    # MCAP metadata maps strings to strings: anything that is not already a string goes in as JSON.
    return {str(k): v if isinstance(v, str) else json.dumps(v, default=_json_default) for k, v in record.items()}


def _version() -> str:
    try:
        return _metadata.version("wetbed")
    except _metadata.PackageNotFoundError:
        return "unknown"


class Recorder:
    """Writes one run's MCAP log; flushes every `flush_every_s` of simulated time so a kill loses little."""

    def __init__(
        self,
        path: str | PathLike[str],
        *,
        scenario_text: str,
        run: dict,
        flush_every_s: float = 1.0,
    ) -> None:
        if not hasattr(Writer, "flush"):
            raise RuntimeError("mcap >= 1.5 is needed (Writer.flush)")
        if flush_every_s <= 0:
            raise ValueError(f"flush_every_s must be positive, got {flush_every_s}")
        self.path = Path(path)
        self._flush_ns = round(flush_every_s * 1e9)
        self._last_flush_ns = 0
        self._next_flush_ns = self._flush_ns
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        # Zenoh delivers samples on its own threads: one lock keeps records whole.
        self._lock = threading.Lock()
        self._closed = False
        self._file = open(self.path, "wb")  # noqa: SIM115 -- the recorder owns the file until close()
        try:
            self._writer = Writer(self._file, compression=CompressionType.ZSTD)
            self._writer.start(profile="", library=f"wetbed/{_version()} {LIBRARY_IDENTIFIER}")
            self._writer.add_metadata("scenario", {"text": scenario_text})
            self._writer.add_metadata("run", _string_values(run))
            self._writer.flush()
        except BaseException:
            self._file.close()
            raise

    # -- plumbing ---------------------------------------------------------------------------------------

    @property
    def closed(self) -> bool:
        """True once close() has run."""
        return self._closed

    def message(self, t_s: float, topic: str, schema_name: str, msg: Any) -> None:
        """Log `msg` (JSON-encodable) on `topic` at simulated time `t_s`; the channel is made on first use."""
        self._write(_ns(t_s), topic, schema_name, msg)

    def _write(self, t_ns: int, topic: str, schema_name: str, msg: Any) -> None:
        self._write_data(t_ns, topic, schema_name, _encode(msg).encode())

    # A live view (testbed.viz.live.LiveView) that gets every message too; set by the round that owns it.
    live: Any = None

    def _write_data(self, t_ns: int, topic: str, schema_name: str, data: bytes) -> None:
        if self.live is not None:
            self.live.message(t_ns, topic, schema_name, data)
        with self._lock:
            if self._closed:
                raise ValueError(f"{self.path}: recorder is closed")
            channel_id = self._channel_ids.get(topic)
            if channel_id is None:
                channel_id = self._register(topic, schema_name)
            self._writer.add_message(channel_id, log_time=t_ns, data=data, publish_time=t_ns)
            if t_ns >= self._next_flush_ns or t_ns < self._last_flush_ns - self._flush_ns:
                self._flush(t_ns)

    def flush(self) -> None:
        """End the open chunk and hand everything written so far to the OS (no fsync)."""
        with self._lock:
            if not self._closed:
                self._writer.flush()

    def _flush(self, t_ns: int) -> None:
        # Writer.flush() (mcap >= 1.5) ends the open chunk, writes it with its message indexes and
        # flushes our file object, so the bytes reach the OS and survive SIGKILL of this process.
        self._writer.flush()
        self._last_flush_ns = t_ns
        self._next_flush_ns = t_ns + self._flush_ns

    def _register(self, topic: str, schema_name: str) -> int:
        schema_id = self._schema_ids.get(schema_name)
        if schema_id is None:
            schema_id = self._writer.register_schema(schema_name, "jsonschema", schema_bytes(schema_name))
            self._schema_ids[schema_name] = schema_id
        channel_id = self._writer.register_channel(topic, "json", schema_id)
        self._channel_ids[topic] = channel_id
        return channel_id

    def close(self) -> None:
        """Write the summary and footer and close the file; a second call does nothing."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.finish()
            finally:
                self._file.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- topics -----------------------------------------------------------------------------------------

    def pose(self, t_s: float, robot_id: str, x: float, y: float, yaw: float) -> None:
        """True pose from physics -> /truth/<id>/pose (foxglove.PoseInFrame, frame world, z = 0)."""
        t_ns = _ns(t_s)
        self._write_data(t_ns, f"/truth/{robot_id}/pose", "foxglove.PoseInFrame", pose_json(t_ns, x, y, yaw))

    def record(self, t_s: float, topic: str, msg: TypedMessage) -> None:
        """Log a typed message (testbed.log.messages) on `topic` at simulated time `t_s`, under its schema."""
        self._write(_ns(t_s), topic, msg.SCHEMA, msg.to_json())

    def cmd_vel(self, t_s: float, robot_id: str, stamp_local_s: float, v_mps: float, omega_rps: float) -> None:
        """A velocity command the robot sent -> /robots/<id>/cmd_vel."""
        self.record(t_s, CmdVel.topic(robot_id), CmdVel(float(stamp_local_s), float(v_mps), float(omega_rps)))

    def uwb(
        self, t_s: float, robot_id: str, stamp_local_s: float, x_m: float, y_m: float, outlier: bool
    ) -> None:
        """A UWB fix the robot received -> /robots/<id>/uwb (without the compass heading it came with)."""
        self.record(t_s, UwbFix.topic(robot_id), UwbFix(float(stamp_local_s), float(x_m), float(y_m), bool(outlier)))

    def estimate(
        self,
        t_s: float,
        robot_id: str,
        stamp_local_s: float,
        x_m: float,
        y_m: float,
        vx_mps: float,
        vy_mps: float,
        yaw_rad: float,
        cov_xy: Sequence[Sequence[float]],
    ) -> None:
        """The robot's filtered estimate -> /robots/<id>/estimate; cov_xy is the 2x2 (x, y) covariance."""
        (a, b), (c, d) = cov_xy
        msg = Estimate(float(stamp_local_s), float(x_m), float(y_m), float(vx_mps), float(vy_mps), float(yaw_rad),
                       ((float(a), float(b)), (float(c), float(d))))
        self.record(t_s, Estimate.topic(robot_id), msg)

    def harvester_energy(self, t_s: float, energy_j: Iterable[float]) -> None:
        """Energy harvested so far, scenario order -> /harvesters/energy."""
        self.record(t_s, HarvesterEnergy.TOPIC, HarvesterEnergy(tuple(_floats(energy_j))))

    def harvester_power(self, t_s: float, p_in_w: Iterable[float], p_dc_w: Iterable[float],
                        los: Iterable[bool] | None = None) -> None:
        """Received RF and harvested DC power and line of sight, scenario order -> /harvesters/power."""
        p_in = tuple(_floats(p_in_w))
        sight = tuple(True for _ in p_in) if los is None else tuple(bool(x) for x in los)
        self.record(t_s, HarvesterPower.TOPIC, HarvesterPower(p_in, tuple(_floats(p_dc_w)), sight))

    def harvester_report(self, t_s: float, harvester: int, energy_j: float, stamp_s: float) -> None:
        """A harvester's energy report, at its arrival -> /harvesters/report."""
        self.record(t_s, HarvesterReport.TOPIC, HarvesterReport(int(harvester), float(energy_j), float(stamp_s)))

    def plan(self, t_s: float, plan: dict) -> None:
        """The round's plan (wetbed.plan/1 JSON, as is) -> /plan."""
        self.message(t_s, "/plan", "wetbed.plan/1", plan)

    def round_event(self, t_s: float, round: int, event: str, stop: int | None = None, detail: str = "",
                    robot: str | None = None) -> None:
        """A step of the round (start, arrive, dwell_start, dwell_end, end, fault) -> /round; `robot`
        names a fleet's WET robot."""
        if event not in ROUND_EVENTS:
            raise ValueError(f"unknown round event {event!r}; expected one of {sorted(ROUND_EVENTS)}")
        msg = RoundEvent(int(round), event, None if stop is None else int(stop), str(detail), robot)
        self.record(t_s, RoundEvent.TOPIC, msg)

    def event(self, t_s: float, level: str | int, message: str) -> None:
        """A human-readable event -> /events (foxglove.Log; level INFO, WARNING, ERROR or its number)."""
        if isinstance(level, str):
            try:
                level = LOG_LEVELS[level.upper()]
            except KeyError:
                raise ValueError(f"unknown log level {level!r}; expected one of {list(LOG_LEVELS)}") from None
        t_ns = _ns(t_s)
        msg = {"timestamp": _stamp(t_ns), "level": int(level), "message": str(message), "name": LOG_NAME,
               "file": "", "line": 0}
        self._write(t_ns, "/events", "foxglove.Log", msg)

    def scene(
        self,
        t_s: float,
        area_m: Sequence[float],
        harvesters: Iterable[Sequence[float]],
        anchors: Iterable[Sequence[float]],
        route: Iterable[Sequence[float]],
        start: Sequence[float],
        obstacles: Iterable[Obstacle] = (),
        others: Sequence[tuple[Iterable[Sequence[float]], Sequence[float]]] = (),
    ) -> None:
        """Arena, obstacles, harvesters, anchors, route and start (and a fleet's other robots' routes
        and starts, `others`), for viewing -> /scene (foxglove.SceneUpdate)."""
        t_ns = _ns(t_s)
        self._write(t_ns, "/scene", "foxglove.SceneUpdate",
                    scene_update(t_ns, area_m, harvesters, anchors, route, start, obstacles, others))


    def links(self, t_s: float, transmitter: Sequence[float], harvesters: Iterable[Sequence[float]],
              p_in_w: Iterable[float], los: Iterable[bool]) -> None:
        """The WET robot's links to the harvesters in its beam, green in line of sight and red blocked
        -> /scene/links (foxglove.SceneUpdate)."""
        t_ns = _ns(t_s)
        self._write(t_ns, "/scene/links", "foxglove.SceneUpdate",
                    links_update(t_ns, transmitter, harvesters, p_in_w, los))


# -- foxglove.SceneUpdate -----------------------------------------------------------------------------------

ROUTE_COLOURS = ((0.3, 0.6, 1.0), (1.0, 0.35, 0.35), (0.7, 0.4, 1.0), (1.0, 0.7, 0.2), (0.3, 0.85, 0.85))
LOS_COLOUR, BLOCKED_COLOUR = (0.2, 0.9, 0.3, 0.8), (0.95, 0.2, 0.2, 0.8)


def links_update(t_ns: int, transmitter: Sequence[float], harvesters: Iterable[Sequence[float]],
                 p_in_w: Iterable[float], los: Iterable[bool]) -> dict:
    """One entity `links`: a line from the transmitter to each harvester it reaches, coloured by its line of sight."""
    points, colours = [], []
    x, y = float(transmitter[0]), float(transmitter[1])
    for (hx, hy), p, clear in zip(harvesters, p_in_w, los, strict=True):
        if p > 0:
            colour = _rgba(*(LOS_COLOUR if clear else BLOCKED_COLOUR))
            points += [_xyz(x, y, 0.06), _xyz(hx, hy, 0.06)]
            colours += [colour, colour]
    line = {"type": 2, "pose": _pose(0.0, 0.0, 0.0), "thickness": 0.015, "scale_invariant": False,
            "points": points, "color": _rgba(*LOS_COLOUR), "colors": colours, "indices": []}
    return {"deletions": [], "entities": [_entity(t_ns, "links", lines=[line] if points else [])]}


HARVESTER_DIAMETER_M = 2 * HARVESTER_RADIUS_M
ANCHOR_DIAMETER_M = 0.1


def _xyz(x: float, y: float, z: float) -> dict:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _pose(x: float, y: float, z: float, yaw: float = 0.0) -> dict:
    return {"position": _xyz(x, y, z),
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2.0), "w": math.cos(yaw / 2.0)}}


def _rgba(r: float, g: float, b: float, a: float = 1.0) -> dict:
    return {"r": r, "g": g, "b": b, "a": a}


def _entity(t_ns: int, entity_id: str, **primitives: list) -> dict:
    entity = {
        "timestamp": _stamp(t_ns),
        "frame_id": "world",
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},  # zero: until replaced
        "frame_locked": False,
        "metadata": [],
    }
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        entity[kind] = primitives.pop(kind, [])
    if primitives:
        raise TypeError(f"unknown primitives {sorted(primitives)}")
    return entity


def _label(x: float, y: float, z: float, text: str) -> dict:
    return {"pose": _pose(x, y, z), "billboard": True, "font_size": 0.15, "scale_invariant": False,
            "color": _rgba(1.0, 1.0, 1.0), "text": text}


OBSTACLE_RGBA = (0.55, 0.45, 0.35, 0.9)


def _obstacles_entity(t_ns: int, obstacles: Iterable[Obstacle]) -> dict:
    """Boxes as cubes, cylinders as cylinders, polygons as prisms of triangles."""
    colour = _rgba(*OBSTACLE_RGBA)
    cubes, cylinders, triangles = [], [], []
    for ob in obstacles:
        core, h = ob.core_array(), ob.height_m
        if ob.kind == "cylinder":
            d = 2.0 * ob.radius_m
            cylinders.append({"pose": _pose(float(core[0][0]), float(core[0][1]), h / 2.0), "size": _xyz(d, d, h),
                              "bottom_scale": 1.0,
                              "top_scale": 1.0, "color": colour})
        elif ob.kind == "box":
            length, width = float(np.linalg.norm(core[1] - core[0])), float(np.linalg.norm(core[2] - core[1]))
            yaw = math.atan2(core[1][1] - core[0][1], core[1][0] - core[0][0])
            cx, cy = (float(c) for c in core.mean(axis=0))
            cubes.append({"pose": _pose(cx, cy, h / 2.0, yaw), "size": _xyz(length, width, h), "color": colour})
        else:
            triangles.append({"pose": _pose(0.0, 0.0, 0.0), "points": _prism(core, h), "color": colour,
                              "colors": [], "indices": []})
    return _entity(t_ns, "obstacles", cubes=cubes, cylinders=cylinders, triangles=triangles)


def _prism(core: np.ndarray, height_m: float) -> list[dict]:
    """Triangle-list points of an upright prism over a convex polygon: top, bottom and sides."""
    n = len(core)
    top = [(0, i, i + 1) for i in range(1, n - 1)]
    faces = [[(*core[a], height_m), (*core[b], height_m), (*core[c], height_m)] for a, b, c in top]
    faces += [[(*core[a], 0.0), (*core[c], 0.0), (*core[b], 0.0)] for a, b, c in top]
    for i in range(n):
        j = (i + 1) % n
        faces += [[(*core[i], 0.0), (*core[j], 0.0), (*core[j], height_m)],
                  [(*core[i], 0.0), (*core[j], height_m), (*core[i], height_m)]]
    return [_xyz(*p) for face in faces for p in face]


def scene_update(
    t_ns: int,
    area_m: Sequence[float],
    harvesters: Iterable[Sequence[float]],
    anchors: Iterable[Sequence[float]],
    route: Iterable[Sequence[float]],
    start: Sequence[float],
    obstacles: Iterable[Obstacle] = (),
    others: Sequence[tuple[Iterable[Sequence[float]], Sequence[float]]] = (),
) -> dict:
    """The foxglove.SceneUpdate message that draws the arena, obstacles, harvesters, anchors, route and
    start, and each (route, start) of `others` (a fleet's other robots) beside them."""
    w, h = float(area_m[0]), float(area_m[1])
    wall = _rgba(0.6, 0.6, 0.65, 0.6)
    z_wall = WALL_HEIGHT_M / 2
    floor = {"pose": _pose(w / 2, h / 2, -0.005), "size": _xyz(w, h, 0.01), "color": _rgba(0.2, 0.2, 0.22)}
    walls = [
        {"pose": _pose(w / 2, 0.0, z_wall), "size": _xyz(w, WALL_THICKNESS_M, WALL_HEIGHT_M), "color": wall},
        {"pose": _pose(w / 2, h, z_wall), "size": _xyz(w, WALL_THICKNESS_M, WALL_HEIGHT_M), "color": wall},
        {"pose": _pose(0.0, h / 2, z_wall), "size": _xyz(WALL_THICKNESS_M, h, WALL_HEIGHT_M), "color": wall},
        {"pose": _pose(w, h / 2, z_wall), "size": _xyz(WALL_THICKNESS_M, h, WALL_HEIGHT_M), "color": wall},
    ]
    harvester_xy = [(float(p[0]), float(p[1])) for p in harvesters]
    anchor_xy = [(float(p[0]), float(p[1])) for p in anchors]
    routes = [[(float(p[0]), float(p[1])) for p in r] for r in [route, *(r for r, _ in others)]]
    cylinders = [
        {"pose": _pose(x, y, HARVESTER_HEIGHT_M / 2),
         "size": _xyz(HARVESTER_DIAMETER_M, HARVESTER_DIAMETER_M, HARVESTER_HEIGHT_M),
         "bottom_scale": 1.0, "top_scale": 1.0, "color": _rgba(0.2, 0.8, 0.3)}
        for x, y in harvester_xy
    ]
    spheres = [
        {"pose": _pose(x, y, ANCHOR_DIAMETER_M / 2), "size": _xyz(*(ANCHOR_DIAMETER_M,) * 3),
         "color": _rgba(1.0, 0.6, 0.1)}
        for x, y in anchor_xy
    ]
    lines = [{"type": 0, "pose": _pose(0.0, 0.0, 0.0), "thickness": 0.03, "scale_invariant": False,
              "points": [_xyz(x, y, 0.02) for x, y in route_xy], "color": _rgba(*ROUTE_COLOURS[n % len(ROUTE_COLOURS)]),
              "colors": [], "indices": []} for n, route_xy in enumerate(routes) if len(route_xy) >= 2]
    starts = [(float(p[0]), float(p[1])) for p in [start, *(s for _, s in others)]]
    entities = [
        _entity(t_ns, "arena", cubes=[floor, *walls]),
        _obstacles_entity(t_ns, obstacles),
        _entity(t_ns, "harvesters", cylinders=cylinders,
                texts=[_label(x, y, HARVESTER_HEIGHT_M + 0.1, f"h{i}") for i, (x, y) in enumerate(harvester_xy)]),
        _entity(t_ns, "anchors", spheres=spheres,
                texts=[_label(x, y, ANCHOR_DIAMETER_M + 0.1, f"a{i}") for i, (x, y) in enumerate(anchor_xy)]),
        _entity(t_ns, "route", lines=lines),
        _entity(t_ns, "start", cylinders=[{"pose": _pose(sx, sy, 0.005), "size": _xyz(0.3, 0.3, 0.01),
                                           "bottom_scale": 1.0, "top_scale": 1.0,
                                           "color": _rgba(0.7, 0.3, 0.9, 0.7)} for sx, sy in starts],
                texts=[_label(sx, sy, 0.15, "start" if not others else f"wet{n} start")
                       for n, (sx, sy) in enumerate(starts)]),
    ]
    return {"deletions": [], "entities": entities}
