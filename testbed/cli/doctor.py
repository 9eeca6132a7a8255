"""`wetbed doctor --connect ENDPOINT [--run NAME]`: check a robot host's view of a run."""

from __future__ import annotations

import argparse

from testbed.cli.common import EXIT_FAULT, EXIT_OK, RawDescriptionHelpFormatter, Subparsers

DESCRIPTION = """\
Check, from a robot's host, what a robot process would see of a run: whether the router at ENDPOINT
is reachable (TCP, then a Zenoh session), which runs are there, and with --run, the round trip to
the run's physics server and this host's clock against the physics server's. Each finding is said
in words with what to do. Exit status 0 when every check is fine, 1 otherwise.

Run it on the robot's host before `wetbed agent`, with the endpoint and run name `wetbed run
--external ...` printed (docs/lab.md).
"""


def configure(commands: Subparsers, name: str) -> argparse.ArgumentParser:
    """The `doctor` subparser."""
    parser = commands.add_parser(name, help="check a robot host's view of a run (router, latency, clock)",
                                 description=DESCRIPTION, formatter_class=RawDescriptionHelpFormatter)
    parser.add_argument("--connect", required=True, metavar="ENDPOINT",
                        help="the run's router, as `wetbed run` prints it: tcp/HOST:PORT")
    parser.add_argument("--run", metavar="NAME", help="the run's name, as `wetbed run` prints it")
    parser.add_argument("--pings", type=int, default=20, help="round trips to measure (default 20)")
    return parser


def handle(args: argparse.Namespace) -> int:
    """Print each finding; 0 if all are fine."""
    from planner.errors import BadInputError
    from testbed.runners.doctor import diagnose

    if args.pings < 1:
        raise BadInputError(f"--pings takes a count of at least 1, got {args.pings}")
    findings = diagnose(args.connect, args.run, pings=args.pings)
    for f in findings:
        print(f"  [{'ok' if f.ok else '!!'}] {f.check:<8} {f.says}")
    bad = [f for f in findings if not f.ok]
    print(f"{len(findings) - len(bad)} of {len(findings)} checks fine" + ("" if not bad else f"; see {bad[0].check}"))
    return EXIT_OK if not bad else EXIT_FAULT
