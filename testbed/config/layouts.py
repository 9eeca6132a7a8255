"""Scenario generator: floor layouts (uniform, clustered, warehouse, office) as scenario files.

`generate(layout, harvesters, ...)` returns the TOML text of a scenario: the same arguments give the
same bytes. Harvesters are kept apart (HARVESTER_GAP_M), off the obstacles and the WET robot's start,
and reachable: each has a free anchor point within CHARGE_REACH_M that the WET robot's start has a
path to (planner.floor's metric, with the planner's clearances). A layout that cannot place them
raises LayoutError. The file loads, plans and runs like any scenario (tests/test_layouts.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from planner import floor
from planner.errors import BadInputError
from planner.problem import Problem
from testbed.config.bodies import HARVESTER_RADIUS_M, ROBOT_RADIUS_M
from testbed.config.scenario import to_toml

LAYOUTS = ("uniform", "clustered", "warehouse", "office")
HARVESTER_GAP_M = 0.3  # least distance between two harvesters' centres
CHARGE_REACH_M = 1.5  # a harvester needs a free anchor point at most this far away
WALL_M = 0.1  # office walls: thickness
DOOR_M = 1.4  # office doors: width (the robot's path keeps 0.48 m from each jamb)
SHELF_DEPTH_M = 0.6
AISLE_M = 2.2
START = (0.6, 0.6)
_TRIES = 200  # draws per harvester before the layout is declared full


class LayoutError(BadInputError):
    """The layout cannot hold what was asked (too many harvesters or robots for the floor)."""


@dataclass(frozen=True)
class Floor:
    """A generated floor: its size, obstacles (as [[obstacles]] tables) and where harvesters may go."""

    size_m: tuple[float, float]
    obstacles: tuple[dict[str, Any], ...]
    # Draws a candidate harvester position.
    sample: Callable[[np.random.Generator], np.ndarray]
    comment: str


def _box(center: tuple[float, float], size: tuple[float, float], height_m: float = 1.0) -> dict[str, Any]:
    """A box table whose written sides are its sides rounded to the millimetre (no side rounds past a wall)."""
    x0, x1 = round(center[0] - size[0] / 2.0, 3), round(center[0] + size[0] / 2.0, 3)
    y0, y1 = round(center[1] - size[1] / 2.0, 3), round(center[1] + size[1] / 2.0, 3)
    return {"kind": "box", "center": [round((x0 + x1) / 2.0, 4), round((y0 + y1) / 2.0, 4)],
            "size_m": [round(x1 - x0, 3), round(y1 - y0, 3)], "height_m": height_m}


def _uniform(size: tuple[float, float], n: int) -> Floor:
    w, h = size

    def sample(rng: np.random.Generator) -> np.ndarray:
        return rng.uniform([0.3, 0.3], [w - 0.3, h - 0.3])
    return Floor(size, (), sample, f"{n} harvesters spread uniformly over an empty floor")


def _clustered(size: tuple[float, float], n: int, rng: np.random.Generator) -> Floor:
    w, h = size
    centres = rng.uniform([1.0, 1.0], [w - 1.0, h - 1.0], (max(1, n // 4), 2))

    def sample(r: np.random.Generator) -> np.ndarray:
        return centres[r.integers(len(centres))] + r.normal(0.0, 0.5, 2)
    return Floor(size, (), sample, f"{n} harvesters in {len(centres)} clusters of about 4 on an empty floor")


def _warehouse(size: tuple[float, float], n: int) -> Floor:
    """Rows of shelves along x with aisles between them and cross aisles at both ends; harvesters on
    the shelves' long faces."""
    w, h = size
    rows = int((h - AISLE_M) // (SHELF_DEPTH_M + AISLE_M))
    if rows < 1 or w < 8.0:
        raise LayoutError(f"a warehouse needs a floor of at least 8 m x {AISLE_M * 2 + SHELF_DEPTH_M:g} m")
    pitch = SHELF_DEPTH_M + AISLE_M
    first = (h - rows * pitch + AISLE_M) / 2.0 + SHELF_DEPTH_M / 2.0
    ys = [first + i * pitch for i in range(rows)]
    end = 2.0  # cross aisles at both ends
    # Long floors get a middle cross aisle as well.
    segments = [(end, w - end)] if w < 16.0 else [(end, w / 2.0 - AISLE_M / 2.0), (w / 2.0 + AISLE_M / 2.0, w - end)]
    shelves = tuple(_box(((a + b) / 2.0, y), (b - a, SHELF_DEPTH_M)) for y in ys for a, b in segments)
    faces = [(a, b, y + s * (SHELF_DEPTH_M / 2.0 + HARVESTER_RADIUS_M + 0.01)) for y in ys
             for a, b in segments for s in (-1.0, 1.0)]

    def sample(rng: np.random.Generator) -> np.ndarray:
        a, b, y = faces[rng.integers(len(faces))]
        return np.array([rng.uniform(a + 0.2, b - 0.2), y])
    return Floor(size, shelves, sample,
                 f"{rows} rows of shelves ({len(shelves)} shelves, {SHELF_DEPTH_M:g} m deep) with "
                 f"{AISLE_M:g} m aisles; {n} harvesters on the shelves' faces")


def _office(size: tuple[float, float], n: int) -> Floor:
    """A corridor along x through the middle, rooms on both sides, each with a door onto the corridor."""
    w, h = size
    corridor = 2.2
    room_w = 4.0
    rooms = int(w // room_w)
    if rooms < 1 or h < corridor + 2 * 2.5:
        raise LayoutError("an office needs a floor of at least 4 m x 7.2 m")
    room_w = w / rooms
    low, high = (h - corridor) / 2.0, (h + corridor) / 2.0
    walls: list[dict[str, Any]] = []
    for y in (low, high):  # corridor walls, a door in each room's stretch
        for i in range(rooms):
            a, b = i * room_w, (i + 1) * room_w
            door = (a + b) / 2.0
            for lo, hi in ((a, door - DOOR_M / 2.0), (door + DOOR_M / 2.0, b)):
                walls.append(_box(((lo + hi) / 2.0, y), (hi - lo, WALL_M)))
    for i in range(1, rooms):  # walls between rooms, both sides
        x = i * room_w
        walls.append(_box((x, low / 2.0), (WALL_M, low)))
        walls.append(_box((x, (high + h) / 2.0), (WALL_M, h - high)))
    margin = 0.3

    def sample(rng: np.random.Generator) -> np.ndarray:
        if rng.uniform() < 0.2:  # some in the corridor
            return rng.uniform([margin, low + margin], [w - margin, high - margin])
        i = rng.integers(rooms)
        lo_y, hi_y = (margin, low - margin) if rng.uniform() < 0.5 else (high + margin, h - margin)
        return rng.uniform([i * room_w + margin, lo_y], [(i + 1) * room_w - margin, hi_y])
    return Floor(size, tuple(walls), sample,
                 f"an office: {2 * rooms} rooms of {room_w:g} m either side of a {corridor:g} m corridor, "
                 f"{DOOR_M:g} m doors; {n} harvesters in the rooms and the corridor")


def _default_size(layout: str, harvesters: int) -> tuple[float, float]:
    """paper20's density (0.2 harvesters per square metre), at least a layout's smallest floor."""
    side = max(4.0, math.sqrt(harvesters / 0.2))
    if layout == "warehouse":
        return (max(10.0, round(side * 1.2, 1)), max(8.6, round(side / 1.2, 1)))
    if layout == "office":
        return (max(8.0, round(side, 1)), max(8.0, round(side, 1)))
    return (round(side, 1), round(side, 1))


def _problem(size: tuple[float, float], obstacles: tuple[floor.Obstacle, ...]) -> floor.FloorMap:
    """The planner's map of the floor with its default clearances."""
    clearance = float(Problem.wall_clearance_m)
    return floor.FloorMap(size, obstacles, ROBOT_RADIUS_M + clearance, clearance)


def _place(plan: Floor, count: int, rng: np.random.Generator) -> np.ndarray:
    """`count` harvesters drawn from the layout, each apart, off obstacles and the start, reachable."""
    bodies = tuple(floor.box(o["center"], o["size_m"]) for o in plan.obstacles)
    fmap = _problem(plan.size_m, bodies)
    ring = np.array([[math.cos(a), math.sin(a)] for a in np.linspace(0.0, 2 * math.pi, 24, endpoint=False)])
    reach = np.concatenate([r * ring for r in (0.45, 0.8, 1.2, CHARGE_REACH_M)])
    start = np.array([START])
    w, h = plan.size_m
    placed: list[np.ndarray] = []
    for k in range(count):
        for _ in range(_TRIES):
            p = np.round(plan.sample(rng), 3)
            if not (HARVESTER_RADIUS_M <= p[0] <= w - HARVESTER_RADIUS_M
                    and HARVESTER_RADIUS_M <= p[1] <= h - HARVESTER_RADIUS_M):
                continue
            if placed and np.min(np.linalg.norm(np.array(placed) - p, axis=1)) < HARVESTER_GAP_M:
                continue
            if math.dist(p, START) < ROBOT_RADIUS_M + HARVESTER_RADIUS_M + 0.3:
                continue
            if bodies and min(float(b.distance(p[None])[0]) for b in bodies) < HARVESTER_RADIUS_M:
                continue
            anchors = p + reach
            inside = np.all((anchors >= fmap.wall_m) & (anchors <= np.array([w, h]) - fmap.wall_m), axis=1)
            anchors = anchors[inside & fmap.free(anchors)]
            # One reachable anchor is enough: asked a few at a time (each new point's paths cost).
            if any(np.isfinite(fmap.lengths(start, anchors[i:i + 4])).any() for i in range(0, len(anchors), 4)):
                placed.append(p)
                break
        else:
            raise LayoutError(f"no room for harvester {k} of {count} on this floor: give a larger --size")
    return np.array(placed)


def generate(layout: str, harvesters: int, *, noncooperative: int = 0, size_m: tuple[float, float] | None = None,
             seed: int = 1) -> str:
    """A scenario file's text: the layout with `harvesters` harvesters and `noncooperative` robots."""
    if layout not in LAYOUTS:
        raise LayoutError(f"unknown layout {layout!r}; expected one of {', '.join(LAYOUTS)}")
    if harvesters < 1:
        raise LayoutError(f"--harvesters: expected at least 1, got {harvesters}")
    if noncooperative < 0:
        raise LayoutError(f"--noncooperative: expected at least 0, got {noncooperative}")
    size = tuple(float(v) for v in size_m) if size_m else _default_size(layout, harvesters)
    if len(size) != 2 or min(size) < 2.0:
        raise LayoutError(f"--size: expected a width and a height of at least 2 m, got {list(size)}")
    rng = np.random.default_rng(np.random.SeedSequence([seed, LAYOUTS.index(layout), harvesters]))
    w, h = size[0], size[1]
    plan = {"uniform": lambda: _uniform((w, h), harvesters),
            "clustered": lambda: _clustered((w, h), harvesters, rng),
            "warehouse": lambda: _warehouse((w, h), harvesters),
            "office": lambda: _office((w, h), harvesters)}[layout]()
    points = _place(plan, harvesters, rng)
    data: dict[str, Any] = {
        "name": f"{layout}{harvesters}",
        "seed": seed,
        "area": {"size_m": [w, h]},
        "wet_robot": {"start": list(START)},
        "harvesters": {"positions": points.tolist()},
        "noncooperative": {"count": noncooperative},
    }
    if plan.obstacles:
        data["obstacles"] = list(plan.obstacles)
    header = (f"# Generated: wetbed generate {layout} --harvesters {harvesters} --noncooperative {noncooperative} "
              f"--size {w:g} {h:g} --seed {seed}\n# {plan.comment}; {noncooperative} noncooperative robots.\n")
    return header + to_toml(data)
