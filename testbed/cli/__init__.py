"""The `wetbed` command line (also `python -m testbed`): the command table and `main`.

Each command is a module here with a `configure` function (its subparser) and a handler (its run).
Exit statuses come from the exception family of planner/errors.py: a WetbedError is one line on
stderr and its `exit_code` (2 for bad input, 1 for a fault), Ctrl-C is 130, and anything else is a
bug in wetbed: its traceback, then a line saying so, and 1.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

from planner.errors import WetbedError
from testbed.cli import agent, compare, demo, doctor, generate, hil, plan, replay, run, sweep
from testbed.cli.common import (
    EXIT_BAD_INPUT,
    EXIT_FAULT,
    EXIT_INTERRUPTED,
    Interrupted,
    Parser,
    RawDescriptionHelpFormatter,
    Subparsers,
)

Configure = Callable[[Subparsers, str], argparse.ArgumentParser]
Handler = Callable[[argparse.Namespace], int]

DESCRIPTION = """\
wetbed: an emulator of a multi-robot testbed for robotic wireless energy transfer.

A WET robot carrying a directional RF transmitter charges energy harvesters on a floor while
other robots move around it. `wetbed plan` computes its charging policy (anchors, visiting
order, beam and dwell time at each anchor) from a TOML scenario; `wetbed run` executes it in
the PyBullet testbed (centralized, or distributed: every robot its own process on Zenoh) and
measures what really happens; `wetbed replay` rebuilds a round from its MCAP log; `wetbed hil`
refits the models from each round's log and plans again; `wetbed compare` compares the schemes;
`wetbed sweep` runs scenarios x schemes x modes x seeds x keys on Dask; `wetbed demo` runs the
paper's scenario end to end.
"""

# Command name -> (its subparser, its handler), in the order `wetbed --help` lists them.
COMMANDS: dict[str, tuple[Configure, Handler]] = {
    "plan": (plan.configure, plan.handle),
    "run": (run.configure, run.handle),
    "hil": (hil.configure, hil.handle),
    "compare": (compare.configure, compare.handle),
    "sweep": (sweep.configure, sweep.handle),
    "demo": (demo.configure, demo.handle),
    "generate": (generate.configure, generate.handle),
    "agent": (agent.configure_agent, agent.agent),
    "replay": (replay.configure, replay.handle),
    "doctor": (doctor.configure, doctor.handle),
    "physics": (agent.configure_physics, agent.physics),
}


def parser() -> argparse.ArgumentParser:
    """The whole command line: one subparser per entry of COMMANDS."""
    top = Parser(prog="wetbed", description=DESCRIPTION, formatter_class=RawDescriptionHelpFormatter)
    commands = top.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (configure, handler) in COMMANDS.items():
        configure(commands, name).set_defaults(handler=handler)
    return top


def main(argv: Sequence[str] | None = None) -> int:
    """Run one wetbed command line; returns its exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = parser().parse_args(argv)
    except SystemExit as exit_:  # --help, or argparse's own message about the flags
        return exit_.code if isinstance(exit_.code, int) else EXIT_BAD_INPUT
    try:
        return args.handler(args)
    except WetbedError as err:
        print(f"wetbed: {' '.join(str(err).splitlines()) or type(err).__name__}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt as err:
        print(f"\nwetbed: {err.message if isinstance(err, Interrupted) else 'interrupted'}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as err:  # noqa: BLE001 -- whatever escapes a handler is a bug, said as one
        traceback.print_exc()
        print(f"wetbed: {_whose_bug(err)} (wetbed {shlex.join(argv)})", file=sys.stderr)
        return EXIT_FAULT


def _whose_bug(err: BaseException) -> str:
    """Whose code raised: a plug-in's, when the innermost frame that is neither a library's nor
    Python's own lies outside wetbed's packages; else wetbed's."""
    root = Path(__file__).resolve().parents[2]
    ours = tuple(str(root / package) for package in ("planner", "agents", "testbed"))
    libraries = tuple({sys.prefix, sys.base_prefix, sys.exec_prefix})
    for frame in reversed(traceback.extract_tb(err.__traceback__)):
        if frame.filename.startswith(ours):
            break
        if not frame.filename.startswith(libraries) and not frame.filename.startswith("<"):
            return (f"a plug-in raised {type(err).__name__} at {frame.filename}:{frame.lineno}, not wetbed: "
                    f"see the traceback above")
    return ("this is a bug in wetbed, not a mistake in what you asked: please report it, with the command "
            "and the traceback above")
