"""HIL refits against synthetic rounds whose true models are known, and the next round's plan."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from planner.anchors import candidate_anchors
from planner.hil import (
    Measurements,
    combine,
    plan_changed,
    refine_candidates,
    refit,
    refit_energy,
    refit_motion,
)
from planner.joint import finish, plan_joint
from planner.models import (
    Channel,
    Codebook,
    EnergyModel,
    HarvesterCurve,
    MotionModel,
    PaceGrid,
    bearings_deg,
    harvested_energy_j,
    harvested_power_w,
    in_sector,
    motion_times,
    received_power_w,
)
from planner.problem import Problem, SearchBudget

V = 0.2
ENERGY = EnergyModel(3.0, Channel(), HarvesterCurve(), Codebook())
WORLD_CHANNEL = Channel(exponent=2.0)
INFLATION, OVERHEAD_S = 1.4, 3.0


def world_leg_s(a: np.ndarray, b: np.ndarray) -> float:
    """The synthetic world's travel time: inflated distance plus a fixed overhead per leg."""
    return INFLATION * float(np.linalg.norm(np.asarray(b) - np.asarray(a))) / V + OVERHEAD_S


def chained_legs(points: np.ndarray, rng: np.random.Generator, noise: float = 0.01) -> list:
    """Legs between consecutive points, timed by the world with relative noise."""
    return [(tuple(a), tuple(b), world_leg_s(a, b) * (1 + rng.normal(0, noise)))
            for a, b in itertools.pairwise(points)]


def power_samples(rng: np.random.Generator, d: np.ndarray, curve: HarvesterCurve | None = None,
                  noise: float = 0.01) -> Measurements:
    """Received and harvested power at distances d under the world channel, with relative noise."""
    p_in = received_power_w(3.0, WORLD_CHANNEL, d) * (1 + rng.normal(0, noise, d.shape))
    p_dc = harvested_power_w(curve or HarvesterCurve(), p_in) * (1 + rng.normal(0, noise, d.shape))
    return Measurements(distances_m=d, p_in_w=p_in, p_dc_w=p_dc)


def six_problem(layout: str = "clusters") -> Problem:
    """Six harvesters in three pairs (a plan of several stops), or on a ring (charged from afar)."""
    if layout == "clusters":
        h = np.array([[1.2, 1.0], [1.6, 1.3], [6.8, 1.1], [7.1, 1.6], [3.8, 6.9], [4.3, 7.2]])
        size = 8.0
    else:
        ang = np.linspace(0, 2 * np.pi, 6, endpoint=False) + 0.3
        h = np.c_[3 + 2.0 * np.cos(ang), 3 + 2.0 * np.sin(ang)]
        size = 6.0
    return Problem(layout, h, np.full(6, 0.02), np.array([0.4, 0.4]), (size, size), ENERGY,
                   MotionModel(V), budget=SearchBudget(kicks=2, moves_per_pass=3))


def round_measurements(problem: Problem, plan, rng: np.random.Generator) -> Measurements:
    """What the world measures while executing `plan`: its legs, and power at harvesters in beam."""
    stops = np.vstack([problem.start, plan.anchors, problem.start])
    d = []
    for anchor, dwell in zip(plan.anchors, plan.dwell_s, strict=True):
        bearing = bearings_deg(anchor[None], problem.harvesters)[:, 0]
        for n, (lo, hi) in enumerate(problem.energy.codebook.sectors_deg):
            if dwell[n] > 0:
                hit = in_sector(bearing, lo, hi)
                d.append(np.linalg.norm(problem.harvesters[hit] - anchor, axis=1))
    dist = np.repeat(np.concatenate(d), 20)  # 20 samples per harvester and dwell, as a log would hold
    samples = power_samples(rng, dist)
    return dataclasses.replace(samples, legs=tuple(chained_legs(stops, rng)))


