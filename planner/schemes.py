"""Every planning scheme behind one name: the built-in ones, installed entry points, and plug-ins by reference."""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING

from planner.plugins import PluginError, load_reference

if TYPE_CHECKING:
    from planner.plan import Plan
    from planner.problem import Problem

SchemeFunction = Callable[..., "Plan"]  # (problem: Problem, *, seed: int) -> Plan

BUILTIN = {
    "joint": "K-Chebyshev DBSCAN candidates, then anchor selection by iterated local search (default)",
    "sequential": "the conventional pipeline: k-means anchors, visit every one, route, then dwell",
    "visit-each": "stop beside every harvester",
    "fixed": "the transmitter never leaves the start",
    "exact": "the MILP of problem P over the K-Chebyshev candidates (small instances)",
    "uav": "the joint plan's route and dwell flown at the UAV's speed (perfect case only)",
}
SCHEMES = tuple(BUILTIN)
ENTRY_POINT_GROUP = "wetbed.schemes"


@dataclass(frozen=True)
class SchemeInfo:
    """One scheme `wetbed plan --list-schemes` shows: its name, where it comes from, what it does."""

    name: str
    origin: str  # "built-in", or the distribution an entry point comes from
    description: str


def _builtin(name: str, problem: Problem) -> Plan:
    # Imported here so that naming schemes costs nothing: robot processes parse the same command line.
    from planner.anchors import candidate_anchors, exact_candidates
    from planner.baselines import plan_fixed, plan_sequential, plan_uav, plan_visit_each
    from planner.exact import solve_exact
    from planner.joint import plan_joint

    if name == "joint":
        return plan_joint(problem)
    if name == "sequential":
        return plan_sequential(problem)
    if name == "visit-each":
        return plan_visit_each(problem)
    if name == "fixed":
        return plan_fixed(problem)
    if name == "exact":
        return solve_exact(problem, exact_candidates(candidate_anchors(problem)))
    return plan_uav(problem, plan_joint(problem))


def _entry_points() -> dict[str, metadata.EntryPoint]:
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def list_schemes() -> list[SchemeInfo]:
    """The built-in schemes, then every installed one (entry-point group `wetbed.schemes`)."""
    out = [SchemeInfo(name, "built-in", text) for name, text in BUILTIN.items()]
    for name, ep in sorted(_entry_points().items()):
        dist = ep.dist.name if ep.dist is not None else "?"
        out.append(SchemeInfo(name, dist, ep.value))
    return out


def resolve_scheme(name: str, *, base_dir: str | Path = ".") -> SchemeFunction:
    """The function behind a scheme name: built-in, entry point, or `module:function` / `file.py:function`."""
    if name in BUILTIN:
        return lambda problem, *, seed: _builtin(name, problem)
    points = _entry_points()
    if name in points:
        try:
            function = points[name].load()
        except (ImportError, AttributeError) as err:
            raise PluginError(f"scheme {name!r} (entry point {points[name].value}): {err}") from None
    elif ":" in name:
        function = load_reference(name, base_dir=base_dir)
    else:
        raise PluginError(f"unknown scheme {name!r}; expected one of {', '.join(SCHEMES)}, an installed "
                          f"scheme (wetbed plan --list-schemes), or 'module:function' / 'file.py:function'")
    check_scheme_function(name, function)
    return function


def check_scheme_function(name: str, function: object) -> None:
    """A PluginError unless `function` can be called as (problem, *, seed=...)."""
    if not callable(function):
        raise PluginError(f"scheme {name!r}: {function!r} is not callable")
    try:
        inspect.signature(function).bind(None, seed=0)
    except TypeError as err:
        raise PluginError(f"scheme {name!r}: expected a function (problem, *, seed) -> Plan; {err}") from None
    except ValueError:
        pass  # no signature to read (a builtin): let the call tell


def plan_scheme(name: str, problem: Problem, *, seed: int | None = None, base_dir: str | Path = ".") -> Plan:
    """The plan of one named scheme for `problem`, with its seed replaced by `seed` when given."""
    from planner.plan import Plan

    function = resolve_scheme(name, base_dir=base_dir)
    if seed is not None:
        problem = dataclasses.replace(problem, seed=seed)
    plan = function(problem, seed=problem.seed)
    if not isinstance(plan, Plan):
        raise PluginError(f"scheme {name!r} returned {type(plan).__name__}, not a planner.Plan")
    if problem.obstacles and not plan.paths:
        # A plug-in's plan without paths on a floor with obstacles: each leg's shortest path round them.
        from planner.plan import route_paths

        plan = dataclasses.replace(plan, paths=route_paths(problem.motion, plan.start, plan.anchors))
    # A plug-in building on a built-in scheme returns that scheme's plan: the plan says who made it.
    return plan if plan.scheme == name else dataclasses.replace(plan, scheme=name)
