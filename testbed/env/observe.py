"""What a learning robot sees, as one fixed-length vector (pure functions of the world's state)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

NEIGHBOURS = 4  # the other robots a robot sees, nearest first (zeros where fewer are within range)
RANGE_M = 5.0  # a neighbour farther than this is not seen


@dataclass(frozen=True)
class Layout:
    """The observation's size and scales on one floor: its fields are, in order, own pose (x / w, y / h,
    cos yaw, sin yaw), own speed (v / v_max), simulated time (t / max_round_s), the way home (dx, dy over
    the floor's diagonal), NEIGHBOURS x (dx, dy over RANGE_M, seen), and per harvester (dx, dy over the
    diagonal, energy over the requirement, at most 2)."""

    size_m: tuple[float, float]
    harvesters: np.ndarray  # (H, 2)
    max_speed_mps: float
    max_round_s: float

    @property
    def length(self) -> int:
        """The vector's length."""
        return 9 + 3 * NEIGHBOURS + 3 * len(self.harvesters)

    @property
    def diagonal_m(self) -> float:
        """The floor's diagonal."""
        return math.hypot(*self.size_m)


def observation(layout: Layout, pose: tuple[float, float, float], speed_mps: float, t_s: float,
                home: tuple[float, float], others: list[tuple[float, float]], energy_fraction: np.ndarray) -> np.ndarray:
    """The observation vector (float32, every entry within [-2, 2])."""
    x, y, yaw = pose
    w, h = layout.size_m
    diag = layout.diagonal_m
    own = [x / w, y / h, math.cos(yaw), math.sin(yaw), speed_mps / layout.max_speed_mps,
           min(t_s / layout.max_round_s, 1.0), (home[0] - x) / diag, (home[1] - y) / diag, 1.0]
    near = sorted((math.hypot(ox - x, oy - y), ox - x, oy - y) for ox, oy in others)
    seen: list[float] = []
    for d, dx, dy in near[:NEIGHBOURS]:
        seen += [dx / RANGE_M, dy / RANGE_M, 1.0] if d <= RANGE_M else [0.0, 0.0, 0.0]
    seen += [0.0] * (3 * NEIGHBOURS - len(seen))
    rel = (layout.harvesters - np.array([x, y])) / diag
    fields = np.column_stack([rel, np.minimum(energy_fraction, 2.0)]).ravel()
    return np.clip(np.concatenate([own, seen, fields]).astype(np.float32), -2.0, 2.0)