def undriven_mask(points: np.ndarray, legs: list) -> np.ndarray:
    """Pairs (i, j), i != j, not driven in either direction."""
    mask = ~np.eye(len(points), dtype=bool)
    for a, b, _ in legs:
        i = int(np.argmin(np.linalg.norm(points - a, axis=1)))
        j = int(np.argmin(np.linalg.norm(points - b, axis=1)))
        mask[i, j] = mask[j, i] = False
    return mask


def test_refit_motion_recovers_inflation_and_overhead():
    rng = np.random.default_rng(3)
    pts = rng.uniform(0.5, 4.5, (14, 2))
    legs = chained_legs(pts[:9], rng)
    refined = refit_motion(MotionModel(V), Measurements(legs=legs))
    assert refined.scale == pytest.approx(INFLATION, abs=0.03)
    assert refined.overhead_s == pytest.approx(OVERHEAD_S, abs=0.3)
    times = motion_times(refined, pts, pts)
    for i, (_, _, s) in enumerate(legs):
        assert times[i, i + 1] == s  # driven: exactly what was measured
        assert times[i + 1, i] == s  # and its reverse, so a tour and its reverse cost the same
    truth = np.array([[world_leg_s(a, b) if i != j else 0.0 for j, b in enumerate(pts)]
                      for i, a in enumerate(pts)])
    mask = undriven_mask(pts, legs)
    assert np.max(np.abs(times[mask] / truth[mask] - 1)) < 0.03
    # The factor alone (the paper's "multiply by 1.5") misses short edges badly: the overhead pays.
    factor_only = motion_times(refit_motion(MotionModel(V), Measurements(legs=legs), overhead=False), pts, pts)
    assert np.max(np.abs(factor_only[mask] / truth[mask] - 1)) > 0.15
    assert np.allclose(np.diag(times), 0.0)


def test_refit_motion_without_overhead_learns_the_factor():
    rng = np.random.default_rng(4)
    pts = rng.uniform(0.5, 4.5, (8, 2))
    legs = [(tuple(a), tuple(b), 1.5 * np.linalg.norm(b - a) / V) for a, b in itertools.pairwise(pts)]
    refined = refit_motion(MotionModel(V), Measurements(legs=legs))
    assert refined.overhead_s == pytest.approx(0.0, abs=1e-3)  # a world without one gets none
    assert refined.scale == pytest.approx(1.5, rel=1e-4)
    # Two legs are too few for an overhead: the factor only.
    few = refit_motion(MotionModel(V), Measurements(legs=chained_legs(pts[:3], rng)))
    assert few.overhead_s == 0.0 and few.scale > INFLATION


def test_refit_motion_keeps_old_edges_and_replaces_redriven_ones():
    rng = np.random.default_rng(5)
    pts = rng.uniform(0.5, 4.5, (10, 2))
    first = refit_motion(MotionModel(V), Measurements(legs=chained_legs(pts[:6], rng)))
    assert refit_motion(first, Measurements()) is first
    again = [(tuple(pts[0]), tuple(pts[1]), 99.0), *chained_legs(pts[5:], rng)]
    second = refit_motion(first, Measurements(legs=again))
    times = motion_times(second, pts, pts)
    assert times[0, 1] == 99.0 and times[1, 0] == 99.0  # the mirror follows the newest drive
    assert times[2, 3] == motion_times(first, pts, pts)[2, 3]  # from the first round, kept
    assert times[7, 8] == again[3][2]


