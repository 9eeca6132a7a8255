"""Every planning scheme behind one name, as `wetbed plan --scheme` offers them."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from planner.plan import Plan
    from planner.problem import Problem

SCHEMES = ("joint", "sequential", "visit-each", "fixed", "exact", "uav")


def plan_scheme(problem: Problem, scheme: str) -> Plan:
    """The plan of one named scheme."""
    # Imported here so that `SCHEMES` costs nothing: robot processes parse the same command line.
    from planner.anchors import candidate_anchors, exact_candidates
    from planner.baselines import plan_fixed, plan_sequential, plan_uav, plan_visit_each
    from planner.exact import solve_exact
    from planner.joint import plan_joint

    if scheme == "joint":
        return plan_joint(problem)
    if scheme == "sequential":
        return plan_sequential(problem)
    if scheme == "visit-each":
        return plan_visit_each(problem)
    if scheme == "fixed":
        return plan_fixed(problem)
    if scheme == "exact":
        return solve_exact(problem, exact_candidates(candidate_anchors(problem)))
    if scheme == "uav":
        return plan_uav(problem, plan_joint(problem))
    raise ValueError(f"unknown scheme {scheme!r}; expected one of {', '.join(SCHEMES)}")
