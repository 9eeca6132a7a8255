"""A scheme plug-in: the joint planner's anchors, visited nearest-first instead of on the best tour.

A scheme is a function (problem: planner.Problem, *, seed: int) -> planner.Plan. Use it from the
command line, or from Python through testbed.make_plan:

    .venv/bin/wetbed plan scenarios/paper20.toml --scheme examples/custom_scheme.py:nearest_first
    .venv/bin/python examples/custom_scheme.py scenarios/paper20.toml
"""

import sys

import numpy as np

import planner
import testbed


def nearest_first(problem: planner.Problem, *, seed: int) -> planner.Plan:
    """The joint plan's stops and dwells, reordered greedily: always drive to the nearest unvisited stop."""
    joint = planner.plan_scheme("joint", problem, seed=seed)
    order, here, left = [], np.asarray(problem.start, float), list(range(len(joint.anchors)))
    while left:
        nearest = min(left, key=lambda i: float(np.linalg.norm(joint.anchors[i] - here)))
        order.append(nearest)
        left.remove(nearest)
        here = joint.anchors[nearest]
    return planner.make_plan(problem, "nearest-first", joint.anchors[order], joint.dwell_s[order])


if __name__ == "__main__":
    scenario = testbed.load_scenario(sys.argv[1] if len(sys.argv) > 1 else "scenarios/paper20.toml")
    joint = testbed.make_plan(scenario, "joint")
    greedy = testbed.make_plan(scenario, f"{__file__}:nearest_first")
    print(f"joint: {joint.total_s:.1f} s; nearest-first ({greedy.scheme}): {greedy.total_s:.1f} s, "
          f"{greedy.total_s / joint.total_s - 1:+.1%}")