def test_motion_times_with_overhead_and_pace():
    pts = np.array([[0.5, 0.5], [3.5, 0.5], [0.5, 3.5]])
    plain = motion_times(MotionModel(V), pts, pts)
    model = MotionModel(V, scale=1.2, overhead_s=2.0)
    assert np.allclose(motion_times(model, pts, pts), np.where(plain > 0, 1.2 * plain + 2.0, 0.0))
    assert motion_times(model.with_velocity(0.4), pts, pts)[0, 1] == pytest.approx((1.2 * 15 + 2.0) / 2)
    # Twice as slow in the row of cells along y = 0.5, normal elsewhere.
    grid = PaceGrid(1.0, tuple((2.0, 1.0, 1.0, 1.0) for _ in range(4)))
    paced = motion_times(MotionModel(V, pace=grid), pts, pts)
    assert paced[0, 1] == pytest.approx(2 * plain[0, 1])
    # Along x = 0.5 from y = 0.5 to 3.5: 0.5 m at pace 2, then 2.5 m at pace 1.
    assert paced[0, 2] == pytest.approx(plain[0, 2] * (0.5 * 2 + 2.5) / 3.0)
    assert paced[2, 0] == pytest.approx(paced[0, 2]) and np.allclose(np.diag(paced), 0.0)
    assert MotionModel(V) == MotionModel(V, overhead_s=0.0, pace=None)  # old behaviour by default


def test_pace_grid_learns_a_congested_region():
    rng = np.random.default_rng(6)
    slow = PaceGrid(0.25, tuple(tuple(2.5 if i < 10 and j < 10 else 1.2 for j in range(24)) for i in range(24)))
    world = MotionModel(V, overhead_s=2.0, pace=slow)
    pts = rng.uniform(0.3, 5.7, (61, 2))
    truth_legs = motion_times(world, pts, pts)
    legs = [(tuple(pts[i]), tuple(pts[i + 1]), truth_legs[i, i + 1] * (1 + rng.normal(0, 0.02)))
            for i in range(60)]
    m = Measurements(legs=legs)
    test = rng.uniform(0.3, 5.7, (40, 2))
    truth = motion_times(world, test, test)
    mask = ~np.eye(len(test), dtype=bool)

    def rms(model: MotionModel) -> float:
        return float(np.sqrt(np.mean((motion_times(model, test, test)[mask] / truth[mask] - 1) ** 2)))

    paced = refit_motion(MotionModel(V), m, pace_cell_m=1.0, extent_m=(6.0, 6.0))
    uniform = refit_motion(MotionModel(V), m)
    assert rms(paced) < 0.7 * rms(uniform)
    grid = np.asarray(paced.pace.pace)
    crossed = grid != 1.0  # cells no leg crosses stay at exactly 1
    lower_left, upper_right = grid[:2, :2][crossed[:2, :2]], grid[3:, 3:][crossed[3:, 3:]]
    assert lower_left.mean() > 1.4 * upper_right.mean()
    assert paced.overhead_s == pytest.approx(2.0, abs=0.5)


def test_refit_energy_recovers_a_known_exponent():
    rng = np.random.default_rng(7)
    d = rng.uniform(0.4, 4.0, 600)
    fitted = refit_energy(ENERGY, power_samples(rng, d))
    assert fitted.channel.exponent == pytest.approx(2.0, abs=0.05)
    assert fitted.channel.rx_gain_dbi == ENERGY.channel.rx_gain_dbi  # held, 1 m pathloss fitted
    grid = np.linspace(0.4, 4.0, 50)
    p_true = received_power_w(3.0, WORLD_CHANNEL, grid)
    assert np.max(np.abs(received_power_w(3.0, fitted.channel, grid) / p_true - 1)) < 0.02
    y = harvested_power_w(HarvesterCurve(), p_true)
    assert np.max(np.abs(harvested_power_w(fitted.curve, p_true) / y - 1)) < 0.02
    # A harvester unlike the datasheet's is learnt too, from the datasheet's curve as the start.
    other = HarvesterCurve(p_max_w=4.0e-3, p0_w=9e-5, tau=350.0, nu=0.1)
    learnt = refit_energy(ENERGY, power_samples(rng, d, other)).curve
    y_other = harvested_power_w(other, p_true)
    assert np.max(np.abs(harvested_power_w(HarvesterCurve(), p_true) / y_other - 1)) > 0.2
    assert np.max(np.abs(harvested_power_w(learnt, p_true) / y_other - 1)) < 0.02


