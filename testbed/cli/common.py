"""What the commands share: exit statuses, the common flags as parent parsers, and small helpers.

Each flag helper returns a parent parser (argparse `parents=`) holding that one flag, with the help
text the command gives it. What a command needs beyond argparse is imported when it runs: robot
processes parse the same command line.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import textwrap
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from planner.errors import BadInputError, WetbedError

if TYPE_CHECKING:
    from planner.fleet_plan import FleetPlan
    from planner.plan import Plan
    from planner.problem import Problem
    from testbed.config.scenario import Scenario

EXIT_OK, EXIT_FAULT, EXIT_BAD_INPUT = 0, 1, 2
EXIT_INTERRUPTED = 130
MODES = ("distributed", "centralized")
PERFECT_ONLY = ("uav",)  # schemes with no robot to drive in the testbed
SCHEME_FORMS = ("an installed scheme (wetbed plan --list-schemes), 'module:function' or "
                "'path/to/file.py:function' (a function (problem, *, seed) -> planner.Plan)")

Subparsers = argparse._SubParsersAction  # what `add_subparsers` returns; argparse names no public type


class HelpFormatter(argparse.HelpFormatter):
    """argparse's help, wrapped without breaking a word at its hyphen (visit-each, --list-schemes)."""

    def _split_lines(self, text: str, width: int) -> list[str]:
        return textwrap.wrap(" ".join(text.split()), width, break_on_hyphens=False)

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        return textwrap.fill(" ".join(text.split()), width, initial_indent=indent, subsequent_indent=indent,
                             break_on_hyphens=False)


class RawDescriptionHelpFormatter(argparse.RawDescriptionHelpFormatter, HelpFormatter):
    """As HelpFormatter, with the description as written."""


class Parser(argparse.ArgumentParser):
    """wetbed's ArgumentParser: HelpFormatter unless told otherwise (subparsers are Parsers too)."""

    def __init__(self, formatter_class: type[argparse.HelpFormatter] = HelpFormatter, **kwargs: Any):
        super().__init__(formatter_class=formatter_class, **kwargs)


class Interrupted(KeyboardInterrupt):
    """Ctrl-C, with what stays of the work so far (said on exit, status 130)."""

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message


@contextmanager
def interruptible(message: str) -> Iterator[None]:
    """Ctrl-C inside says `message` when wetbed exits."""
    try:
        yield
    except Interrupted:
        raise
    except KeyboardInterrupt:
        raise Interrupted(message) from None


@contextmanager
def reworded(kind: type[WetbedError], say: Callable[[WetbedError], str]) -> Iterator[None]:
    """A `kind` raised inside says `say(err)` instead (same class, same exit status)."""
    try:
        yield
    except kind as err:
        err.args = (say(err),)
        raise


@contextmanager
def planning_errors(scenario: Scenario, scheme: str) -> Iterator[None]:
    """A harvester no plan can serve, said with the scenario's file (and the scheme, if it is the scheme's limit)."""
    from planner.allocation import UnreachableHarvesterError
    from planner.baselines import BeyondReachError

    with reworded(UnreachableHarvesterError, lambda err: f"{scenario.path}: "
                  + (f"scheme {scheme}: " if isinstance(err, BeyondReachError) else "") + str(err)):
        yield


def check_scheme(name: str, *, testbed: bool) -> None:
    """A PluginError naming `name` unless it is a scheme (a fleet's split and single included); with
    `testbed`, also refuse perfect-case-only ones."""
    from planner.schemes import resolve_scheme

    if name in FLEET_ONLY:
        return
    if testbed and name in PERFECT_ONLY:
        raise BadInputError(f"scheme {name} is a perfect-case scheme only (there is no UAV in the testbed): "
                            f"use it with `wetbed plan` or `wetbed compare`")
    resolve_scheme(name, base_dir=Path.cwd())


def check_fleet_scheme(scenario: Scenario, scheme: str) -> None:
    """A BadInputError when a fleet-only scheme (split, single) is asked of one WET robot."""
    if scheme in FLEET_ONLY and len(scenario.wet_robot.homes) == 1:
        raise BadInputError(f"--scheme {scheme} plans a fleet: {scenario.path or scenario.name} has one WET robot "
                            "(wet_robot.start; a fleet gives wet_robot.starts)")


def plan_for(scenario: Scenario, problem: Problem, scheme: str) -> Plan:
    """The plan of `scheme` for `problem`, a large floor's regions planned on every core."""
    from planner.parallel import cores
    from planner.schemes import plan_scheme

    problem = dataclasses.replace(problem, budget=dataclasses.replace(problem.budget, workers=cores()))
    with planning_errors(scenario, scheme):
        return plan_scheme(scheme, problem, base_dir=Path.cwd())


FLEET_ONLY = ("split", "single")  # fleet schemes that are no single-robot scheme (planner.fleet)


