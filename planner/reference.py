"""A reference to measure the joint plan against: long local search over a fine grid of anchors."""

from __future__ import annotations

import dataclasses

import numpy as np

from planner.anchors import Candidates
from planner.joint import plan_joint
from planner.plan import Plan
from planner.problem import Problem


def grid_candidates(problem: Problem, spacing_m: float = 0.5) -> Candidates:
    """Every allowed point of a square grid; the search starts from the grid point nearest each harvester."""
    w = problem.wall_clearance_m
    xs = np.arange(w, problem.area_m[0] - w + 1e-9, spacing_m)
    ys = np.arange(w, problem.area_m[1] - w + 1e-9, spacing_m)
    points = np.array([(x, y) for x in xs for y in ys])
    points = points[problem.anchor_is_allowed(points)]
    d = np.linalg.norm(problem.harvesters[:, None, :] - points[None, :, :], axis=-1)
    start = tuple(sorted({int(i) for i in np.argmin(d, axis=1)}))
    return Candidates(points, ("grid",) * len(points), (start,))


def plan_grid_reference(problem: Problem, *, spacing_m: float = 0.5, kicks: int = 200,
                        time_limit_s: float | None = None) -> Plan:
    """Selection-only local search (add, drop, swap, kicks) over a grid of candidate anchors."""
    budget = dataclasses.replace(problem.budget, kicks=kicks, moves_per_pass=8, time_limit_s=time_limit_s)
    plan = plan_joint(dataclasses.replace(problem, budget=budget), grid_candidates(problem, spacing_m),
                      relocate=False)
    return dataclasses.replace(plan, scheme="grid-reference")
