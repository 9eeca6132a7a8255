"""ORCA: against RVO2 itself (pyrvo) on the same scenes, and on what RVO2 does not do (walls, discs, shares)."""

from __future__ import annotations

import math

import numpy as np
import pyrvo
import pytest

from agents.interface import Disc, Floor, Neighbour
from agents.orca import OrcaParams, orca_velocity
from planner.floor import convex_polygon

PARAMS = OrcaParams()
R = PARAMS.radius_m
DT = 0.1
# Far enough from every scene below that the walls never come within the obstacle range.
OPEN = Floor((20.0, 20.0))
CENTRE = np.array([10.0, 10.0])
# RVO2's own demos overlap by a few mm; that and float32 in pyrvo set these.
CLEARANCE_TOL = 0.01
ARRIVED_M = 0.05


def _preferred(positions: np.ndarray, goals: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """Toward the goal at max speed, slowing to land on it, plus noise that breaks symmetric deadlocks."""
    to_goal = goals - positions
    dist = np.linalg.norm(to_goal, axis=1, keepdims=True)
    speed = np.minimum(PARAMS.max_speed_mps, dist / DT)
    return to_goal / np.maximum(dist, 1e-9) * speed + noise


def _noise(steps: int, n: int, seed: int, magnitude: float = 0.02) -> np.ndarray:
    """Seeded perturbations of the preferred velocity, up to `magnitude` m/s in a random direction."""
    rng = np.random.default_rng(seed)
    angle = rng.uniform(0.0, 2.0 * math.pi, (steps, n))
    size = rng.uniform(0.0, magnitude, (steps, n))
    return np.stack([size * np.cos(angle), size * np.sin(angle)], axis=-1)


def simulate_ours(starts, goals, noise, floor=OPEN, params=PARAMS, responsibility=None):
    """Positions (steps+1, n, 2) and velocities (steps, n, 2) of agents all running our ORCA, p += v dt."""
    positions = [np.array(starts, dtype=float)]
    velocities = []
    goals = np.asarray(goals, dtype=float)
    v = np.zeros_like(positions[0])
    for step_noise in noise:
        p = positions[-1]
        pref = _preferred(p, goals, step_noise)
        ids = [str(i) for i in range(len(p))]
        new_v = np.array([
            orca_velocity(p[i], v[i], pref[i],
                          [Neighbour(ids[j], tuple(p[j]), tuple(v[j]), params.radius_m)
                           for j in range(len(p)) if j != i],
                          floor, params, responsibility)
            for i in range(len(p))])
        v = new_v
        velocities.append(v)
        positions.append(p + v * DT)
    return np.array(positions), np.array(velocities)


def simulate_rvo2(starts, goals, noise, params=PARAMS, obstacles=()):
    """The same scene stepped by RVO2 (pyrvo): positions (steps+1, n, 2) and velocities (steps, n, 2)."""
    sim = pyrvo.RVOSimulator(DT, params.neighbour_dist_m, params.max_neighbours, params.time_horizon_s,
                             params.obstacle_horizon_s, params.radius_m, params.max_speed_mps)
    for vertices in obstacles:
        sim.add_obstacle(vertices)
    sim.process_obstacles()
    for start in starts:
        sim.add_agent(tuple(start))
    n = len(starts)
    goals = np.asarray(goals, dtype=float)

    def state(getter):
        return np.array([getter(i).to_tuple() for i in range(n)])

    positions = [state(sim.get_agent_position)]
    velocities = []
    for step_noise in noise:
        pref = _preferred(positions[-1], goals, step_noise)
        for i in range(n):
            sim.set_agent_pref_velocity(i, tuple(pref[i]))
        sim.do_step()
        positions.append(state(sim.get_agent_position))
        velocities.append(state(sim.get_agent_velocity))
    return np.array(positions), np.array(velocities)


def min_separation(positions: np.ndarray) -> float:
    """The smallest centre distance between any two agents over the whole run."""
    diff = positions[:, :, None, :] - positions[:, None, :, :]
    dist = np.linalg.norm(diff, axis=-1)
    n = positions.shape[1]
    dist[:, np.arange(n), np.arange(n)] = np.inf
    return float(dist.min())


def arrival_times(positions: np.ndarray, goals) -> np.ndarray:
    """Per agent, the first time (s) it is within ARRIVED_M of its goal; inf if never."""
    dist = np.linalg.norm(positions - np.asarray(goals, dtype=float)[None], axis=-1)
    arrived = dist < ARRIVED_M
    return np.where(arrived.any(axis=0), arrived.argmax(axis=0) * DT, np.inf)


def _circle(n: int, radius: float):
    angles = 2.0 * math.pi * np.arange(n) / n
    starts = CENTRE + radius * np.column_stack([np.cos(angles), np.sin(angles)])
    return starts, 2.0 * CENTRE - starts


HEAD_ON = (np.array([[6.0, 10.0], [14.0, 10.0]]), np.array([[14.0, 10.0], [6.0, 10.0]]))
CROSSING = (np.array([[6.0, 10.0], [10.0, 6.0]]), np.array([[14.0, 10.0], [10.0, 14.0]]))
FOUR_WAY = (np.array([[6.0, 10.0], [10.0, 6.0], [14.0, 10.0], [10.0, 14.0]]),
            np.array([[14.0, 10.0], [10.0, 14.0], [6.0, 10.0], [10.0, 6.0]]))
CIRCLE8 = _circle(8, 4.0)

# Scene and steps. Both simulations see the same noise, so they stay within a few mm of each other
# (float32 in RVO2 is the only difference); the tolerances leave room for that to grow.
SCENES = {"head-on": (HEAD_ON, 600), "crossing": (CROSSING, 600), "four-way": (FOUR_WAY, 700),
          "circle8": (CIRCLE8, 900)}
TRAJECTORY_TOL_M = 0.02
ARRIVAL_TOL_S = 0.3
SEPARATION_TOL_M = 0.005


@pytest.mark.parametrize("name", list(SCENES))
def test_matches_rvo2_on_standard_scenes(name):
    (starts, goals), steps = SCENES[name]
    noise = _noise(steps, len(starts), seed=1)
    ours_p, ours_v = simulate_ours(starts, goals, noise)
    rvo_p, rvo_v = simulate_rvo2(starts, goals, noise)

    # Same state, same preferred velocities: the first step is the same computation, to float32.
    np.testing.assert_allclose(ours_v[0], rvo_v[0], atol=1e-4)
    assert np.abs(ours_p - rvo_p).max() < TRAJECTORY_TOL_M

    ours_arrival, rvo_arrival = arrival_times(ours_p, goals), arrival_times(rvo_p, goals)
    assert np.isfinite(ours_arrival).all(), f"{name}: not everyone arrived: {ours_arrival}"
    assert np.isfinite(rvo_arrival).all()
    np.testing.assert_allclose(ours_arrival, rvo_arrival, atol=ARRIVAL_TOL_S)

    ours_sep, rvo_sep = min_separation(ours_p), min_separation(rvo_p)
    assert ours_sep > 2 * R - CLEARANCE_TOL
    assert abs(ours_sep - rvo_sep) < SEPARATION_TOL_M


def test_matches_rvo2_single_step_on_random_crowds():
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(60):
        n = int(rng.integers(2, 11))
        positions: list[np.ndarray] = []
        while len(positions) < n:
            q = CENTRE + rng.uniform(-1.5, 1.5, 2)
            if all(np.linalg.norm(q - o) > 2 * R for o in positions):
                positions.append(q)
        p = np.array(positions)
        v = rng.uniform(-0.2, 0.2, (n, 2))
        pref = rng.uniform(-0.3, 0.3, (n, 2))

        sim = pyrvo.RVOSimulator(DT, PARAMS.neighbour_dist_m, PARAMS.max_neighbours, PARAMS.time_horizon_s,
                                 PARAMS.obstacle_horizon_s, PARAMS.radius_m, PARAMS.max_speed_mps)
        for i in range(n):
            sim.add_agent(tuple(p[i]), PARAMS.neighbour_dist_m, PARAMS.max_neighbours, PARAMS.time_horizon_s,
                          PARAMS.obstacle_horizon_s, PARAMS.radius_m, PARAMS.max_speed_mps, tuple(v[i]))
            sim.set_agent_pref_velocity(i, tuple(pref[i]))
        sim.do_step()
        for i in range(n):
            others = [Neighbour(str(j), tuple(p[j]), tuple(v[j]), R) for j in range(n) if j != i]
            ours = orca_velocity(p[i], v[i], pref[i], others, OPEN, PARAMS)
            np.testing.assert_allclose(ours, sim.get_agent_velocity(i).to_tuple(), atol=1e-3)
            checked += 1
    assert checked > 300


def test_wall_matches_rvo2_boundary_polygon():
    floor = Floor((10.0, 10.0))
    # RVO2 keeps agents inside an obstacle polygon whose vertices run clockwise.
    boundary = [(0.0, 0.0), (0.0, 10.0), (10.0, 10.0), (10.0, 0.0)]
    starts, goals = np.array([[1.0, 5.0]]), np.array([[-3.0, 9.0]])
    noise = np.zeros((300, 1, 2))
    ours_p, _ = simulate_ours(starts, goals, noise, floor=floor)
    rvo_p, _ = simulate_rvo2(starts, goals, noise, obstacles=[boundary])
    np.testing.assert_allclose(ours_p, rvo_p, atol=1e-4)
    assert ours_p[:, 0, 0].min() >= R - 1e-6


def test_disc_close_to_rvo2_polygon():
    centre, radius = (10.0, 10.0), 0.3
    # A 32-gon circumscribing the disc, counterclockwise as RVO2 wants obstacles.
    k = 32
    outer = radius / math.cos(math.pi / k)
    polygon = [(centre[0] + outer * math.cos(a), centre[1] + outer * math.sin(a))
               for a in 2.0 * math.pi * np.arange(k) / k]
    starts, goals = np.array([[7.0, 10.05]]), np.array([[13.0, 10.0]])
    noise = np.zeros((450, 1, 2))
    ours_p, _ = simulate_ours(starts, goals, noise, floor=Floor((20.0, 20.0), (Disc(centre, radius),)))
    rvo_p, _ = simulate_rvo2(starts, goals, noise, obstacles=[polygon])
    clearance = np.linalg.norm(ours_p[:, 0] - centre, axis=1) - radius
    assert clearance.min() > R - 1e-6
    assert abs(arrival_times(ours_p, goals)[0] - arrival_times(rvo_p, goals)[0]) < 1.0


@pytest.mark.parametrize("name", ["head-on", "oblique", "corner", "two robots"])
def test_polygon_matches_rvo2(name):
    """Convex polygons are RVO2's own obstacles: the same trajectories, step by step."""
    box = [(9.0, 9.5), (11.0, 9.5), (11.0, 10.5), (9.0, 10.5)]  # counter-clockwise
    triangle = [(12.0, 12.0), (13.5, 12.2), (12.4, 13.6)]
    starts, goals = {
        "head-on": ([[10.0, 7.0]], [[10.02, 13.0]]),
        "oblique": ([[7.0, 8.0]], [[13.0, 11.5]]),
        "corner": ([[8.0, 11.2]], [[14.0, 14.0]]),
        "two robots": ([[7.0, 10.9], [13.0, 11.1]], [[13.0, 10.9], [7.0, 11.1]]),
    }[name]
    starts, goals = np.array(starts), np.array(goals)
    noise = _noise(400, len(starts), seed=3, magnitude=0.0)
    floor = Floor((20.0, 20.0), polygons=(tuple(box), tuple(triangle)))
    ours_p, _ = simulate_ours(starts, goals, noise, floor=floor)
    rvo_p, _ = simulate_rvo2(starts, goals, noise, obstacles=[box, triangle])
    assert np.abs(ours_p - rvo_p).max() < TRAJECTORY_TOL_M
    for shape in (box, triangle):
        assert convex_polygon(shape).distance(ours_p.reshape(-1, 2)).min() > R - CLEARANCE_TOL
    # Head-on, ORCA alone stops in front of the box for good (RVO2 too): that is what paths are for.
    assert np.all(arrival_times(ours_p, goals) < np.inf) != (name == "head-on")


# --- Without the oracle -----------------------------------------------------------------------------------


def test_free_space_returns_preferred_capped_at_max_speed():
    v = orca_velocity((10.0, 10.0), (0.0, 0.0), (0.1, -0.05), [], OPEN, PARAMS)
    np.testing.assert_allclose(v, [0.1, -0.05])
    fast = orca_velocity((10.0, 10.0), (0.0, 0.0), (3.0, 4.0), [], OPEN, PARAMS)
    np.testing.assert_allclose(fast, [0.12, 0.16])
    assert fast.shape == (2,)


def test_head_on_pair_stays_apart_and_passes():
    starts, goals = HEAD_ON
    positions, velocities = simulate_ours(starts, goals, _noise(600, 2, seed=3))
    assert min_separation(positions) > 2 * R - CLEARANCE_TOL
    assert np.isfinite(arrival_times(positions, goals)).all()
    assert np.linalg.norm(velocities, axis=-1).max() <= PARAMS.max_speed_mps + 1e-9


def _predicted_miss(p, v, q, u, horizon_s: float) -> float:
    """The closest two bodies at p and q come within horizon_s if both keep velocities v and u."""
    d, w = q - p, v - u
    t = np.clip(d @ w / max(w @ w, 1e-12), 0.0, horizon_s)
    return float(np.linalg.norm(d - w * t))


def _against_oblivious(share: float) -> tuple[float, int]:
    """Driving past a robot that comes straight at us and never avoids, taking `share` of the avoidance.

    Returns the closest approach and the number of ticks whose chosen velocity is still on a collision
    course within the time horizon, should the other robot keep going as it does.
    """
    p, v = np.array([6.0, 10.0]), np.array([PARAMS.max_speed_mps, 0.0])
    goal = np.array([14.0, 10.0])
    q, u = np.array([9.0, 10.02]), np.array([-PARAMS.max_speed_mps, 0.0])
    closest, on_course = np.inf, 0
    for _ in range(500):
        to_goal = goal - p
        dist = np.linalg.norm(to_goal)
        pref = to_goal / max(dist, 1e-9) * min(PARAMS.max_speed_mps, dist / DT)
        other = Neighbour("oblivious", tuple(q), tuple(u), R)
        v = orca_velocity(p, v, pref, [other], OPEN, PARAMS, {"oblivious": share}, DT)
        on_course += _predicted_miss(p, v, q, u, PARAMS.time_horizon_s) < 2 * R - 1e-6
        p, q = p + v * DT, q + u * DT
        closest = min(closest, float(np.linalg.norm(p - q)))
    assert np.linalg.norm(p - goal) < ARRIVED_M
    return closest, on_course


def test_full_responsibility_avoids_a_robot_that_does_not_avoid():
    full_closest, full_on_course = _against_oblivious(1.0)
    assert full_closest > 2 * R - CLEARANCE_TOL
    # Every velocity it picks clears the other robot on its own.
    assert full_on_course == 0
    # Sharing half, each tick it leaves the other half to a robot that never does it, and so keeps
    # heading for a collision for a while (it catches up only by replanning at 10 Hz).
    _, half_on_course = _against_oblivious(0.5)
    assert half_on_course >= 10


def test_unlisted_neighbours_share_half():
    others = [Neighbour("a", (11.0, 10.0), (-0.2, 0.0), R)]
    default = orca_velocity((10.0, 10.0), (0.2, 0.0), (0.2, 0.0), others, OPEN, PARAMS)
    half = orca_velocity((10.0, 10.0), (0.2, 0.0), (0.2, 0.0), others, OPEN, PARAMS, {"b": 1.0, "a": 0.5})
    full = orca_velocity((10.0, 10.0), (0.2, 0.0), (0.2, 0.0), others, OPEN, PARAMS, {"a": 1.0})
    np.testing.assert_allclose(default, half)
    assert not np.allclose(full, half)


@pytest.mark.parametrize("start, pref, margin", [
    ((0.6, 2.5), (-0.2, 0.0), lambda p: p[0]),
    ((4.0, 4.4), (0.0, 0.2), lambda p: 5.0 - p[1]),
    ((0.6, 0.6), (-0.15, -0.15), lambda p: min(p[0], p[1])),
], ids=["left", "top", "corner"])
def test_wall_keeps_robot_a_radius_inside(start, pref, margin):
    floor = Floor((8.0, 5.0))
    p, v = np.array(start), np.zeros(2)
    margins = []
    for _ in range(200):
        v = orca_velocity(p, v, pref, [], floor, PARAMS)
        p = p + v * DT
        margins.append(margin(p))
    assert min(margins) >= R - 1e-6
    # It gets close rather than stopping early.
    assert margins[-1] < R + 0.01


def test_robot_inside_the_wall_margin_is_pushed_back():
    floor = Floor((8.0, 5.0))
    p, v = np.array([0.12, 2.5]), np.zeros(2)
    for _ in range(4):
        v = orca_velocity(p, v, (-0.2, 0.0), [], floor, PARAMS)
        # Getting out within one step would take 0.8 m/s: it leaves at max speed instead.
        np.testing.assert_allclose(v, [PARAMS.max_speed_mps, 0.0], atol=1e-9)
        p = p + v * DT
    assert p[0] >= R - 1e-6
    # Back on the margin, it holds there rather than heading out again.
    np.testing.assert_allclose(orca_velocity(p, v, (-0.2, 0.0), [], floor, PARAMS), [0.0, 0.0], atol=1e-6)


def test_harvester_in_the_way_is_avoided():
    centre = (10.0, 10.0)
    floor = Floor((20.0, 20.0), (Disc(centre, 0.3),))
    starts, goals = np.array([[7.0, 10.0]]), np.array([[13.0, 10.0]])
    positions, _ = simulate_ours(starts, goals, _noise(500, 1, seed=5, magnitude=0.01), floor=floor)
    clearance = np.linalg.norm(positions[:, 0] - np.array(centre), axis=1) - 0.3
    assert clearance.min() > R - 1e-6
    assert np.isfinite(arrival_times(positions, goals)).all()


def test_include_robots_false_ignores_robots_but_not_obstacles():
    blocker = [Neighbour("b", (10.5, 10.0), (0.0, 0.0), R)]
    pref = (0.2, 0.0)
    assert not np.allclose(orca_velocity((10.0, 10.0), (0.2, 0.0), pref, blocker, OPEN, PARAMS), pref)
    ignored = orca_velocity((10.0, 10.0), (0.2, 0.0), pref, blocker, OPEN, PARAMS, include_robots=False)
    np.testing.assert_allclose(ignored, pref)
    floor = Floor((20.0, 20.0), (Disc((10.6, 10.0), 0.2),))
    near_disc = orca_velocity((10.0, 10.0), (0.2, 0.0), pref, blocker, floor, PARAMS, include_robots=False)
    assert near_disc[0] < 0.19


def test_neighbour_range_and_count():
    near = Neighbour("near", (10.6, 10.0), (0.0, 0.0), R)
    second = Neighbour("second", (10.0, 10.7), (0.0, -0.1), R)
    far = Neighbour("far", (10.0 + PARAMS.neighbour_dist_m + 0.1, 10.0), (-0.2, 0.0), R)
    args = ((10.0, 10.0), (0.1, 0.05), (0.2, 0.0))
    one = OrcaParams(max_neighbours=1)
    np.testing.assert_allclose(orca_velocity(*args, [second, near, far], OPEN, one),
                               orca_velocity(*args, [near], OPEN, one))
    np.testing.assert_allclose(orca_velocity(*args, [near, second, far], OPEN, PARAMS),
                               orca_velocity(*args, [near, second], OPEN, PARAMS))
    assert not np.allclose(orca_velocity(*args, [near, second], OPEN, PARAMS),
                           orca_velocity(*args, [near], OPEN, PARAMS))


def test_overlapping_robots_separate():
    a, b = np.array([10.0, 10.0]), np.array([10.3, 10.0])
    va = orca_velocity(a, (0.0, 0.0), (0.0, 0.0), [Neighbour("b", tuple(b), (0.0, 0.0), R)], OPEN, PARAMS)
    # Parting within one step would take more than max speed: the fallback moves away as fast as allowed.
    assert va[0] < 0.0
    assert np.linalg.norm(va) == pytest.approx(PARAMS.max_speed_mps, rel=1e-6)
    positions, _ = simulate_ours([a, b], [a, b], np.zeros((30, 2, 2)))
    assert np.linalg.norm(positions[-1, 0] - positions[-1, 1]) > 2 * R - 1e-6


def test_crowd_stays_within_speed_and_floor():
    rng = np.random.default_rng(11)
    floor = Floor((4.0, 4.0), (Disc((2.0, 2.0), 0.25),))
    starts = np.array([[0.5 + 1.0 * (i % 3), 0.5 + 1.5 * (i // 3)] for i in range(6)])
    goals = starts[::-1] + rng.uniform(-0.1, 0.1, starts.shape)
    positions, velocities = simulate_ours(starts, goals, _noise(400, 6, seed=2), floor=floor)
    assert np.linalg.norm(velocities, axis=-1).max() <= PARAMS.max_speed_mps + 1e-9
    assert positions.min() >= R - 1e-6 and positions.max() <= 4.0 - R + 1e-6
    assert (np.linalg.norm(positions - np.array([2.0, 2.0]), axis=-1) - 0.25).min() > R - 1e-3
    assert min_separation(positions) > 2 * R - CLEARANCE_TOL
