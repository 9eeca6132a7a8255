"""The fleet planner: the makespan LP, balanced regions, plan/2 and its feasibility, joint against split."""

import json
import math
from dataclasses import replace

import jsonschema
import numpy as np
import pytest
from conftest import SCHEMAS

from planner.allocation import allocate_makespan
from planner.errors import BadInputError
from planner.fleet import balanced_regions, match_regions, plan_fleet
from planner.fleet_plan import FLEET_FORMAT, fleet_from_json, fleet_to_json
from planner.models import harvested_energy_j

STARTS = np.array([[0.5, 0.5], [9.5, 7.5]])


@pytest.fixture(scope="module")
def plan2_validator():
    """wetbed.plan/2 from the project's copy of its schema."""
    return jsonschema.Draft202012Validator(json.loads((SCHEMAS / "wetbed.plan2.json").read_text()))


@pytest.fixture(scope="module")
def small(paper20):
    """paper20's first 8 harvesters: a floor the search finishes in seconds."""
    p = paper20.problem()
    return replace(p, harvesters=p.harvesters[:8], requirement_j=p.requirement_j[:8])


@pytest.fixture(scope="module")
def fleets(small):
    """The three fleet schemes on the small floor with two robots."""
    return {scheme: plan_fleet(small, STARTS, scheme) for scheme in ("joint", "split", "single")}


def test_makespan_lp_against_a_hand_solution():
    # One harvester (needs 1), robot 0 travels 10 s, robot 1 20 s, each with one anchor giving 0.1/s:
    # T = (1 + 0.1 * 10 + 0.1 * 20) / 0.2 = 20 with robot 0 dwelling 10 s and robot 1 none.
    makespan, dwell = allocate_makespan(np.array([[0.1, 0.1]]), np.array([0, 1]), np.array([10.0, 20.0]))
    assert makespan == pytest.approx(20.0, abs=1e-6)
    np.testing.assert_allclose(dwell, [10.0, 0.0], atol=1e-6)
    # Robot 1 nearer: the dwell moves to it and the makespan balances both rows.
    makespan, dwell = allocate_makespan(np.array([[0.1, 0.1]]), np.array([0, 1]), np.array([10.0, 4.0]))
    assert makespan == pytest.approx((1 + 1.0 + 0.4) / 0.2, abs=1e-6)
    np.testing.assert_allclose(dwell, [makespan - 10.0, makespan - 4.0], atol=1e-6)
    # A harvester nothing reaches: no plan.
    makespan, dwell = allocate_makespan(np.array([[0.1], [0.0]]), np.array([0]), np.array([1.0]))
    assert math.isinf(makespan) and np.isnan(dwell).all()


def test_balanced_regions_partition_the_floor_evenly():
    points = np.random.default_rng(3).uniform(0, 10, (23, 2))
    regions = balanced_regions(points, 4, seed=1)
    sizes = sorted(len(r) for r in regions)
    assert sizes[-1] - sizes[0] <= 1 and sum(sizes) == 23
    assert sorted(np.concatenate(regions).tolist()) == list(range(23))
    starts = np.array([[0.0, 0.0], [10.0, 10.0], [0.0, 10.0], [10.0, 0.0]])
    matched = match_regions(starts, points, regions)
    centres = np.array([points[r].mean(axis=0) for r in matched])
    own = np.linalg.norm(centres - starts, axis=1).sum()
    # The matching is a minimum: no swap of two robots' regions shortens the starts' distances.
    for i in range(4):
        for j in range(i + 1, 4):
            swapped = centres.copy()
            swapped[[i, j]] = swapped[[j, i]]
            assert own <= np.linalg.norm(swapped - starts, axis=1).sum() + 1e-9
    # More robots than points: the extra robots get nothing.
    assert [len(r) for r in balanced_regions(points[:2], 3, seed=1)] == [1, 1, 0]