def test_too_few_or_degenerate_samples_keep_the_old_models():
    rng = np.random.default_rng(8)
    few = power_samples(rng, rng.uniform(0.4, 4.0, 5))
    assert refit_energy(ENERGY, few) == ENERGY
    # Plenty of samples, but all at about 2 m: neither exponent nor curve is identifiable.
    narrow = power_samples(rng, rng.uniform(2.0, 2.1, 500))
    assert refit_energy(ENERGY, narrow) == ENERGY
    problem = six_problem()
    assert refit(problem, Measurements()).motion == problem.motion
    assert refit(problem, Measurements()).energy == problem.energy
    with pytest.raises(ValueError):
        Measurements(distances_m=[1.0, 2.0], p_in_w=[1e-3], p_dc_w=[1e-4])


def test_combine_concatenates_rounds():
    rng = np.random.default_rng(9)
    a = dataclasses.replace(power_samples(rng, np.array([1.0, 2.0])), legs=(((0, 0), (1, 0), 6.0),))
    b = power_samples(rng, np.array([3.0]))
    both = combine(a, b)
    assert len(both.legs) == 1 and len(both.distances_m) == 3
    assert np.array_equal(both.p_in_w, np.concatenate([a.p_in_w, b.p_in_w]))


@pytest.fixture(scope="module")
def rounds():
    """Round 1 planned with the ideal models, executed in the synthetic world, refitted, replanned
    as HIL replans (from last round's plan among the refined candidates)."""
    rng = np.random.default_rng(10)
    problem = six_problem("clusters")
    candidates = candidate_anchors(problem)
    first = plan_joint(problem, candidates)
    m = round_measurements(problem, first, rng)
    refined = refit(problem, m)
    second = plan_joint(refined, refine_candidates(refined, first, m, candidates))
    return problem, candidates, first, m, refined, second


def test_next_round_plans_with_the_refined_models(rounds):
    problem, _, first, _, refined, second = rounds
    assert len(first.legs_s) >= 4  # enough legs for the overhead
    assert refined.motion.overhead_s == pytest.approx(OVERHEAD_S, abs=0.5)
    assert refined.motion.scale == pytest.approx(INFLATION, abs=0.1)
    assert refined.energy.channel.exponent == pytest.approx(2.0, abs=0.05)
    # The new plan's legs are the refined model's: measured where driven, a + b d / v elsewhere.
    stops = np.vstack([problem.start, second.anchors, problem.start])
    assert np.allclose(second.legs_s, np.diagonal(motion_times(refined.motion, stops[:-1], stops[1:])))
    world = [world_leg_s(a, b) for a, b in itertools.pairwise(stops)]
    assert np.allclose(second.legs_s, world, rtol=0.04)
    straight = sum(np.linalg.norm(b - a) / V for a, b in itertools.pairwise(stops))
    assert second.motion_s > INFLATION * straight
    # The first plan, priced by the refined model, costs about the inflation more in motion.
    repriced = finish(refined, "joint", first.anchors)
    expected = INFLATION * first.motion_s + OVERHEAD_S * len(first.legs_s)
    assert repriced.motion_s == pytest.approx(expected, rel=0.04)
    assert second.total_s <= repriced.total_s * (1 + 1e-6)


@pytest.fixture(scope="module")
def ring_rounds():
    """As `rounds`, on the ring layout, whose harvesters are charged from beyond 1 m."""
    rng = np.random.default_rng(11)
    problem = six_problem("ring")
    candidates = candidate_anchors(problem)
    first = plan_joint(problem, candidates)
    refined = refit(problem, round_measurements(problem, first, rng))
    return problem, candidates, first, None, refined, plan_joint(refined, candidates)


