"""Plans of every scheme, checked independently of the planner's own bookkeeping."""

import dataclasses
import itertools

import numpy as np
import pytest

from planner.anchors import Candidates, candidate_anchors
from planner.baselines import BeyondReachError, mission_energy_j, plan_fixed
from planner.exact import solve_exact
from planner.joint import plan_joint
from planner.models import bearings_deg, harvested_power_w, in_sector, received_power_w
from planner.plan import plan_to_json
from planner.reference import plan_grid_reference
from planner.schemes import SCHEMES, plan_scheme
from testbed.config.generate import random_scenario

FAST_SCHEMES = [s for s in SCHEMES if s != "exact"]


def recomputed_energy(scenario, plan_json):
    """Energy per harvester from the plan JSON alone and the models, beams narrowed by the margin."""
    h = scenario.harvester_array()
    margin = scenario.planner.beam_margin_deg
    energy = np.zeros(len(h))
    for stop in plan_json["stops"]:
        anchor = np.array(stop["anchor"])
        d = np.linalg.norm(h - anchor, axis=1)
        y = harvested_power_w(scenario.harvesters.model,
                              received_power_w(scenario.transmitter.power_w, scenario.channel, d))
        bearing = bearings_deg(anchor[None], h)[:, 0]
        for dwell in stop["dwell"]:
            lo, hi = scenario.transmitter.codebook.sectors_deg[dwell["beam"]]
            energy += dwell["seconds"] * y * in_sector(bearing, lo + margin, hi - margin)
    return energy


def check_plan(scenario, plan, validator):
    """The plan JSON is valid, feasible, reachable and internally consistent."""
    data = plan_to_json(plan, scenario.name)
    validator.validate(data)
    energy = recomputed_energy(scenario, data)
    assert np.all(energy >= scenario.harvesters.requirement_j * (1 - 1e-9)), energy
    assert np.allclose(energy, data["predicted"]["energy_j"], rtol=1e-9)
    pred = data["predicted"]
    assert len(pred["legs_s"]) == len(data["stops"]) + 1
    assert sum(pred["legs_s"]) == pytest.approx(pred["motion_s"])
    assert pred["total_s"] == pytest.approx(pred["motion_s"] + pred["charging_s"])
    stops = [np.array(data["start"])] + [np.array(s["anchor"]) for s in data["stops"]] + [np.array(data["start"])]
    legs = [np.linalg.norm(b - a) / data["velocity_mps"] for a, b in itertools.pairwise(stops)]
    assert np.allclose(legs, pred["legs_s"])
    if plan.scheme != "fixed":
        anchors = np.array([s["anchor"] for s in data["stops"]])
        d = np.linalg.norm(anchors[:, None] - scenario.harvester_array()[None], axis=-1)
        assert d.min() >= scenario.planner.min_anchor_clearance_m - 1e-9
    return data


@pytest.fixture(scope="module")
def paper20_plans(paper20):
    problem = paper20.problem()
    return {scheme: plan_scheme(scheme, problem) for scheme in FAST_SCHEMES}


@pytest.mark.parametrize("scheme", FAST_SCHEMES)
def test_paper20_plans_satisfy_every_harvester(paper20, paper20_plans, plan_validator, scheme):
    check_plan(paper20, paper20_plans[scheme], plan_validator)


def test_paper20_joint_beats_the_baselines(paper20_plans):
    joint = paper20_plans["joint"].total_s
    for other in ("sequential", "visit-each", "fixed"):
        assert joint < paper20_plans[other].total_s, other


def test_paper20_joint_motion_time_is_near_the_papers(paper20_plans):
    # The layout was chosen so (scenarios/paper20.toml); the paper's perfect case: 110.369 s.
    assert paper20_plans["joint"].motion_s == pytest.approx(110.369, rel=0.05)


def test_uav_flies_the_joint_plan_25_times_faster(paper20, paper20_plans):
    joint, uav = paper20_plans["joint"], paper20_plans["uav"]
    assert np.allclose(uav.anchors, joint.anchors) and np.allclose(uav.dwell_s, joint.dwell_s)
    assert uav.motion_s == pytest.approx(joint.motion_s * 0.2 / 5.0)
    problem = paper20.problem()
    assert mission_energy_j(problem, uav) == pytest.approx(100.0 * uav.total_s)
    assert mission_energy_j(problem, joint) == pytest.approx(9.3 * joint.total_s)


def test_random_scenarios_every_scheme_is_feasible_and_joint_wins_most(plan_validator):
    wins, seeds = 0, range(1, 7)
    for seed in seeds:
        scenario = random_scenario(10, seed, planner={"search_kicks": 3})
        problem = scenario.problem()
        plans = {s: plan_scheme(s, problem) for s in ("joint", "sequential", "visit-each", "fixed")}
        for plan in plans.values():
            check_plan(scenario, plan, plan_validator)
        wins += plans["joint"].total_s < min(plans["sequential"].total_s, plans["visit-each"].total_s)
    # Measured: the joint plan beats both on every one of these seeds.
    assert wins == len(seeds)


def test_joint_is_within_two_percent_of_the_exact_milp():
    gaps = []
    for seed in (1, 2, 3):
        problem = random_scenario(6, seed, size_m=5.0, planner={"search_kicks": 3}).problem()
        full = candidate_anchors(problem)
        # The MILP's candidates: the K-Chebyshev anchors plus a thinned selection of the rest.
        pick = sorted({i for init in full.initial for i in init} | set(range(0, len(full.points), 9)))[:18]
        cands = Candidates(full.points[pick], tuple(full.kinds[i] for i in pick),
                           tuple(tuple(pick.index(i) for i in init if i in pick) for init in full.initial))
        exact = solve_exact(problem, cands.points)
        assert exact.extra["optimal"]
        joint = plan_joint(problem, cands)
        gaps.append(joint.total_s / exact.total_s - 1.0)
    assert max(gaps) <= 0.02, gaps


@pytest.mark.parametrize("k, seed", [(8, 1), (12, 9)])
def test_joint_is_no_worse_than_a_grid_search(k, seed):
    # Both lost to the grid before shake kicks and quickest-centre starts (by 1.8% and 8.6%:
    # random12-s9 is charged best from one stop beside the floor's harvesters, all in one beam).
    problem = random_scenario(k, seed).problem()
    joint = plan_joint(problem)
    grid = plan_grid_reference(problem, spacing_m=0.5, kicks=40)
    assert joint.total_s <= grid.total_s * 1.001


def test_same_seed_same_plan(paper20, paper20_plans):
    again = plan_to_json(plan_joint(paper20.problem()), paper20.name)
    assert again == plan_to_json(paper20_plans["joint"], paper20.name)


def test_fixed_transmitter_reports_harvesters_beyond_reach():
    scenario = random_scenario(4, 1, size_m=40.0)
    problem = scenario.problem()
    problem = dataclasses.replace(problem, harvesters=np.vstack([problem.harvesters[:3], [[39.0, 39.0]]]),
                                  requirement_j=np.full(4, 0.02))
    with pytest.raises(BeyondReachError, match=r"harvesters.positions\[3\]"):
        plan_fixed(problem)