@pytest.mark.parametrize("scheme", ["joint", "split", "single"])
def test_every_fleet_plan_is_feasible_from_its_json(small, fleets, plan2_validator, scheme):
    data = json.loads(json.dumps(fleet_to_json(fleets[scheme])))
    plan2_validator.validate(data)
    assert data["format"] == FLEET_FORMAT and [t["robot"] for t in data["tours"]] == ["wet0", "wet1"]
    read = fleet_from_json(data, beams=small.energy.codebook.size, harvesters=len(small.harvesters))
    energy = sum(harvested_energy_j(small.planning_energy, small.harvesters, t.anchors, t.dwell_s)
                 for t in read.tours if len(t.anchors))
    assert np.all(energy >= small.requirement_j * (1 - 1e-9))
    np.testing.assert_allclose(energy, data["predicted"]["energy_j"], rtol=1e-9)
    for start, tour in zip(STARTS, data["tours"], strict=True):
        assert tour["start"] == list(start)
        assert len(tour["predicted"]["legs_s"]) == len(tour["stops"]) + 1
    assert data["predicted"]["makespan_s"] == pytest.approx(max(t["predicted"]["total_s"] for t in data["tours"]))


def test_joint_fleet_beats_the_split_baseline_and_one_robot(fleets):
    joint, split, single = fleets["joint"], fleets["split"], fleets["single"]
    assert joint.makespan_s <= split.makespan_s + 1e-9
    assert joint.makespan_s < single.makespan_s
    assert joint.extra["split_makespan_s"] == pytest.approx(split.makespan_s)
    assert single.tours[1].anchors.shape == (0, 2) and single.tours[1].total_s == 0.0


def test_one_robot_fleet_is_the_single_robot_plan(small):
    joint = plan_fleet(small, STARTS[:1], "joint")
    single = plan_fleet(small, STARTS[:1], "single")
    assert joint.makespan_s <= single.makespan_s + 1e-9


def test_the_fleet_plan_is_the_same_for_a_seed(small, fleets):
    again = plan_fleet(small, STARTS, "joint")
    assert fleet_to_json(again) == fleet_to_json(fleets["joint"])


@pytest.mark.parametrize("change, field", [
    (lambda d: d.update(format="wetbed.plan/1"), "format"),
    (lambda d: d["tours"][1].update(robot="wet7"), "tours[1].robot"),
    (lambda d: d.update(tours=[]), "tours"),
    (lambda d: d["tours"][0]["predicted"].pop("legs_s"), "legs_s"),
])
def test_a_malformed_fleet_plan_is_named(small, fleets, change, field):
    data = json.loads(json.dumps(fleet_to_json(fleets["split"])))
    change(data)
    with pytest.raises(BadInputError, match=field.replace("[", r"\[").replace("]", r"\]")):
        fleet_from_json(data, beams=small.energy.codebook.size)


def test_fleet_starts_keep_the_given_ones_and_spread_the_rest_along_the_walls(paper20):
    from testbed.config.starts import START_GAP_M, NoRoom, fleet_starts

    h = paper20.harvester_array()
    starts = fleet_starts(paper20.area.size_m, [(0.5, 0.5)], 4, h)
    assert starts[0] == (0.5, 0.5) and len(starts) == 4
    assert starts == fleet_starts(paper20.area.size_m, [(0.5, 0.5)], 4, h)
    points = np.array(starts)
    w, ht = paper20.area.size_m
    for x, y in points[1:]:  # on the border START_GAP_M in from the walls
        assert min(abs(x - START_GAP_M), abs(x - (w - START_GAP_M)), abs(y - START_GAP_M),
                   abs(y - (ht - START_GAP_M))) < 1e-9
        assert np.min(np.linalg.norm(h - (x, y), axis=1)) > START_GAP_M
    gaps = np.linalg.norm(points[:, None] - points[None], axis=-1)[np.triu_indices(4, 1)]
    assert gaps.min() > 2 * START_GAP_M
    assert fleet_starts(paper20.area.size_m, starts, 2, h) == starts[:2]
    with pytest.raises(NoRoom):
        fleet_starts((2.0, 2.0), [(0.5, 0.5)], 3, np.zeros((0, 2)))
