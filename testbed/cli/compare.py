"""`wetbed compare`: the scheme comparison: table, JSON and a bar chart (the paper's Fig. 5)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from planner.errors import BadInputError
from testbed.cli.common import (
    EXIT_OK,
    Subparsers,
    check_floor,
    check_one_wet_robot,
    check_scheme,
    check_speed,
    interruptible,
    scenario_arg,
    speed_arg,
    write_json,
)

if TYPE_CHECKING:
    from testbed.experiments.compare import Outcome

COMPARE_MODES = ("perfect", "centralized", "distributed")
# testbed.experiments.compare.ROWS, written out so that parsing the command line imports no planner.
ROWS = ("fixed", "visit-each", "sequential", "joint", "joint+hil", "exact", "uav")
FLEET_ROWS = ("joint", "split")  # testbed.experiments.compare.FLEET_ROWS
DESCRIPTION = ("Compare fixed, visit-each, sequential, joint, joint with HIL, exact (small instances) and the "
               "UAV (or the schemes of --schemes): in the perfect case (the plan's prediction), in centralized "
               "and in distributed mode (the UAV in the perfect case only); mission time mean and spread over "
               "the seeds, and energy spent. The jobs are a sweep on Dask (`wetbed sweep`): a LocalCluster, or --cluster; "
               "those already in DIR/jobs are not run again.")


def configure(commands: Subparsers, name: str) -> argparse.ArgumentParser:
    """The `compare` subparser."""
    parser = commands.add_parser(
        name, help="the scheme comparison: table, JSON and a bar chart (the paper's Fig. 5)",
        description=DESCRIPTION, parents=[scenario_arg(), speed_arg()])
    parser.add_argument("--seeds", type=int, default=5, help="seeds 1..N (default 5)")
    parser.add_argument("--out", metavar="DIR", help="where compare.json, compare.png and the logs go "
                                                      "(default out/SCENARIO-compare)")
    parser.add_argument("--modes", default=",".join(COMPARE_MODES), metavar="M,...",
                        help="which of perfect,centralized,distributed (default all three)")
    parser.add_argument("--schemes", default=",".join(ROWS), metavar="S,...",
                        help=f"the rows, in order (default {','.join(ROWS)}): these, or any scheme "
                             f"`wetbed plan` takes (installed or plug-in)")
    parser.add_argument("--cluster", metavar="tcp://HOST:PORT",
                        help="run the jobs on this Dask scheduler (default: a LocalCluster of this machine)")
    parser.add_argument("--workers", type=int, metavar="N", help="the LocalCluster's workers (default one per core)")
    parser.add_argument("--hil-rounds", type=int, default=2, help="HIL rounds for joint+hil (default 2)")
    parser.add_argument("--fleet", metavar="N,...",
                        help="compare fleet sizes instead: makespan and energy spent for N WET robots each (the "
                             "scenario's starts first, then starts spread along the walls), joint fleet planning "
                             "against the split baseline (or --schemes)")
    return parser


def handle(args: argparse.Namespace) -> int:
    """Run every job, print the table, write compare.json and compare.png."""
    from testbed.config.scenario import load
    from testbed.experiments.compare import compare, summarise, table_text
    from testbed.viz.figures import plot_compare

    modes, schemes = _checked(args)
    fleet = _fleet_sizes(args.fleet)
    scenario = load(args.scenario)
    if fleet:
        schemes = schemes if args.schemes != ",".join(ROWS) else list(FLEET_ROWS)
        if unfit := [s for s in schemes if s in ("joint+hil", "uav", "exact")]:
            raise BadInputError(f"--fleet compares fleet schemes (joint, split, single) or a scheme each robot "
                                f"plans its region with; not {', '.join(unfit)}")
        for n in fleet:
            check_floor(scenario.with_fleet(n), range(1, args.seeds + 1))
    else:
        check_one_wet_robot(scenario, "compare", "fleet sizes are compared with --fleet N,...")
    if modes != ["perfect"] and not fleet:
        check_floor(scenario, range(1, args.seeds + 1))
    out = Path(args.out or f"out/{scenario.name}-compare")
    out.mkdir(parents=True, exist_ok=True)
    with interruptible("comparison interrupted"):
        outcomes = compare(scenario, seeds=args.seeds, modes=modes, out_dir=out, hil_rounds=args.hil_rounds,
                           speed=args.speed, progress=_progress, schemes=schemes, fleet=fleet,
                           cluster=args.cluster, workers=args.workers)
    summary = summarise(outcomes)
    what = "makespan by fleet size" if fleet else "mission time"
    print(f"\n{scenario.name}: {what} (mean ± spread over {_seeds(args.seeds)}) and energy spent")
    print(table_text(summary, modes))
    write_json(out / "compare.json", {"scenario": scenario.name, "seeds": args.seeds, "modes": modes,
                                      "schemes": summary})
    plot_compare(summary, modes, out / "compare.png", title=f"{scenario.name}: {what} by scheme "
                                                             f"({_seeds(args.seeds)})")
    print(f"table in {out / 'compare.json'}, chart in {out / 'compare.png'}, logs in {out / 'logs'}")
    return EXIT_OK


def _checked(args: argparse.Namespace) -> tuple[list[str], list[str]]:
    """--modes and --schemes as lists, or a BadInputError about the flags."""
    modes = [m for m in args.modes.split(",") if m]
    if any(m not in COMPARE_MODES for m in modes) or not modes or args.seeds < 1:
        raise BadInputError(f"--modes takes {','.join(COMPARE_MODES)} and --seeds at least 1")
    if args.workers is not None and (args.workers < 1 or args.cluster):
        raise BadInputError("--workers takes a count of at least 1, and only for the LocalCluster (not with --cluster)")
    if args.hil_rounds < 1:
        raise BadInputError(f"--hil-rounds must be at least 1, got {args.hil_rounds}")
    check_speed(args.speed)
    schemes = list(dict.fromkeys(s for s in args.schemes.split(",") if s))
    if not schemes:
        raise BadInputError("--schemes names no scheme")
    for scheme in schemes:
        if scheme not in ROWS:
            check_scheme(scheme, testbed=False)
    return modes, schemes


def _fleet_sizes(text: str | None) -> list[int]:
    """--fleet N,... as a list of sizes (none without the flag), or a BadInputError."""
    if text is None:
        return []
    try:
        sizes = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        sizes = []
    if not sizes or min(sizes) < 1:
        raise BadInputError(f"--fleet takes fleet sizes of at least 1, as 1,2,3,4; got {text!r}")
    return list(dict.fromkeys(sizes))


def _progress(outcome: Outcome, done: int, total: int) -> None:
    j = outcome.job
    value = "-" if outcome.mission_s is None else f"{outcome.mission_s:.1f} s"
    print(f"  [{done:>3}/{total}] {j.label:<11} {j.mode:<11} seed {j.seed}: {value} {outcome.note}", flush=True)


def _seeds(n: int) -> str:
    return f"{n} seed" if n == 1 else f"{n} seeds"
