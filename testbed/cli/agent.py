"""The process commands: `wetbed agent` (one robot, for a run started with --external) and the hidden
`wetbed physics` (the physics server the orchestrator starts)."""

from __future__ import annotations

import argparse

from testbed.cli.common import Subparsers


def configure_agent(commands: Subparsers, name: str) -> argparse.ArgumentParser:
    """The `agent` subparser."""
    parser = commands.add_parser(
        name, help="one robot's process, for a run started with --external",
        description="Run one robot of a distributed round in this process (another terminal or another "
                    "host). It connects to the orchestrator's Zenoh router, takes its configuration from "
                    "it, and runs until the round ends; `wetbed run --external ID` prints the command.")
    parser.add_argument("--role", choices=("wet", "noncooperative"), required=True)
    parser.add_argument("--id", required=True, dest="robot_id", help="robot id: wet0, nc0, nc1, ...")
    parser.add_argument("--connect", required=True, metavar="ENDPOINT", help="e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--run", required=True, metavar="NAME",
                        help="the run's name, as the orchestrator prints it")
    return parser


def agent(args: argparse.Namespace) -> int:
    """Drive one robot until its round ends."""
    from testbed.runners.distributed import agent_main

    return agent_main(args.role, args.robot_id, args.connect, args.run)


def configure_physics(commands: Subparsers, name: str) -> argparse.ArgumentParser:
    """The `physics` subparser, left out of `wetbed --help` (a subparser without help is): only the
    orchestrator starts it."""
    parser = commands.add_parser(
        name, description="The physics server of a distributed round (started by the orchestrator).")
    parser.add_argument("--connect", required=True, metavar="ENDPOINT")
    parser.add_argument("--run", required=True, metavar="NAME")
    return parser


def physics(args: argparse.Namespace) -> int:
    """Serve one distributed round's physics until it ends."""
    from testbed.runners.distributed import physics_main

    return physics_main(args.connect, args.run)
