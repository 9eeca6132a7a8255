"""References to measure the joint plan against: long local searches over a fine grid of anchors."""

from __future__ import annotations

import dataclasses

import numpy as np

from planner.anchors import Candidates, candidate_anchors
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


def long_candidates(problem: Problem, spacing_m: float = 0.5) -> Candidates:
    """The joint scheme's own candidates and every allowed point of a square grid, its starts kept."""
    own, grid = candidate_anchors(problem), grid_candidates(problem, spacing_m)
    return Candidates(np.vstack([own.points, grid.points]), own.kinds + grid.kinds,
                      own.initial + tuple(tuple(len(own.points) + i for i in init) for init in grid.initial))


def plan_long_reference(problem: Problem, *, factor: int = 10, spacing_m: float = 0.5) -> Plan:
    """The joint search given `factor` times its kicks and moves per pass, with relocation, over its own
    candidates and a grid: what the default budget is measured against."""
    budget = dataclasses.replace(problem.budget, kicks=problem.budget.kicks * factor,
                                 moves_per_pass=problem.budget.moves_per_pass * factor, time_limit_s=None)
    plan = plan_joint(dataclasses.replace(problem, budget=budget), long_candidates(problem, spacing_m))
    return dataclasses.replace(plan, scheme="long-reference")