def fleet_plan_for(scenario: Scenario, problem: Problem, scheme: str) -> FleetPlan:
    """The fleet plan for the scenario's WET robots: a fleet scheme (joint, split, single), or any other
    scheme planning each robot's region alone (the split baseline with that scheme)."""
    import numpy as np

    from planner.fleet import FLEET_SCHEMES, plan_fleet
    from planner.parallel import cores

    problem = dataclasses.replace(problem, budget=dataclasses.replace(problem.budget, workers=cores()))
    starts = np.array(scenario.wet_robot.homes, float)
    with planning_errors(scenario, scheme):
        if scheme in FLEET_SCHEMES:
            return plan_fleet(problem, starts, scheme)
        return dataclasses.replace(plan_fleet(problem, starts, "split", region_scheme=scheme), scheme=scheme)


def check_one_wet_robot(scenario: Scenario, command: str, instead: str = "") -> None:
    """A BadInputError naming wet_robot.starts for a fleet, which `command` does not take (`instead`: what does)."""
    n = len(scenario.wet_robot.homes)
    if n > 1:
        instead = instead or "a fleet is planned by `wetbed plan` and run by `wetbed run`"
        raise BadInputError(f"{scenario.path or scenario.name}: wet_robot.starts: `wetbed {command}` takes one WET "
                            f"robot so far ({instead}); give wet_robot.start")


def check_floor(scenario: Scenario, seeds: Iterable[int]) -> None:
    """A BadInputError if the robots do not fit on the floor for some seed.

    Checked before a round starts: in distributed mode the physics server would be the one to find out,
    and the round would only fail to start."""
    from testbed.config.roster import robot_starts

    for seed in seeds:
        robot_starts(scenario, seed)


def check_speed(speed: float) -> None:
    """A BadInputError unless --speed is positive."""
    if speed <= 0:
        raise BadInputError(f"--speed must be positive, got {speed:g}")


def seed_of(scenario: Scenario, args: argparse.Namespace) -> int:
    """--seed, or the scenario's own."""
    return scenario.seed if args.seed is None else args.seed


def warn(text: str) -> None:
    """Say something on one line of stderr, as wetbed."""
    print(f"wetbed: {text}", file=sys.stderr)


def write_json(path: str | Path, data: dict) -> None:
    """Write `data` as indented JSON, creating the folder."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(data, indent=2) + "\n")


def round_line(entry: dict) -> str:
    """Energy, collisions and speed of one round on one line."""
    energy = entry["energy_j"]
    least = f"{min(energy) * 1e3:.1f} mJ" if len(energy) else "-"
    replans = f", re-plans {entry['replans']}" if "replans" in entry else ""
    return (f"  harvesters satisfied {sum(entry['satisfied'])}/{len(entry['satisfied'])} "
            f"(least {least}){replans}, WET-robot collisions {entry['collisions']['wet_robot']} "
            f"(all robots {entry['collisions']['total']}), min clearance {entry['min_clearance_m']:.3f} m, "
            f"{entry['sim_s']:.1f} s simulated in {entry['wall_s']:.1f} s (x{entry['realtime_factor']:.1f})")


# -- the common flags, one parent parser each ------------------------------------------------------


def _parent() -> argparse.ArgumentParser:
    return argparse.ArgumentParser(add_help=False)


def scenario_arg(*, optional: bool = False) -> argparse.ArgumentParser:
    """The SCENARIO positional."""
    parent = _parent()
    parent.add_argument("scenario", metavar="SCENARIO", nargs="?" if optional else None,
                        help="scenario TOML file (see docs/scenario.md)")
    return parent


def seed_arg(help: str = "override the scenario's seed") -> argparse.ArgumentParser:
    """--seed N."""
    parent = _parent()
    parent.add_argument("--seed", type=int, help=help)
    return parent


def mode_arg(help: str) -> argparse.ArgumentParser:
    """--mode distributed|centralized."""
    parent = _parent()
    parent.add_argument("--mode", choices=MODES, default="distributed", help=help)
    return parent


def speed_arg(help: str = "distributed mode's speed", default: float = 10.0) -> argparse.ArgumentParser:
    """--speed X."""
    parent = _parent()
    parent.add_argument("--speed", type=float, default=default, metavar="X", help=help)
    return parent


def scheme_arg(help: str) -> argparse.ArgumentParser:
    """--scheme NAME: any scheme name or plug-in reference (checked by check_scheme, not by argparse)."""
    parent = _parent()
    parent.add_argument("--scheme", default="joint", metavar="SCHEME", help=help)
    return parent


def report_arg(help: str) -> argparse.ArgumentParser:
    """--report REPORT.json."""
    parent = _parent()
    parent.add_argument("--report", metavar="REPORT.json", help=help)
    return parent
