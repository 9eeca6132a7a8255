"""`wetbed demo`: the paper scenario end to end: plan, a centralized round, HIL rounds, the comparison."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from testbed.cli.common import EXIT_OK, Subparsers

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "paper20.toml"
# The quick demo (about 2 to 4 minutes on 2 cores) shows each thing once: HIL by its own rounds, the
# comparison in the perfect case and centralized mode without the two rows that repeat work (the MILP is
# solved, and joint+hil's rounds run, once per mode). --full is the whole run (about 10 to 15 minutes).
QUICK: dict[str, Any] = {"seeds": 1, "hil_rounds": 2, "modes": "perfect,centralized",
         "schemes": "fixed,visit-each,sequential,joint,uav"}
FULL: dict[str, Any] = {"seeds": 2, "hil_rounds": 3, "modes": "perfect,centralized,distributed",
        "schemes": "fixed,visit-each,sequential,joint,joint+hil,exact,uav"}
FIGURES = [("plan.png", "the joint plan's route, beams and dwell"),
           ("centralized.png", "the plan driven in centralized mode"),
           ("hil.png", "HIL rounds in distributed mode: routes and mission time per round"),
           ("compare/compare.png", "mission time by scheme and mode"),
           ("*.json", "plan and reports"),
           ("*.mcap, hil/*.mcap", "logs: open them in Foxglove, or `wetbed replay`")]


def configure(commands: Subparsers, name: str) -> argparse.ArgumentParser:
    """The `demo` subparser."""
    parser = commands.add_parser(
        name, help="the paper scenario end to end: plan, HIL rounds, comparison, every figure",
        description="Run paper20 end to end with nothing to configure: the joint plan and its figure, a "
                    "centralized round, HIL rounds in distributed mode, and the scheme comparison; every "
                    "figure, report and log goes into one folder, listed at the end. By default the quick "
                    f"version (a few minutes on 2 cores): {QUICK['hil_rounds']} HIL rounds, the comparison of "
                    f"{QUICK['schemes'].replace(',', ', ')} over {QUICK['seeds']} seed in the perfect case and "
                    "centralized mode; --full is the whole run (10 minutes or more): "
                    f"{FULL['hil_rounds']} HIL rounds, joint+hil and exact too, {FULL['seeds']} seeds, and "
                    "distributed mode in the comparison.")
    parser.add_argument("--out", metavar="DIR", default="out/demo", help="output folder (default out/demo)")
    parser.add_argument("--seeds", type=int,
                        help=f"seeds for the comparison (default {QUICK['seeds']}; {FULL['seeds']} with --full)")
    parser.add_argument("--full", action="store_true",
                        help="the whole run: every scheme, more seeds and HIL rounds, distributed mode in "
                             "the comparison")
    return parser


def handle(args: argparse.Namespace) -> int:
    """Run each step as its own `wetbed` command; stop at the first that does not succeed."""
    from testbed.cli import main

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for title, argv in steps(out, full=args.full, seeds=args.seeds):
        print(f"\n=== {title}: wetbed {' '.join(argv)}", flush=True)
        status = main(argv)
        if status != EXIT_OK:
            print(f"wetbed demo: step '{title}' ended with status {status}", file=sys.stderr)
            return status
    print(f"\nDone. Everything is in {out}/:")
    for name, what in FIGURES:
        print(f"  {name:<22} {what}")
    return EXIT_OK


def steps(out: Path, *, full: bool, seeds: int | None) -> list[tuple[str, list[str]]]:
    """The demo's commands, each with its title."""
    size = FULL if full else QUICK
    scenario = str(SCENARIO)
    return [
        ("plan", ["plan", scenario, "--out", str(out / "plan.json"), "--plot", str(out / "plan.png")]),
        ("centralized round", ["run", scenario, "--mode", "centralized", "--log", str(out / "centralized.mcap"),
                               "--report", str(out / "centralized.json"), "--plot", str(out / "centralized.png")]),
        ("HIL rounds, distributed", ["hil", scenario, "--mode", "distributed", "--rounds", str(size["hil_rounds"]),
                                     "--log-dir", str(out / "hil"), "--report", str(out / "hil.json"),
                                     "--plot", str(out / "hil.png")]),
        ("comparison", ["compare", scenario, "--seeds", str(seeds or size["seeds"]), "--modes", size["modes"],
                        "--schemes", size["schemes"], "--out", str(out / "compare")]),
    ]
