"""Plan a scenario with a built-in scheme, print the plan and draw it.

    .venv/bin/python examples/plan_and_plot.py scenarios/paper20.toml --scheme joint --out route.png
"""

import argparse

import testbed
from testbed.viz.figures import plot_plan


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("scenario", help="scenario TOML file")
    parser.add_argument("--scheme", default="joint", help="a built-in scheme or a plug-in (module:function)")
    parser.add_argument("--out", default="route.png", help="where to draw the plan (PNG)")
    args = parser.parse_args()

    scenario = testbed.load_scenario(args.scenario)
    plan = testbed.make_plan(scenario, args.scheme)
    print(f"{scenario.name}: {plan.scheme}, {len(plan.anchors)} stops, motion {plan.motion_s:.1f} s + "
          f"charging {plan.charging_s:.1f} s = {plan.total_s:.1f} s")
    for i, (anchor, dwell) in enumerate(zip(plan.anchors, plan.dwell_s), start=1):
        beams = ", ".join(f"beam {b}: {s:.1f} s" for b, s in enumerate(dwell) if s > 0)
        print(f"  stop {i}: ({anchor[0]:.2f}, {anchor[1]:.2f})  {beams}")
    plot_plan(scenario.problem(), plan, args.out, title=f"{scenario.name}: {plan.scheme}")
    print(f"figure written to {args.out}")


if __name__ == "__main__":
    main()
