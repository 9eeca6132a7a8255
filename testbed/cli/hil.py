"""`wetbed hil`: hardware-in-the-loop rounds: plan, execute, refit the models from the log, re-plan."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from planner.errors import BadInputError
from testbed.cli.common import (
    EXIT_FAULT,
    EXIT_OK,
    Subparsers,
    check_fleet_scheme,
    check_floor,
    check_scheme,
    check_speed,
    interruptible,
    mode_arg,
    planning_errors,
    report_arg,
    reworded,
    scenario_arg,
    scheme_arg,
    seed_arg,
    seed_of,
    speed_arg,
    write_json,
)

if TYPE_CHECKING:
    from testbed.config.scenario import Scenario
    from testbed.experiments.hil import HilResult

DESCRIPTION = ("Run HIL rounds: each round plans with the models as refitted from the previous rounds' logs "
               "(measured legs become edges of the motion-time model, the rest scaled by a fitted factor; "
               "channel and harvester curves fitted to the logged power samples; candidate anchors refined), "
               "executes the plan in the testbed and writes its own log. Stops after --rounds, or when the "
               "plan stops changing (after at least two rounds).")
SCHEME_HELP = ("the first round's plan (default joint; any scheme as for `wetbed plan` but uav); every "
               "re-plan is the joint planner's, on the refitted models, over candidates refined around the "
               "previous plan (a scheme function takes no candidates)")


def configure(commands: Subparsers, name: str) -> argparse.ArgumentParser:
    """The `hil` subparser."""
    parser = commands.add_parser(
        name, help="hardware-in-the-loop rounds: plan, execute, refit the models from the log, re-plan",
        description=DESCRIPTION,
        parents=[scenario_arg(), mode_arg("as for `wetbed run`"), scheme_arg(SCHEME_HELP), seed_arg(),
                 speed_arg(), report_arg("write the report (every round)")])
    parser.add_argument("--rounds", type=int, default=3, help="at most this many rounds (default 3)")
    parser.add_argument("--from-log", metavar="LOG.mcap", help="start from a recorded round's measurements")
    parser.add_argument("--log-dir", metavar="DIR", help="one log per round (default out/SCENARIO-hil-MODE)")
    parser.add_argument("--plot", metavar="HIL.png", help="routes and mission time per round "
                                                           "(default LOG_DIR/hil.png)")
    return parser


def handle(args: argparse.Namespace) -> int:
    """Run the rounds, print a row for each, write the report and the figure; 1 if a round faulted."""
    from testbed.config.scenario import load
    from testbed.experiments.hil import run_hil
    from testbed.runners.orchestrator import RoundSetupError

    if args.rounds < 1:
        raise BadInputError(f"--rounds must be at least 1, got {args.rounds}")
    check_speed(args.speed)
    check_scheme(args.scheme, testbed=True)
    scenario = load(args.scenario)
    check_fleet_scheme(scenario, args.scheme)
    seed = seed_of(scenario, args)
    check_floor(scenario, [seed])
    log_dir = Path(args.log_dir or f"out/{scenario.name}-hil-{args.mode}")
    with (interruptible(f"interrupted; the logs written so far ({log_dir}) stay readable"),
          reworded(RoundSetupError, lambda err: f"{err}; the logs of earlier rounds are in {log_dir}"),
          planning_errors(scenario, args.scheme)):
        result = run_hil(scenario, mode=args.mode, rounds=args.rounds, seed=seed, log_dir=log_dir,
                         from_log=args.from_log, speed=args.speed, scheme=args.scheme,
                         announce=lambda text: print(text, flush=True))
    _show(scenario, args, seed, result, log_dir)
    return EXIT_OK if all(r.record.completed for r in result.rounds) else EXIT_FAULT


def _show(scenario: Scenario, args: argparse.Namespace, seed: int, result: HilResult, log_dir: Path) -> None:
    from testbed.log.report import planned_mission_s, report, tours
    from testbed.viz.figures import plot_hil

    document = report(scenario.name, args.mode, seed, [r.record for r in result.rounds])
    print(f"\n{len(result.rounds)} HIL rounds in {args.mode} mode ({result.stopped})")
    print(f"  {'round':>5}  {'stops':>5}  {'planned s':>9}  {'measured s':>10}  {'motion s':>8}  {'satisfied':>9}")
    for entry in document["rounds"]:
        stops = sum(len(t["stops"]) for _, t in tours(entry["plan"]))
        print(f"  {entry['round']:>5}  {stops:>5}  {planned_mission_s(entry['plan']):9.1f}"
              f"  {entry['mission_s']:10.1f}  {entry['motion_s']:8.1f}  "
              f"{sum(entry['satisfied']):>4}/{len(entry['satisfied'])}")
    if args.report:
        write_json(args.report, document)
        print(f"report written to {args.report}")
    figure = args.plot or str(log_dir / "hil.png")
    plot_hil(scenario.area.size_m, scenario.harvester_array(), document["rounds"], figure,
             obstacles=scenario.obstacle_bodies(),
             title=f"{scenario.name}: HIL rounds in {args.mode} mode")
    print(f"logs in {log_dir}; figure written to {figure}")
