"""`wetbed run`: one round in the testbed: plan, execute, measure."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

from planner.errors import BadInputError
from testbed.cli.common import (
    EXIT_FAULT,
    EXIT_OK,
    RawDescriptionHelpFormatter,
    Subparsers,
    check_fleet_scheme,
    check_floor,
    check_scheme,
    check_speed,
    fleet_plan_for,
    interruptible,
    mode_arg,
    plan_for,
    report_arg,
    round_line,
    scenario_arg,
    scheme_arg,
    seed_arg,
    seed_of,
    speed_arg,
    warn,
    write_json,
)

if TYPE_CHECKING:
    from planner.fleet_plan import FleetPlan
    from planner.plan import Plan
    from testbed.config.scenario import Scenario
    from testbed.log.report import RoundRecord

DESCRIPTION = """Plan, then execute one round in the PyBullet testbed and measure it: mission time per leg
against the plan, the energy every harvester really received (integrated from true poses),
collisions and clearance. Writes an MCAP log of everything (viewable in Foxglove), a report
(wetbed.report/1 JSON) if asked, and a figure of the driven routes over the planned one.

Modes: centralized runs physics and every robot in one process with perfect state and one
clock (the Gazebo of the paper); distributed runs every robot as its own process on Zenoh.
Exit status: 0 when the round completed, 1 on a fault (the report is still written), 2 on
bad input.
"""
MODE_HELP = ("distributed (default): every robot its own process on Zenoh; centralized: one process, "
             "perfect state, one clock")
SCHEME_HELP = "planning scheme: any `wetbed plan` takes, plug-ins too, but uav (a perfect-case scheme only)"


def configure(commands: Subparsers, name: str) -> argparse.ArgumentParser:
    """The `run` subparser."""
    parser = commands.add_parser(
        name, help="one round in the testbed: plan, execute, measure", description=DESCRIPTION,
        formatter_class=RawDescriptionHelpFormatter,
        parents=[scenario_arg(), mode_arg(MODE_HELP), scheme_arg(SCHEME_HELP),
                 seed_arg("override the scenario's seed (planning and testbed)"),
                 speed_arg("distributed mode, and centralized mode with --live (to be watched): simulated time "
                           "runs X times wall time (default 10)"),
                 report_arg("write the report (wetbed.report/1 JSON)")])
    parser.add_argument("--external", metavar="ID,...", default="",
                        help="distributed mode: robots started by hand with `wetbed agent`")
    parser.add_argument("--listen", metavar="ENDPOINT", help="distributed mode: Zenoh router endpoint")
    parser.add_argument("--log", metavar="RUN.mcap", help="MCAP log (default: out/SCENARIO-MODE-seedN.mcap)")
    parser.add_argument("--plot", metavar="ROUTE.png",
                        help="figure of driven against planned routes (default: beside the log, .png)")
    parser.add_argument("--gui", action="store_true", help="centralized mode: open PyBullet's own viewer")
    parser.add_argument("--live", nargs="?", const="127.0.0.1:8765", metavar="HOST:PORT",
                        help="serve the running round over Foxglove's WebSocket protocol (default 127.0.0.1:8765; "
                             "port 0: any free one, printed): open it in Foxglove as a Foxglove WebSocket "
                             "connection; the log's topics and schemas, in both modes")
    return parser


def handle(args: argparse.Namespace) -> int:
    """Plan, execute one round, print and write what it measured; 1 if the round did not complete."""
    from testbed.config.scenario import load
    from testbed.experiments.round import execute_round

    external = [e for e in args.external.split(",") if e]
    if args.mode == "centralized" and (external or args.listen):
        raise BadInputError("--external and --listen are for --mode distributed")
    check_speed(args.speed)
    if args.live is not None:
        from testbed.viz.live import check_free

        check_free(args.live)
    check_scheme(args.scheme, testbed=True)
    scenario = load(args.scenario)
    check_fleet_scheme(scenario, args.scheme)
    fleet = len(scenario.wet_robot.homes) > 1
    check_external(scenario, external)
    seed = seed_of(scenario, args)
    check_floor(scenario, [seed])
    problem = dataclasses.replace(scenario.problem(), seed=seed)
    log = args.log or f"out/{scenario.name}-{args.mode}-seed{seed}.mcap"
    from testbed.cli.plan import fleet_summary, summary

    plan: Plan | FleetPlan
    if fleet:
        plan = fleet_plan_for(scenario, problem, args.scheme)
        print(fleet_summary(problem, plan))
    else:
        plan = plan_for(scenario, problem, args.scheme)
        print(summary(problem, plan))
    Path(log).parent.mkdir(parents=True, exist_ok=True)
    with interruptible(f"interrupted; the log written so far ({log}) stays readable"):
        record = execute_round(scenario, plan, mode=args.mode, seed=seed,
                               log_path=log, gui=args.gui, speed=args.speed, external=external,
                               listen=args.listen, live=args.live)
    return _show(scenario, args, seed, record, log)


def check_external(scenario: Scenario, external: list[str]) -> None:
    """A BadInputError naming the robots of --external that the scenario does not have."""
    from testbed.config.roster import robot_ids

    ids = robot_ids(scenario)
    unknown = sorted(set(external) - set(ids))
    if unknown:
        raise BadInputError(f"--external names robots this scenario does not have: {', '.join(unknown)} "
                            f"(robots: {', '.join(ids)})")


def _show(scenario: Scenario, args: argparse.Namespace, seed: int, record: RoundRecord, log: str) -> int:
    from testbed.log.report import leg_table, report

    document = report(scenario.name, args.mode, seed, [record])
    entry = document["rounds"][0]
    print(f"\nround 1, {args.mode} mode: planned against measured")
    print(leg_table(entry))
    print(round_line(entry))
    status = EXIT_OK
    if not record.completed:
        warn(f"round fault: {record.fault}")
        status = EXIT_FAULT
    if args.report:
        write_json(args.report, document)
        print(f"report written to {args.report}")
    figure = args.plot or str(Path(log).with_suffix(".png"))
    plot_run(scenario, entry, args.mode, log, figure)
    print(f"log written to {log}; route figure written to {figure}")
    return status


def plot_run(scenario: Scenario, entry: dict, mode: str, log: str, path: str) -> None:
    """The figure of one round's driven routes over its plan, from its log."""
    import numpy as np

    from testbed.log.reader import read_log
    from testbed.log.report import planned_mission_s
    from testbed.viz.figures import plot_run as draw

    recorded = read_log(log)
    trajectories = {i: recorded.poses(i) for i in recorded.robot_ids()}
    ratio = np.asarray(entry["energy_j"]) / scenario.harvesters.requirement_j
    draw(scenario.area.size_m, scenario.harvester_array(), entry["plan"], trajectories, path,
         title=f"{scenario.name}: {entry['plan']['scheme']} plan driven in {mode} mode"
         f"\nmission {entry['mission_s']:.1f} s (planned {planned_mission_s(entry['plan']):.1f} s)",
         energy_ratio=ratio, obstacles=scenario.obstacle_bodies())
