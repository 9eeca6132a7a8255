"""The `wetbed` command line (also `python -m testbed`)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from planner.allocation import UnreachableHarvesterError
from planner.baselines import BeyondReachError, mission_energy_j
from planner.plan import Plan, plan_to_json
from planner.problem import Problem
from planner.schemes import SCHEMES, plan_scheme
from testbed.scenario import Scenario, ScenarioError, load

EXIT_OK, EXIT_FAULT, EXIT_BAD_INPUT = 0, 1, 2

DESCRIPTION = """\
wetbed: an emulator of a multi-robot testbed for robotic wireless energy transfer.

A WET robot carrying a directional RF transmitter charges energy harvesters on a floor while
other robots move around it. `wetbed plan` computes its charging policy (anchors, visiting
order, beam and dwell time at each anchor) from a TOML scenario.
"""


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="wetbed", description=DESCRIPTION,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    plan = commands.add_parser(
        "plan", help="global planning only (the perfect case): print, save and draw a plan",
        description="Plan the WET robot's mission: which anchors to stop at, in which order, "
                    "which beams to use there and for how long, so that every harvester gets "
                    "its energy in the least mission time (motion + charging), under the "
                    "planner's models. Prints a summary table.")
    plan.add_argument("scenario", metavar="SCENARIO", help="scenario TOML file (see CONTRACTS.md)")
    plan.add_argument("--scheme", choices=SCHEMES, default="joint",
                      help="joint (default): K-Chebyshev DBSCAN candidates + local search; "
                           "sequential: k-means anchors, visit all; visit-each: stop beside "
                           "every harvester; fixed: never leave the start; exact: the MILP of "
                           "problem P over the K-Chebyshev candidates (small instances); uav: "
                           "the joint plan flown at the UAV's speed")
    plan.add_argument("--seed", type=int, help="override the scenario's seed")
    plan.add_argument("--out", metavar="PLAN.json", help="write the plan (wetbed.plan/1 JSON)")
    plan.add_argument("--plot", metavar="ROUTE.png", help="draw the route figure")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    args = _parser().parse_args(argv)
    try:
        scenario = load(args.scenario)
    except ScenarioError as err:
        print(f"wetbed: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.command == "plan":
        return _plan(scenario, args)
    return EXIT_FAULT


def _plan(scenario: Scenario, args: argparse.Namespace) -> int:
    problem = scenario.problem()
    if args.seed is not None:
        problem = dataclasses.replace(problem, seed=args.seed)
    try:
        plan = plan_scheme(problem, args.scheme)
    except BeyondReachError as err:
        print(f"wetbed: {scenario.path}: scheme {args.scheme}: {err}", file=sys.stderr)
        return EXIT_FAULT
    except UnreachableHarvesterError as err:
        print(f"wetbed: {scenario.path}: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(summary(problem, plan))
    if args.out:
        _write_json(args.out, plan_to_json(plan, scenario.name))
        print(f"plan written to {args.out}")
    if args.plot:
        from testbed.figures import plot_plan

        plot_plan(problem, plan, args.plot, title=f"{scenario.name}: {plan.scheme}")
        print(f"route figure written to {args.plot}")
    return EXIT_OK


def summary(problem: Problem, plan: Plan) -> str:
    """A short human-readable table of one plan."""
    margin = np.min(plan.energy_j / problem.requirement_j) - 1.0
    margin = 0.0 if abs(margin) < 5e-5 else margin  # solver tolerance, not a shortfall
    title = f"{problem.name}: scheme {plan.scheme}, {len(plan.anchors)} stops, {len(problem.harvesters)} harvesters"
    lines = [title]
    lines.append(f"  {'stop':>4}  {'anchor (m)':>14}  dwell per beam (s)")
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


def _write_json(path: str, data: dict) -> None:
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(data, indent=2) + "\n")
