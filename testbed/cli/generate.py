"""`wetbed generate`: write a scenario file of a floor layout (uniform, clustered, warehouse, office)."""

from __future__ import annotations

import argparse
from pathlib import Path

from planner.errors import BadInputError
from testbed.cli.common import EXIT_OK, Subparsers

LAYOUT_HELP = ("uniform: harvesters spread over an empty floor; clustered: in clusters of about 4; warehouse: "
               "rows of shelves and aisles, harvesters on the shelves' faces; office: rooms with doors on a "
               "corridor, harvesters in the rooms and the corridor")


def configure(commands: Subparsers, name: str) -> argparse.ArgumentParser:
    """The `generate` subparser."""
    from testbed.config.layouts import LAYOUTS

    parser = commands.add_parser(
        name, help="write a scenario file of a floor layout",
        description="Write a scenario file: a floor of the given layout with its obstacles, harvesters kept "
                    "apart, off obstacles and each reachable by the WET robot, and noncooperative robots. "
                    "The same arguments write the same bytes; the file loads, plans and runs as any "
                    "scenario (edit it freely).")
    parser.add_argument("layout", choices=LAYOUTS, metavar="LAYOUT", help=LAYOUT_HELP)
    parser.add_argument("--harvesters", type=int, required=True, metavar="N", help="how many harvesters")
    parser.add_argument("--noncooperative", type=int, default=0, metavar="M",
                        help="how many noncooperative robots (default 0)")
    parser.add_argument("--size", type=float, nargs=2, metavar=("W", "H"),
                        help="floor width and height in metres (default: paper20's density, 0.2 "
                             "harvesters per square metre, at least the layout's smallest floor)")
    parser.add_argument("--seed", type=int, default=1, help="seed of every random choice (default 1)")
    parser.add_argument("--out", required=True, metavar="FILE.toml", help="where to write the scenario")
    return parser


def handle(args: argparse.Namespace) -> int:
    """Generate, check that it loads, write."""
    from testbed.config.layouts import generate
    from testbed.config.scenario import loads

    if args.seed < 0:
        raise BadInputError(f"--seed: expected an integer >= 0, got {args.seed}")
    text = generate(args.layout, args.harvesters, noncooperative=args.noncooperative,
                    size_m=tuple(args.size) if args.size else None, seed=args.seed)
    scenario = loads(text, args.out)  # a layout too small for its robots is bad input, named here
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    print(f"{args.out}: {scenario.name}, {scenario.area.size_m[0]:g} m x {scenario.area.size_m[1]:g} m, "
          f"{len(scenario.harvesters.positions)} harvesters, {len(scenario.obstacles)} obstacles, "
          f"{scenario.noncooperative.count} noncooperative robots")
    return EXIT_OK
