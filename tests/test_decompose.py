"""Routes that end elsewhere than they start, and large floors planned by regions (planner/decompose.py)."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from planner.anchors import dbscan_clusters
from planner.decompose import CLUSTER_EPS_M, plan_decomposed, region_problems, split_regions
from planner.joint import plan_joint, tour_matrix
from planner.models import distances
from planner.plan import plan_from_json, plan_to_json
from planner.route import held_karp, tour_cost
from testbed.config.generate import random_scenario


def test_a_closed_tour_of_the_tour_matrix_costs_the_open_route_to_the_end():
    problem = dataclasses.replace(random_scenario(8, 1).problem(), end=np.array([3.0, 0.5]))
    points = np.array([[1.0, 1.0], [2.5, 3.0], [0.8, 2.2], [3.1, 1.4]])
    times = tour_matrix(problem, points)
    speed = problem.motion.velocity_mps
    costs = {}
    for order in itertools.permutations(range(1, 5)):
        route = np.vstack([problem.start, points[np.array(order) - 1], problem.end])
        costs[order] = float(np.linalg.norm(np.diff(route, axis=0), axis=1).sum()) / speed
        assert tour_cost(times, list(order)) == pytest.approx(costs[order])
    best, value = held_karp(times)
    assert value == pytest.approx(min(costs.values()))


def test_a_plan_to_an_end_charges_everyone_and_its_last_leg_goes_there():
    base = random_scenario(12, 2).problem()
    problem = dataclasses.replace(base, end=np.array([4.0, 4.0]))
    plan = plan_joint(problem)
    assert np.all(plan.energy_j >= problem.requirement_j * (1 - 1e-9))
    assert plan.legs_s[-1] == pytest.approx(distances(plan.anchors[-1:], problem.end[None])[0, 0] / plan.velocity_mps)
    back = plan_from_json(plan_to_json(plan), beams=problem.energy.codebook.size)
    assert np.allclose(back.home, [4.0, 4.0])
    assert plan_from_json(plan_to_json(plan_joint(base)), beams=3).end is None


def test_regions_partition_the_harvesters_without_cutting_a_cluster():
    problem = random_scenario(90, 3).problem()
    parts = split_regions(problem, 25)
    assert len(parts) == 4
    assert sorted(np.concatenate(parts).tolist()) == list(range(90))
    region_of = np.empty(90, int)
    for r, part in enumerate(parts):
        region_of[part] = r
    for cluster in dbscan_clusters(problem.harvesters, CLUSTER_EPS_M):
        assert len(set(region_of[cluster])) == 1
    # Chained, the regions' routes run start -> door -> ... -> door -> start.
    regions = region_problems(problem, parts)
    assert np.allclose(regions[0].start, problem.start) and np.allclose(regions[-1].home, problem.start)
    for a, b in zip(regions[:-1], regions[1:], strict=True):
        assert np.allclose(a.home, b.start)


@pytest.mark.process  # worker processes
def test_a_decomposed_plan_is_feasible_and_the_same_in_one_process_or_two():
    problem = random_scenario(36, 4).problem()
    one = plan_decomposed(problem, size=12, workers=1)
    assert one.extra["regions"] == 3
    assert np.all(one.energy_j >= problem.requirement_j * (1 - 1e-9))
    assert problem.anchor_is_allowed(one.anchors).all()
    # Every stop the regions chose is in the plan unless the one LP over all of them left it idle.
    assert len(one.anchors) <= sum(one.extra["region_stops"])
    two = plan_decomposed(problem, size=12, workers=2)
    assert np.array_equal(one.anchors, two.anchors) and np.array_equal(one.dwell_s, two.dwell_s)


@pytest.mark.process  # worker processes
def test_a_floor_with_obstacles_by_regions_is_feasible_clear_and_the_same_in_two_processes():
    from testbed.config.layouts import generate
    from testbed.config.scenario import loads

    problem = loads(generate("warehouse", 24, seed=3), file="<warehouse 24>").problem()
    one = plan_decomposed(problem, size=8, workers=1)
    assert one.extra["regions"] >= 3
    assert np.all(one.energy_j >= problem.requirement_j * (1 - 1e-9))
    assert problem.anchor_is_allowed(one.anchors).all()
    floor = problem.motion.floor
    for leg in one.paths:  # every leg round the shelves, clear by the robot's radius
        pts = np.asarray(leg)
        assert floor.clear(pts[:-1], pts[1:]).all()
    two = plan_decomposed(problem, size=8, workers=2)
    assert np.array_equal(one.anchors, two.anchors) and np.array_equal(one.dwell_s, two.dwell_s)
