"""The planner's input: a plain description of one charging mission."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from planner.floor import FloorMap, Obstacle
from planner.models import EnergyModel, MotionModel


@dataclass(frozen=True)
class SearchBudget:
    """How hard the joint local search works; counted in iterations so a seed fixes the plan."""

    kicks: int = 8
    moves_per_pass: int = 4
    time_limit_s: float | None = None
    # Processes that plan a large floor's regions side by side (planner/decompose.py): the same plan
    # with any number. 1 by default: worker processes re-import a script's __main__, so a library
    # caller opts in (a script then needs its `if __name__ == "__main__":`); the CLI uses every core.
    workers: int = 1


@dataclass(frozen=True)
class Problem:
    """Harvesters to charge, the robot that charges them and the models the plan believes."""

    name: str
    harvesters: np.ndarray  # (K, 2)
    requirement_j: np.ndarray  # (K,)
    start: np.ndarray  # (2,)
    area_m: tuple[float, float]
    energy: EnergyModel  # its codebook is the full one; planning narrows it by beam_margin_deg
    motion: MotionModel
    beam_margin_deg: float = 5.0
    min_anchor_clearance_m: float = 0.35
    wall_clearance_m: float = 0.3
    dbscan_eps_m: tuple[float, ...] = (0.6, 1.0, 1.5, 2.2, 3.0)
    grid_spacing_m: float = 0.5
    seed: int = 1
    budget: SearchBudget = field(default_factory=SearchBudget)
    motion_power_w: float = 9.3
    uav_speed_mps: float = 5.0
    uav_power_w: float = 100.0
    obstacles: tuple[Obstacle, ...] = ()
    robot_radius_m: float = 0.18
    end: np.ndarray | None = None  # (2,): where the route ends; None: back at the start

    @property
    def home(self) -> np.ndarray:
        """Where the route ends: `end`, or the start."""
        return np.asarray(self.start if self.end is None else self.end, float)

    def floor_map(self) -> FloorMap:
        """The obstacles for the WET robot's centre: clear by its radius plus wall_clearance_m."""
        return FloorMap(self.area_m, self.obstacles, self.robot_radius_m + self.wall_clearance_m,
                        self.wall_clearance_m)

    @property
    def planning_energy(self) -> EnergyModel:
        """The energy model with beams narrowed by the margin: what every plan is made with."""
        e = self.energy
        return replace(e, codebook=e.codebook.narrowed(self.beam_margin_deg))

    def anchor_is_allowed(self, points: np.ndarray) -> np.ndarray:
        """Whether each point is inside the walls' clearance and far enough from every harvester."""
        pts = np.asarray(points, float).reshape(-1, 2)
        w = self.wall_clearance_m
        inside = np.all((pts >= w - 1e-9) & (pts <= np.asarray(self.area_m) - w + 1e-9), axis=1)
        d = np.linalg.norm(pts[:, None, :] - self.harvesters[None, :, :], axis=-1)
        ok = inside & np.all(d >= self.min_anchor_clearance_m - 1e-9, axis=1)
        if self.obstacles:
            floor = self.motion.floor or self.floor_map()
            ok &= floor.free(pts)
        return ok
