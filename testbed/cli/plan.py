"""`wetbed plan`: global planning only (the perfect case): print, save and draw a plan."""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING

from planner.errors import BadInputError
from testbed.cli.common import (
    EXIT_OK,
    SCHEME_FORMS,
    Subparsers,
    check_fleet_scheme,
    check_scheme,
    fleet_plan_for,
    plan_for,
    scenario_arg,
    scheme_arg,
    seed_arg,
    write_json,
)

if TYPE_CHECKING:
    from planner.fleet_plan import FleetPlan
    from planner.plan import Plan
    from planner.problem import Problem

SCHEME_HELP = ("joint (default): K-Chebyshev DBSCAN candidates + local search; sequential: k-means anchors, "
               "visit all; visit-each: stop beside every harvester; fixed: never leave the start; exact: "
               "the MILP of problem P over the K-Chebyshev candidates (small instances); uav: the joint plan "
               f"flown at the UAV's speed; or {SCHEME_FORMS}. For a fleet (wet_robot.starts): joint plans the "
               "robots together, split gives each robot one balanced k-means region planned alone with joint, "
               "single sends the first robot alone; any other scheme plans each robot's region with it")


def configure(commands: Subparsers, name: str) -> argparse.ArgumentParser:
    """The `plan` subparser."""
    parser = commands.add_parser(
        name, help="global planning only (the perfect case): print, save and draw a plan",
        description="Plan the WET robot's mission: which anchors to stop at, in which order, "
                    "which beams to use there and for how long, so that every harvester gets "
                    "its energy in the least mission time (motion + charging), under the "
                    "planner's models. Prints a summary table.",
        parents=[scenario_arg(optional=True), scheme_arg(SCHEME_HELP), seed_arg()])
    parser.add_argument("--out", metavar="PLAN.json",
                        help="write the plan (wetbed.plan/1 JSON; a fleet's, wet_robot.starts, wetbed.plan/2)")
    parser.add_argument("--plot", metavar="ROUTE.png", help="draw the route figure")
    parser.add_argument("--time-limit", type=_seconds, metavar="S",
                        help="anytime planning: search for S seconds and print the best plan found by then "
                             "(never a worse one with more time; the scenario's [planner] time_limit_s "
                             "otherwise; without either, the search's iteration budget decides, the same "
                             "plan every run)")
    parser.add_argument("--list-schemes", action="store_true",
                        help="list the built-in and installed schemes, with where each comes from (no "
                             "SCENARIO needed)")
    return parser


def handle(args: argparse.Namespace) -> int:
    """Plan, print the summary, write what was asked."""
    if args.list_schemes:
        print(scheme_list())
        return EXIT_OK
    if args.scenario is None:
        raise BadInputError("plan needs a SCENARIO (or --list-schemes)")
    from planner.plan import plan_to_json
    from testbed.config.scenario import load

    check_scheme(args.scheme, testbed=False)
    scenario = load(args.scenario)
    check_fleet_scheme(scenario, args.scheme)
    problem = scenario.problem()
    if args.seed is not None:
        problem = dataclasses.replace(problem, seed=args.seed)
    if args.time_limit is not None:
        problem = dataclasses.replace(problem, budget=dataclasses.replace(problem.budget, time_limit_s=args.time_limit))
    if len(scenario.wet_robot.homes) > 1:
        from planner.fleet_plan import fleet_to_json

        fleet = fleet_plan_for(scenario, problem, args.scheme)

        def draw_fleet(path: str) -> None:
            from testbed.viz.figures import plot_fleet  # matplotlib only when a figure is asked for

            plot_fleet(problem, fleet, path, title=f"{scenario.name}: {fleet.scheme}")

        return _emit(args, fleet_summary(problem, fleet), fleet_to_json(fleet, scenario.name), draw_fleet)
    plan = plan_for(scenario, problem, args.scheme)

    def draw(path: str) -> None:
        from testbed.viz.figures import plot_plan

        plot_plan(problem, plan, path, title=f"{scenario.name}: {plan.scheme}")

    return _emit(args, summary(problem, plan), plan_to_json(plan, scenario.name), draw)


