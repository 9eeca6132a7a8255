"""Route and anchor building blocks against brute force and geometry."""

import itertools

import numpy as np
import pytest

from planner.allocation import allocate
from planner.anchors import candidate_anchors, chebyshev_centre, dbscan_clusters
from planner.models import bearings_deg, in_sector
from planner.route import held_karp, ortools_tour, solve_tour, tour_cost
from testbed.config.generate import random_scenario


def _times(n, seed, asymmetric=True):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0, 10, (n + 1, 2))
    t = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    if asymmetric:
        t = t + rng.uniform(0, 2, t.shape) * (1 - np.eye(n + 1))
    return t


@pytest.mark.parametrize("n", [1, 2, 5, 7])
def test_held_karp_matches_brute_force(n):
    t = _times(n, n)
    order, cost = held_karp(t)
    best = min(tour_cost(t, list(p)) for p in itertools.permutations(range(1, n + 1)))
    assert sorted(order) == list(range(1, n + 1))
    assert cost == pytest.approx(best) and tour_cost(t, order) == pytest.approx(best)


def test_ortools_tour_visits_everything_and_is_near_exact():
    t = _times(12, 3, asymmetric=False)
    _exact, best = held_karp(t)
    order, cost = ortools_tour(t)
    assert sorted(order) == list(range(1, 13))
    assert cost <= best * 1.05
    big = _times(30, 4, asymmetric=False)
    order, cost = solve_tour(big)
    assert sorted(order) == list(range(1, 31)) and cost == pytest.approx(tour_cost(big, order))


def test_chebyshev_centre_is_the_minimum_enclosing_circle():
    centre, radius = chebyshev_centre(np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 1.5]]))
    assert np.allclose(centre, [1.0, 5 / 12], atol=2e-3)
    assert radius == pytest.approx(13 / 12, rel=2e-3)


def test_beam_aware_centre_keeps_cluster_in_one_sector_with_clearance():
    pts = np.array([[3.0, 3.0], [3.4, 3.3], [3.1, 3.8], [2.7, 3.5]])
    for sector in [(-60.0, 60.0), (60.0, 180.0), (180.0, 300.0)]:
        centre, radius = chebyshev_centre(pts, sector_deg=sector, clearance_m=0.35)
        assert in_sector(bearings_deg(centre[None], pts)[:, 0], *sector).all()
        assert np.linalg.norm(pts - centre, axis=1).min() >= 0.35 - 1e-6
        omni = chebyshev_centre(pts)[1]
        assert radius >= omni - 1e-6


def test_dbscan_outliers_become_singletons():
    pts = np.array([[0, 0], [0.2, 0], [0.1, 0.2], [5, 5], [9, 1]], float)
    clusters = dbscan_clusters(pts, 0.5)
    assert sorted(len(c) for c in clusters) == [1, 1, 3]
    assert sorted(int(i) for c in clusters for i in c) == [0, 1, 2, 3, 4]


def test_candidates_are_reachable_and_rich():
    problem = random_scenario(12, 5).problem()
    cands = candidate_anchors(problem)
    assert problem.anchor_is_allowed(cands.points).all()
    assert {"chebyshev-beam", "ring", "grid"} <= set(cands.kinds)
    assert len(cands.points) > 5 * len(problem.harvesters)
    assert all(init for init in cands.initial)


def test_one_stop_start_is_the_centre_that_charges_quickest():
    # random12-s9: every harvester fits one beam from beside the group, which charges them far
    # sooner than the omnidirectional centre in their middle, which needs every beam.
    problem = random_scenario(12, 9).problem()
    cands = candidate_anchors(problem)
    singles = sorted({init for init in cands.initial if len(init) == 1})
    assert {cands.kinds[i] for (i,) in singles} == {"chebyshev", "chebyshev-beam"}
    table = problem.planning_energy.power_table(problem.harvesters, cands.points)

    def dwell(i):
        return allocate(table[:, i:i + 1, :], problem.requirement_j).total_s

    (omni,) = [i for (i,) in singles if cands.kinds[i] == "chebyshev"]
    (beam,) = [i for (i,) in singles if cands.kinds[i] == "chebyshev-beam"]
    assert dwell(beam) < 0.8 * dwell(omni)


def test_the_warm_started_lp_pool_gives_each_subset_the_cold_lp_s_optimum():
    from planner.allocation import DwellLp, allocate_normalised

    problem = random_scenario(20, 3).problem()
    cands = candidate_anchors(problem).points
    rate = problem.planning_energy.power_table(problem.harvesters, cands) / problem.requirement_j[:, None, None]
    k, m, n = rate.shape
    pool = DwellLp(k)
    pool.add(rate.reshape(k, m * n))
    rng = np.random.default_rng(5)
    solved = 0
    # Subsets one after another, each warm-started from the last basis: the same value as a fresh LP.
    for _ in range(25):
        chosen = np.sort(rng.choice(m, size=rng.integers(3, 12), replace=False))
        cold = allocate_normalised(rate[:, chosen, :].reshape(k, -1), (len(chosen), n))
        columns = (chosen[:, None] * n + np.arange(n)[None, :]).ravel()
        value, dwell, duals = pool.solve(columns)
        if not np.isfinite(cold.total_s):
            assert not np.isfinite(value)
            continue
        solved += 1
        assert value == pytest.approx(cold.total_s, rel=1e-7)
        assert np.all(rate[:, chosen, :].reshape(k, -1) @ dwell >= 1.0 - 1e-7)
    assert solved >= 5


def test_a_long_tour_improved_window_by_window_keeps_every_stop_and_only_shortens():
    from planner.route import windowed_tour

    rng = np.random.default_rng(3)
    # Stops along a line, each window's order scrambled: a good global shape, bad local order.
    pts = np.vstack([[0.0, 0.0], np.column_stack([np.arange(1, 61) * 0.5, rng.uniform(-0.3, 0.3, 60)])])
    times = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    given = [i for block in np.array_split(np.arange(1, 61), 6) for i in rng.permutation(block)]
    better = windowed_tour(times, [int(i) for i in given], window=12)
    assert sorted(better) == list(range(1, 61))
    assert tour_cost(times, better) < 0.8 * tour_cost(times, given)
    # From a good tour it never gets longer.
    along = list(range(1, 61))
    assert tour_cost(times, windowed_tour(times, along, window=12)) <= tour_cost(times, along)
