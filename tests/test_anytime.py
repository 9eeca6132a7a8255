"""Anytime planning: a time limit runs the same search further, never to a worse plan."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planner.joint import plan_joint
from testbed.config.generate import random_scenario

pytestmark = pytest.mark.unit


class Ticks:
    """A clock that advances one second each time it is read: limits count evaluations, not time."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        self.now += 1.0
        return self.now


def _limited(problem, seconds):
    return dataclasses.replace(problem, budget=dataclasses.replace(problem.budget, time_limit_s=seconds))


def test_more_time_never_gives_a_worse_plan_and_enough_beats_the_budget():
    problem = random_scenario(16, 5).problem()
    default = plan_joint(problem)
    totals = []
    for ticks in (30, 120, 480, 3000):
        plan = plan_joint(_limited(problem, ticks), clock=Ticks())
        assert np.all(plan.energy_j >= problem.requirement_j * (1 - 1e-9))
        totals.append(plan.total_s)
    assert all(b <= a + 1e-9 for a, b in zip(totals, totals[1:]))
    # A limit longer than the budget's course runs that course first, then kicks on.
    assert totals[-1] <= default.total_s + 1e-9
    assert totals[0] > totals[-1]  # the shortest limit stopped the search early


def test_the_same_limit_in_evaluations_gives_the_same_plan():
    problem = _limited(random_scenario(12, 2).problem(), 200)
    a, b = plan_joint(problem, clock=Ticks()), plan_joint(problem, clock=Ticks())
    assert np.array_equal(a.anchors, b.anchors) and np.array_equal(a.dwell_s, b.dwell_s)


def test_a_limit_too_short_for_the_search_still_gives_the_first_plan_it_evaluates():
    problem = random_scenario(8, 1).problem()
    plan = plan_joint(_limited(problem, 0.5), clock=Ticks())
    assert np.all(plan.energy_j >= problem.requirement_j * (1 - 1e-9))
    assert plan.extra["evaluations"] == 1
