"""`wetbed replay`: rebuild the report from a log alone, draw it, or publish it again on Zenoh."""

from __future__ import annotations

import argparse
import time
from typing import TYPE_CHECKING

from testbed.cli.common import (
    EXIT_OK,
    MODES,
    Subparsers,
    check_speed,
    interruptible,
    report_arg,
    round_line,
    speed_arg,
    warn,
    write_json,
)

if TYPE_CHECKING:
    from testbed.log.reader import Log

DESCRIPTION = ("Read a round's MCAP log (also one whose writer was killed: it is read up to its last flush, "
               "and said to be truncated) and rebuild the report from it alone (--report), draw every "
               "robot's trajectory and the harvesters' energy over time (--plot), or publish its topics "
               "again on Zenoh at their original pace (--republish; topic /a/b on key wetbed/<run>/a/b) for "
               "any subscriber. Without options it prints the round's summary.")


def configure(commands: Subparsers, name: str) -> argparse.ArgumentParser:
    """The `replay` subparser."""
    parser = commands.add_parser(
        name, help="rebuild the report from a log alone, draw it, or publish it again on Zenoh",
        description=DESCRIPTION,
        parents=[report_arg("write the rebuilt report (wetbed.report/1)"),
                 speed_arg("--republish X times faster", default=1.0)])
    parser.add_argument("log", metavar="LOG.mcap")
    parser.add_argument("--plot", metavar="TRAJ.png", help="trajectories over the arena and energy over time")
    parser.add_argument("--republish", action="store_true", help="publish the log on Zenoh again; Ctrl-C stops")
    parser.add_argument("--listen", metavar="ENDPOINT", default="tcp/127.0.0.1:7447",
                        help="--republish: the Zenoh router endpoint subscribers connect to "
                             "(default tcp/127.0.0.1:7447)")
    parser.add_argument("--run", metavar="NAME", help="--republish: the run name in the keys (default: the log's)")
    parser.add_argument("--wait", type=float, default=2.0, metavar="S",
                        help="--republish: seconds given to subscribers to connect before the first message")
    return parser


def handle(args: argparse.Namespace) -> int:
    """Print the round's summary from its log; write, draw or republish what was asked."""
    from testbed.log.reader import LogError, read_log
    from testbed.log.replay import record_from_log
    from testbed.log.report import leg_table, report

    if args.republish:
        check_speed(args.speed)
    log = read_log(args.log)
    if not log.topic("/plan"):  # record_from_log says so with a bare ValueError
        raise LogError(f"{log.path}: no /plan message: not a wetbed round log, or cut before it began")
    record = record_from_log(log)
    run = log.run
    if log.truncated:
        warn(f"{args.log} is truncated: read up to {log.last_time_s or 0.0:.1f} s simulated "
             f"(its writer was stopped before closing it)")
    mode = run.get("mode", "centralized")
    document = report(str(record.plan.get("scenario", "")), mode if mode in MODES else "centralized",
                      int(run.get("seed", 0)), [record])
    entry = document["rounds"][0]
    print(f"{args.log}: {mode} round {record.round} of {entry['plan'].get('scenario', '?')}, seed {run.get('seed')}")
    print(leg_table(entry))
    print(round_line(entry))
    if args.report:
        write_json(args.report, document)
        print(f"report written to {args.report}")
    if args.plot:
        _plot(log, args.log, entry, args.plot)
    if args.republish:
        return _republish(log, args, str(run.get("run") or run.get("name") or "replay"))
    return EXIT_OK


def _plot(log: Log, source: str, entry: dict, path: str) -> None:
    from testbed.config.scenario import loads
    from testbed.viz.figures import plot_replay

    scenario = loads(log.scenario_text or "", source) if log.scenario_text else None
    plot_replay(log, entry, path, area_m=scenario.area.size_m if scenario else None,
                harvesters=scenario.harvester_array() if scenario else None,
                obstacles=scenario.obstacle_bodies() if scenario else ())
    print(f"figure written to {path}")


def _republish(log: Log, args: argparse.Namespace, run_name: str) -> int:
    from testbed.log.replay import republish
    from testbed.transport.bus import Bus

    name = args.run or run_name
    print(f"republishing on {args.listen} as wetbed/{name}/... at x{args.speed:g}; Ctrl-C stops", flush=True)
    with interruptible("republishing stopped"), Bus.router(name, [args.listen]) as bus:
        time.sleep(max(args.wait, 0.0))
        sent = republish(log, bus.publish, speed=args.speed)
    print(f"{sent} messages republished")
    return EXIT_OK