def _emit(args: argparse.Namespace, table: str, document: dict, draw: Callable[[str], object]) -> int:
    """Print the plan's table, write its JSON (--out) and its figure (--plot)."""
    print(table)
    if args.out:
        write_json(args.out, document)
        print(f"plan written to {args.out}")
    if args.plot:
        draw(args.plot)
        print(f"route figure written to {args.plot}")
    return EXIT_OK


def fleet_summary(problem: Problem, plan: FleetPlan) -> str:
    """A short table of a fleet plan: one row per robot, then the makespan and the fleet's energy."""
    import numpy as np

    margin = float(np.min(plan.energy_j / problem.requirement_j)) - 1.0
    margin = 0.0 if abs(margin) < 5e-5 else margin
    spent = problem.motion_power_w * plan.robots_total_s
    lines = [f"{problem.name}: scheme {plan.scheme}, {len(plan.tours)} WET robots, {len(problem.harvesters)} harvesters",
             f"  {'robot':>5}  {'stops':>5}  {'motion s':>9}  {'charging s':>10}  {'total s':>8}"]
    for robot, tour in zip(plan.robots, plan.tours, strict=True):
        lines.append(f"  {robot:>5}  {len(tour.anchors):>5}  {tour.motion_s:>9.2f}  {tour.charging_s:>10.2f}  "
                     f"{tour.total_s:>8.2f}")
    lines.append(f"  makespan {plan.makespan_s:.2f} s, energy {spent:.0f} J (every robot's mission at "
                 f"{problem.motion_power_w:g} W), min margin {margin:+.2%}, solve {plan.solve_s:.2f} s")
    return "\n".join(lines)


def _seconds(text: str) -> float:
    """A positive number of seconds; argparse makes anything else a usage error (exit 2)."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text!r}")
    return value


def scheme_list() -> str:
    """Every built-in and installed scheme: name, origin and description, one a line."""
    from planner.schemes import list_schemes

    schemes = list_schemes()
    width = max(len(s.name) for s in schemes)
    origin = max(len(s.origin) for s in schemes)
    lines = [f"  {s.name:<{width}}  {s.origin:<{origin}}  {s.description}" for s in schemes]
    return "\n".join([f"  {'scheme':<{width}}  {'origin':<{origin}}  description", *lines,
                      f"Any other --scheme is {SCHEME_FORMS}."])


def summary(problem: Problem, plan: Plan) -> str:
    """A short human-readable table of one plan."""
    import numpy as np

    from planner.baselines import mission_energy_j

    margin = np.min(plan.energy_j / problem.requirement_j) - 1.0
    margin = 0.0 if abs(margin) < 5e-5 else margin  # solver tolerance, not a shortfall
    title = f"{problem.name}: scheme {plan.scheme}, {len(plan.anchors)} stops, {len(problem.harvesters)} harvesters"
    lines = [title, f"  {'stop':>4}  {'anchor (m)':>14}  dwell per beam (s)"]
    for i, (anchor, dwell) in enumerate(zip(plan.anchors, plan.dwell_s, strict=True)):
        beams = ", ".join(f"beam {n}: {s:.1f}" for n, s in enumerate(dwell) if s > 0)
        lines.append(f"  {i + 1:>4}  ({anchor[0]:5.2f}, {anchor[1]:5.2f})  {beams}")
    header = ["stops", "motion s", "charging s", "total s", "energy J", "min margin", "solve s"]
    values = [f"{len(plan.anchors)}", f"{plan.motion_s:.2f}", f"{plan.charging_s:.2f}",
              f"{plan.total_s:.2f}", f"{mission_energy_j(problem, plan):.0f}", f"{margin:+.2%}",
              f"{plan.solve_s:.2f}"]
    widths = [max(len(h), len(v)) for h, v in zip(header, values, strict=True)]
    lines.append("  " + "  ".join(h.rjust(w) for h, w in zip(header, widths, strict=True)))
    lines.append("  " + "  ".join(v.rjust(w) for v, w in zip(values, widths, strict=True)))
    return "\n".join(lines)
