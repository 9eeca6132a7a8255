"""Where the noncooperative robots start: seeded random poses, spaced out on the floor.

Shared by the scenario loader (a floor that cannot hold the robots is a bad scenario) and the
roster (the poses a round starts from), so both find the same answer.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from planner.errors import BadInputError
from planner.floor import Obstacle

Pose = tuple[float, float, float]

# Noncooperative robots start at least this far from harvesters, walls, each other and the WET robot.
START_GAP_M = 0.6
TRIES = 10000  # random tries per robot before the floor is declared full
_FIRST_BATCH = 1  # tries drawn at once, growing eightfold: most robots are placed at the first try


class NoRoom(BadInputError):
    """No room on the floor for the next noncooperative robot; `placed` robots did fit."""

    def __init__(self, placed: int) -> None:
        self.placed = placed
        super().__init__(f"no room on the floor for noncooperative robot nc{placed}")


def _clear(points: np.ndarray, harvesters: np.ndarray, taken: np.ndarray,
           obstacles: Sequence[Obstacle] = ()) -> np.ndarray:
    """Which points are far enough from every harvester, obstacle and robot placed so far."""
    with np.errstate(over="ignore", invalid="ignore"):  # a floor of 1e308 m: beyond a float is far enough
        ok = _far(points, harvesters, START_GAP_M) & _far(points, taken, 2 * START_GAP_M)
        for body in obstacles:
            ok &= ~(body.distance(points) < START_GAP_M)
        return ok


def _far(points: np.ndarray, others: np.ndarray, gap: float) -> np.ndarray:
    """Which points are farther than `gap` from all of `others`."""
    dx = points[:, 0, None] - others[None, :, 0]
    dy = points[:, 1, None] - others[None, :, 1]
    return np.min(dx * dx + dy * dy, axis=1, initial=np.inf) > gap * gap


def _place_one(rng: np.random.Generator, hi: np.ndarray, harvesters: np.ndarray,
               taken: np.ndarray, obstacles: Sequence[Obstacle]) -> np.ndarray | None:
    """The first of up to TRIES uniform draws that is clear, the generator left just after it; None if none."""
    left, batch = TRIES, _FIRST_BATCH
    while left:
        n = min(batch, left)
        state = rng.bit_generator.state
        points = rng.uniform(START_GAP_M, hi, (n, 2))
        clear = _clear(points, harvesters, taken, obstacles)
        if clear.any():
            first = int(np.argmax(clear))
            if first + 1 < n:
                rng.bit_generator.state = state
                rng.uniform(START_GAP_M, hi, (first + 1, 2))  # consume exactly the tries made, as one by one
            return points[first]
        left, batch = left - n, batch * 8
    return None


def noncooperative_starts(size_m: Sequence[float], wet_starts: Sequence[Sequence[float]], harvesters: np.ndarray,
                          count: int, seed: int, obstacles: Sequence[Obstacle] = ()) -> list[Pose]:
    """Poses of nc0, nc1, ...: uniform at START_GAP_M from walls, obstacles and harvesters, twice that apart;
    NoRoom if full.

    The first n poses are the same whatever the count, so NoRoom(n) means: at most n fit with this seed."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 9999]))
    hi = np.asarray(size_m, float) - START_GAP_M
    taken = [np.asarray(start, float) for start in wet_starts]
    harvesters = np.asarray(harvesters, float).reshape(-1, 2)
    starts: list[Pose] = []
    for placed in range(count):
        p = _place_one(rng, hi, harvesters, np.array(taken), obstacles) if np.all(hi > START_GAP_M) else None
        if p is None:
            raise NoRoom(placed)
        taken.append(p)
        starts.append((float(p[0]), float(p[1]), float(rng.uniform(-math.pi, math.pi))))
    return starts


def fleet_starts(size_m: Sequence[float], given: Sequence[Sequence[float]], count: int, harvesters: np.ndarray,
                 obstacles: Sequence[Obstacle] = (), step_m: float = 0.1) -> list[tuple[float, float]]:
    """`count` WET robots' starts: the first `count` given ones, and where fewer are given, more spread
    along the walls (START_GAP_M in from them): each the point of that inner border farthest from the
    starts chosen so far, clear of harvesters and obstacles as a noncooperative robot's start is.
    Deterministic: the same floor gives the same starts. NoRoom if the border holds no more."""
    chosen = [(float(x), float(y)) for x, y in list(given)[:count]]
    border = _border(size_m, START_GAP_M, step_m)
    harvesters = np.asarray(harvesters, float).reshape(-1, 2)
    while len(chosen) < count:
        taken = np.array(chosen, float).reshape(-1, 2)
        ok = _clear(border, harvesters, taken, obstacles)
        if not ok.any():
            raise NoRoom(len(chosen))
        gap = np.min(np.linalg.norm(border[:, None, :] - taken[None, :, :], axis=-1), axis=1, initial=np.inf)
        best = int(np.argmax(np.where(ok, gap, -np.inf)))
        chosen.append((round(float(border[best, 0]), 3), round(float(border[best, 1]), 3)))
    return chosen


def _border(size_m: Sequence[float], inset: float, step_m: float) -> np.ndarray:
    """Points every `step_m` along the rectangle `inset` in from the walls, counter-clockwise from (inset, inset)."""
    w, h = float(size_m[0]) - inset, float(size_m[1]) - inset
    corners = np.array([[inset, inset], [w, inset], [w, h], [inset, h], [inset, inset]])
    points = [np.linspace(a, b, max(2, math.ceil(np.linalg.norm(b - a) / step_m)), endpoint=False)
              for a, b in zip(corners[:-1], corners[1:], strict=True)]
    return np.vstack(points)
