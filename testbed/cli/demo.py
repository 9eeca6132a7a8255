"""`wetbed demo`: the paper scenario end to end: plan, a centralized round, HIL rounds, the comparison."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from testbed.cli.common import EXIT_OK, Subparsers

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "paper20.toml"
# The quick demo (a few minutes on 2 cores) and --full (the comparison of the paper: about 10-15).
QUICK = {"seeds": 1, "hil_rounds": 2, "modes": "perfect,centralized"}
FULL = {"seeds": 2, "hil_rounds": 3, "modes": "perfect,centralized,distributed"}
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
                    "figure, report and log goes into one folder, listed at the end. By default a quick "
                    f"version ({QUICK['hil_rounds']} HIL rounds; the comparison over {QUICK['seeds']} seed in "
                    "the perfect case and centralized mode: a few minutes on 2 cores); --full runs "
                    f"{FULL['hil_rounds']} HIL rounds and compares in distributed mode too (10 minutes or more).")
    parser.add_argument("--out", metavar="DIR", default="out/demo", help="output folder (default out/demo)")
    parser.add_argument("--seeds", type=int,
                        help=f"seeds for the comparison (default {QUICK['seeds']}; {FULL['seeds']} with --full)")
    parser.add_argument("--full", action="store_true",
                        help="the whole run: more HIL rounds, the comparison in distributed mode too")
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
                        "--out", str(out / "compare")]),
    ]
