"""The MILP of problem P against brute force on tiny instances, and its edge cases."""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest
from scipy.optimize import linprog

from planner import exact
from planner.exact import DWELL_FLOOR_S, solve_exact
from planner.models import Channel, Codebook, EnergyModel, HarvesterCurve, MotionModel, motion_times
from planner.problem import Problem

ENERGY = EnergyModel(3.0, Channel(), HarvesterCurve(), Codebook())


def make_problem(
    seed: int, k: int, m: int, size_m: float = 4.0, motion: MotionModel | None = None
) -> tuple[Problem, np.ndarray]:
    """K random harvesters in a square room, M random allowed candidate anchors, start in a corner."""
    rng = np.random.default_rng(seed)
    harvesters = rng.uniform(0.5, size_m - 0.5, (k, 2))
    problem = Problem(
        f"tiny{seed}",
        harvesters,
        rng.uniform(0.03, 0.09, k),
        np.array([0.4, 0.4]),
        (size_m, size_m),
        energy=ENERGY,
        motion=motion or MotionModel(0.2),
    )
    candidates: list[np.ndarray] = []
    while len(candidates) < m:
        point = rng.uniform(0.3, size_m - 0.3, 2)
        if problem.anchor_is_allowed(point)[0]:
            candidates.append(point)
    return problem, np.array(candidates)


def brute_force_s(problem: Problem, candidates: np.ndarray, floor_s: float = 0.0) -> float:
    """Least mission time over every nonempty anchor subset and visiting order, dwell by LP.

    `floor_s` asks every visited anchor to dwell at least that long in total."""
    power = problem.planning_energy.power_table(problem.harvesters, candidates)
    k, m, n = power.shape
    rate = power / problem.requirement_j[:, None, None]
    nodes = np.vstack([problem.start, candidates])
    times = motion_times(problem.motion, nodes, nodes)
    best = np.inf
    for size in range(1, m + 1):
        for subset in itertools.combinations(range(m), size):
            a_ub = -rate[:, subset, :].reshape(k, -1)
            b_ub = -np.ones(k)
            if floor_s > 0:
                a_ub = np.vstack([a_ub, -np.kron(np.eye(size), np.ones(n))])
                b_ub = np.concatenate([b_ub, -np.full(size, floor_s)])
            lp = linprog(np.ones(size * n), A_ub=a_ub, b_ub=b_ub, bounds=(0, None), method="highs")
            if lp.status != 0:
                continue
            tour = min(
                sum(times[a, b] for a, b in itertools.pairwise((0, *(s + 1 for s in order), 0)))
                for order in itertools.permutations(subset)
            )
            best = min(best, tour + lp.fun)
    return float(best)


def assert_feasible(problem: Problem, plan) -> None:
    """Every harvester gets its requirement from the plan, with nonnegative dwell per beam."""
    assert np.all(plan.energy_j >= problem.requirement_j * (1 - 1e-9))
    assert np.all(plan.dwell_s >= 0)
    assert plan.dwell_s.shape == (len(plan.anchors), ENERGY.codebook.size)


@pytest.mark.parametrize(("seed", "k", "m"), [(1, 4, 5), (5, 5, 6), (8, 5, 6)])
def test_matches_brute_force(seed: int, k: int, m: int) -> None:
    problem, candidates = make_problem(seed, k, m)
    plan = solve_exact(problem, candidates)
    assert plan.extra["optimal"]
    assert plan.total_s == pytest.approx(brute_force_s(problem, candidates), rel=1e-6)
    assert plan.total_s == pytest.approx(plan.extra["objective_s"], rel=1e-6)
    assert_feasible(problem, plan)
    for anchor in plan.anchors:
        assert np.min(np.linalg.norm(candidates - anchor, axis=1)) < 1e-12


def test_matches_brute_force_with_asymmetric_measured_edges() -> None:
    problem, candidates = make_problem(6, 5, 6)
    nodes = np.vstack([problem.start, candidates])
    rng = np.random.default_rng(6)
    # Detours measured on every edge towards a higher-numbered node, one way only.
    edges = tuple(
        (
            tuple(nodes[i]),
            tuple(nodes[j]),
            float(np.linalg.norm(nodes[i] - nodes[j]) / 0.2 * rng.uniform(1.5, 3)),
        )
        for i in range(len(nodes))
        for j in range(i + 1, len(nodes))
    )
    problem = Problem(
        problem.name,
        problem.harvesters,
        problem.requirement_j,
        problem.start,
        problem.area_m,
        energy=ENERGY,
        motion=MotionModel(0.2, edges=edges),
    )
    times = motion_times(problem.motion, nodes, nodes)
    assert not np.allclose(times, times.T)
    plan = solve_exact(problem, candidates)
    assert plan.extra["optimal"]
    # The MILP dwells a little at every stop it drives through (planner.exact.DWELL_FLOOR_S).
    assert plan.total_s == pytest.approx(brute_force_s(problem, candidates, DWELL_FLOOR_S), rel=1e-6)
    assert_feasible(problem, plan)


@pytest.mark.parametrize("seed", [1, 2, 7])
def test_route_rows_alone_forbid_subtours(seed: int) -> None:
    # Without the cuts added before branching, the flow rows alone must keep the route one cycle
    # through the start (on these seeds dropping them lets the MILP close subtours).
    problem, candidates = make_problem(seed, 5, 6)
    rate = problem.planning_energy.power_table(problem.harvesters, candidates)
    rate = rate / problem.requirement_j[:, None, None]
    nodes = np.vstack([problem.start, candidates])
    times = motion_times(problem.motion, nodes, nodes)
    model = exact._build(times, rate, exact._heuristic(times, rate)[2])
    x, objective, _, status = model.lp.solve(relax=False, time_limit_s=30.0)
    assert status == 0
    visited = np.nonzero(x[model.v_cols] > 0.5)[0]
    assert sorted(exact._tour(model, x)) == sorted(visited)
    assert objective == pytest.approx(brute_force_s(problem, candidates, DWELL_FLOOR_S), rel=1e-6)


def test_unreachable_harvester_raises_naming_it() -> None:
    problem, candidates = make_problem(1, 4, 5)
    far = np.vstack([problem.harvesters, [[500.0, 500.0]]])
    problem = Problem("far", far, np.full(5, 0.02), problem.start, problem.area_m, ENERGY, problem.motion)
    with pytest.raises(ValueError, match=r"\[4\]"):
        solve_exact(problem, candidates)
    with pytest.raises(ValueError, match=r"\[0\].*\[1\]"):
        solve_exact(problem, np.zeros((0, 2)))


def test_nothing_required_stays_at_the_start() -> None:
    problem, candidates = make_problem(1, 4, 5)
    far = np.vstack([problem.harvesters, [[500.0, 500.0]]])
    # The unreachable harvester needs nothing, so it does not make the problem infeasible.
    problem = Problem("none", far, np.zeros(5), problem.start, problem.area_m, ENERGY, problem.motion)
    plan = solve_exact(problem, candidates)
    assert len(plan.anchors) == 0 and plan.total_s == 0.0 and plan.extra["optimal"]


def test_time_limit_still_returns_a_feasible_plan() -> None:
    problem, candidates = make_problem(5, 6, 12, size_m=6.0)
    began = time.perf_counter()
    plan = solve_exact(problem, candidates, time_limit_s=0.01)
    assert time.perf_counter() - began < 5.0
    assert_feasible(problem, plan)
    assert 0.0 <= plan.extra["mip_gap"] < np.inf
    assert plan.total_s == pytest.approx(plan.extra["objective_s"], rel=1e-6)
