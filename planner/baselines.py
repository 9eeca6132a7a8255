"""The schemes the joint plan is measured against: sequential, visit-each, fixed, UAV."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from planner.allocation import UnreachableHarvesterError
from planner.anchors import dbscan_clusters, kmeans, repair_anchor
from planner.joint import finish
from planner.plan import Plan, make_plan
from planner.problem import Problem


class BeyondReachError(UnreachableHarvesterError):
    """A fixed transmitter cannot charge some harvester at all (below the EH's sensitivity)."""

    exit_code = 1  # the scenario is fine; this scheme cannot serve it

    def __init__(self, indices: list[int]):
        super().__init__(indices)
        names = ", ".join(f"harvesters.positions[{i}]" for i in indices)
        self.args = ((f"a transmitter fixed at the start cannot charge {names}: beyond reach "
                     "(received power below the harvester's sensitivity)"),)


def sequential_clusters(problem: Problem) -> int:
    """How many clusters the conventional pipeline uses: DBSCAN's count at the middle radius."""
    eps = sorted(problem.dbscan_eps_m)[len(problem.dbscan_eps_m) // 2]
    return len(dbscan_clusters(problem.harvesters, eps))


def plan_sequential(problem: Problem) -> Plan:
    """The conventional four steps: k-means anchors, visit all of them, route, then dwell."""
    t0 = time.perf_counter()
    k = min(sequential_clusters(problem), len(problem.harvesters))
    km = kmeans(problem.harvesters, k, problem.seed, n_init=10)
    repaired = [repair_anchor(problem, c) for c in km.cluster_centers_]
    anchors = np.array([a for a in repaired if a is not None])
    return finish(problem, "sequential", anchors, t0=t0, extra={"clusters": k})


def plan_visit_each(problem: Problem) -> Plan:
    """Stop beside every harvester, on the side facing the harvesters' centroid."""
    t0 = time.perf_counter()
    centroid = problem.harvesters.mean(axis=0)
    middles = np.radians(problem.planning_energy.codebook.middles_deg())
    back = np.stack([np.cos(middles), np.sin(middles)], axis=1) * (problem.min_anchor_clearance_m + 0.05)
    anchors = []
    for h in problem.harvesters:
        options = [repair_anchor(problem, h - b) for b in back]
        options = [o for o in options if o is not None]
        anchors.append(min(options, key=lambda o: np.linalg.norm(o - centroid)))
    return finish(problem, "visit-each", np.array(anchors), t0=t0)


def plan_fixed(problem: Problem) -> Plan:
    """The transmitter never leaves the start and turns through its beams."""
    t0 = time.perf_counter()
    try:
        return finish(problem, "fixed", np.asarray(problem.start, float)[None, :], t0=t0)
    except UnreachableHarvesterError as err:
        raise BeyondReachError(err.indices) from None


def plan_uav(problem: Problem, joint: Plan) -> Plan:
    """The joint plan's route and dwell flown at the UAV's speed (the paper's flying transmitter)."""
    # A flying transmitter has no wheels to turn on: the kinematic model is the ground robot's.
    motion = replace(problem.motion.with_velocity(problem.uav_speed_mps), kinematics=None)
    return make_plan(problem, "uav", joint.anchors, joint.dwell_s, motion=motion,
                     candidates=joint.candidates, solve_s=joint.solve_s)


def mission_energy_j(problem: Problem, plan: Plan) -> float:
    """Energy the charger spends on the mission: propulsion for the UAV, motion power for robots."""
    power = problem.uav_power_w if plan.scheme == "uav" else problem.motion_power_w
    return power * plan.total_s