def test_stronger_exponent_means_longer_dwell_and_a_plan_that_works(ring_rounds):
    problem, _, first, _, refined, second = ring_rounds
    world = dataclasses.replace(problem.planning_energy, channel=WORLD_CHANNEL)
    req = problem.requirement_j
    # The ideal plan falls short in the world (its harvesters are mostly beyond 1 m) ...
    short = harvested_energy_j(world, problem.harvesters, first.anchors, first.dwell_s)
    assert np.min(short / req) < 0.95
    # ... the same anchors need longer dwell under the refitted channel ...
    assert finish(refined, "joint", first.anchors).charging_s > 1.05 * first.charging_s
    assert second.charging_s > first.charging_s
    # ... and the refitted plan meets every requirement in the world.
    delivered = harvested_energy_j(world, problem.harvesters, second.anchors, second.dwell_s)
    assert np.min(delivered / req) > 0.98


def test_refine_candidates_warm_starts_and_detours(rounds):
    problem, candidates, first, m, _, _ = rounds
    # The second leg was slow: the robot bulged to its left round something on the line.
    i = 1
    a, b, s = m.legs[i]
    a_, b_ = np.asarray(a), np.asarray(b)
    normal = np.array([-(b_ - a_)[1], (b_ - a_)[0]]) / np.linalg.norm(b_ - a_)
    path = np.array([a_ + f * (b_ - a_) + 0.4 * np.sin(np.pi * f) * normal for f in np.linspace(0, 1, 30)])
    legs = list(m.legs)
    legs[i] = (a, b, 2.0 * s)
    paths = [np.vstack([p, q]) for p, q in itertools.pairwise(np.vstack([problem.start, first.anchors,
                                                                         problem.start]))]
    paths[i] = path
    slow = dataclasses.replace(m, legs=tuple(legs), paths=tuple(paths))
    # Least squares lets the one detour distort the fit; the robust loss recovers the world.
    plain = refit(problem, slow).motion
    assert abs(plain.scale - INFLATION) > 0.1 or abs(plain.overhead_s - OVERHEAD_S) > 0.5
    refined = refit(problem, slow, loss="soft_l1")
    assert refined.motion.scale == pytest.approx(INFLATION, abs=0.1)
    assert refined.motion.overhead_s == pytest.approx(OVERHEAD_S, abs=0.5)
    out = refine_candidates(refined, first, slow, candidates)
    n = len(candidates.points)
    assert np.array_equal(out.points[:n], candidates.points) and out.kinds[:n] == candidates.kinds
    assert out.initial[:-1] == candidates.initial
    warm = out.points[list(out.initial[-1])]
    assert len(warm) == len(first.anchors)
    assert np.all(np.min(np.linalg.norm(warm[:, None] - first.anchors[None], axis=-1), axis=0) < 0.02)
    assert problem.anchor_is_allowed(out.points[n:]).all()
    detours = out.points[n:][np.array(out.kinds[n:]) == "detour"]
    assert len(detours)
    # Every detour point lies beside an end of the slow leg, on the side the robot found room.
    side = (detours - a_) @ normal
    assert np.all(side > 0.1)
    # Shifted by at most 0.6 m, then perhaps pushed off a harvester by up to its clearance.
    reach = 0.6 + problem.min_anchor_clearance_m
    assert np.all(np.minimum(np.linalg.norm(detours - a_, axis=1), np.linalg.norm(detours - b_, axis=1)) < reach)
    again = plan_joint(refined, out)
    assert again.total_s <= finish(refined, "joint", first.anchors).total_s * (1 + 1e-6)


def test_plan_changed(rounds):
    _, _, first, _, _, second = rounds
    assert not plan_changed(first, first)
    nudged = dataclasses.replace(first, anchors=first.anchors + 0.01, dwell_s=first.dwell_s * 1.01)
    assert not plan_changed(first, nudged)
    assert plan_changed(first, dataclasses.replace(first, anchors=first.anchors + 0.2))
    assert plan_changed(first, dataclasses.replace(first, dwell_s=first.dwell_s * 1.2 + 1.0))
    assert plan_changed(first, second)
    if len(first.anchors) > 1:
        flipped = dataclasses.replace(first, anchors=first.anchors[::-1], dwell_s=first.dwell_s[::-1])
        assert plan_changed(first, flipped)
