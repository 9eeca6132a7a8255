"""Conformance of every agent to the Agent interface, and each agent's behaviour without physics.

Like PettingZoo's API tests: any agent the roster builds must pass these, whichever runner drives it.
"""

import itertools
import math

import numpy as np
import pytest

from agents.drive import DriveLimits
from agents.interface import Agent, AgentEvent, Command, Neighbour, Observation
from agents.noncooperative import NoncooperativeAgent, WanderConfig
from planner.plan import plan_to_json
from planner.schemes import plan_scheme
from testbed.config.roster import floor_of, make_agent, robot_ids, robot_starts
from testbed.config.scenario import scenario_from_dict

SCENARIO = scenario_from_dict({
    "name": "agents", "seed": 5, "area": {"size_m": [5.0, 5.0]}, "wet_robot": {"start": [0.5, 0.5]},
    "harvesters": {"positions": [[1.5, 2.0], [1.8, 2.3], [3.8, 3.9]]}, "noncooperative": {"count": 2},
    "planner": {"search_kicks": 1},
})
PLAN = plan_scheme("joint", SCENARIO.problem())
PLAN_JSON = plan_to_json(PLAN)
LIMITS = DriveLimits()


def kinematic(agent, pose, seconds, dt=0.1, neighbours=()):
    """Integrate a unicycle under the agent's commands: a stand-in world with no dynamics."""
    x, y, yaw = pose
    v = (0.0, 0.0)
    commands = []
    for k in range(int(seconds / dt)):
        cmd = agent.step(Observation((x, y), yaw, v, tuple(neighbours)), k * dt)
        commands.append(cmd)
        yaw += cmd.omega_rps * dt
        v = (cmd.v_mps * math.cos(yaw), cmd.v_mps * math.sin(yaw))
        x, y = x + v[0] * dt, y + v[1] * dt
        if agent.done:
            break
    return (x, y, yaw), commands


@pytest.mark.parametrize("robot_id", robot_ids(SCENARIO))
def test_every_agent_conforms_to_the_interface(robot_id):
    agent = make_agent(SCENARIO, PLAN, robot_id, seed=5)
    assert isinstance(agent, Agent) and agent.id == robot_id
    rng = np.random.default_rng(0)
    for k in range(200):
        obs = Observation(tuple(rng.uniform(0.3, 4.7, 2)), float(rng.uniform(-math.pi, math.pi)),
                          tuple(rng.uniform(-0.2, 0.2, 2)),
                          (Neighbour("other", tuple(rng.uniform(0.3, 4.7, 2)), (0.0, 0.0), 0.2),))
        cmd = agent.step(obs, k * 0.1)
        assert isinstance(cmd, Command)
        assert math.isfinite(cmd.v_mps) and math.isfinite(cmd.omega_rps)
        assert abs(cmd.v_mps) <= LIMITS.max_speed_mps + 1e-9  # the WET robot backs away from a threat
        assert abs(cmd.omega_rps) <= LIMITS.max_omega_rps + 1e-9
        events = agent.drain_events()
        assert isinstance(events, list) and all(isinstance(e, AgentEvent) for e in events)
    assert agent.drain_events() == []


@pytest.mark.parametrize("robot_id", robot_ids(SCENARIO))
def test_every_agent_is_deterministic_for_a_seed(robot_id):
    starts = robot_starts(SCENARIO, 5)
    runs = [kinematic(make_agent(SCENARIO, PLAN, robot_id, seed=5), starts[robot_id], 30.0)[1] for _ in range(2)]
    assert runs[0] == runs[1]


def test_wet_agent_visits_every_stop_dwells_the_plan_and_returns():
    agent = make_agent(SCENARIO, PLAN, "wet0", seed=5)
    pose, _ = kinematic(agent, robot_starts(SCENARIO, 5)["wet0"], 600.0)
    assert agent.done
    assert math.dist(pose[:2], SCENARIO.wet_robot.start) <= SCENARIO.testbed.arrival_tolerance_m + 0.03
    agent2 = make_agent(SCENARIO, PLAN, "wet0", seed=5)
    x, y, yaw = robot_starts(SCENARIO, 5)["wet0"]
    log, t, dt = [], 0.0, 0.1
    while not agent2.done and t < 600:
        cmd = agent2.step(Observation((x, y), yaw, (0.0, 0.0)), t)
        log += [(t, e) for e in agent2.drain_events()]
        yaw += cmd.omega_rps * dt
        x, y, t = x + cmd.v_mps * math.cos(yaw) * dt, y + cmd.v_mps * math.sin(yaw) * dt, t + dt
    kinds = [e.kind for _, e in log]
    stops = len(PLAN_JSON["stops"])
    assert kinds.count("arrive") == stops + 1 and log[-1][1] == AgentEvent("arrive", None)
    assert [e.stop for _, e in log if e.kind == "arrive"][:-1] == list(range(stops))
    starts = [t for t, e in log if e.kind == "dwell_start"]
    ends = [t for t, e in log if e.kind == "dwell_end"]
    planned = [d["seconds"] for s in PLAN_JSON["stops"] for d in s["dwell"]]
    assert len(starts) == len(planned)
    for a, b, p in zip(starts, ends, planned, strict=True):
        assert p - 1e-9 <= b - a <= p + dt + 1e-9


def test_wet_agent_faces_the_planned_beam_while_dwelling():
    agent = make_agent(SCENARIO, PLAN, "wet0", seed=5)
    stop = PLAN_JSON["stops"][0]
    beam = stop["dwell"][0]["beam"]
    lo, hi = SCENARIO.transmitter.codebook.sectors_deg[beam]
    # Already at the first anchor, facing the wrong way: it turns in place, then dwells.
    pose = (*stop["anchor"], math.radians((lo + hi) / 2.0) + math.pi)
    x, y, yaw = pose
    for k in range(200):
        cmd = agent.step(Observation((x, y), yaw, (0.0, 0.0)), k * 0.1)
        assert cmd.v_mps == 0.0
        yaw += cmd.omega_rps * 0.1
        if any(e.kind == "dwell_start" for e in agent.drain_events()):
            break
    error = (yaw - math.radians((lo + hi) / 2.0) + math.pi) % (2 * math.pi) - math.pi
    assert abs(error) <= math.radians(2.0) + 1e-9


def test_oblivious_robots_ignore_robots_and_reciprocal_ones_avoid():
    floor = floor_of(SCENARIO)
    ahead = (Neighbour("x", (2.6, 2.5), (-0.2, 0.0), 0.2),)
    obs_free = Observation((2.0, 2.5), 0.0, (0.2, 0.0))
    obs_busy = Observation((2.0, 2.5), 0.0, (0.2, 0.0), ahead)
    commands = {}
    for behaviour in ("oblivious", "reciprocal"):
        pair = []
        for obs in (obs_free, obs_busy):
            agent = NoncooperativeAgent("nc0", floor, 1, WanderConfig(behaviour=behaviour, noise_mps=0.0))
            agent._waypoint = np.array([4.5, 2.5])
            pair.append(agent.step(obs, 0.0))
        commands[behaviour] = pair
    assert commands["oblivious"][0] == commands["oblivious"][1]
    assert commands["reciprocal"][0] != commands["reciprocal"][1]


def test_noncooperative_waypoints_stay_on_the_floor_and_off_harvesters():
    floor = floor_of(SCENARIO)
    agent = NoncooperativeAgent("nc0", floor, 7)
    for _ in range(200):
        p = agent.waypoint()
        assert np.all(p >= 0.4) and np.all(p <= np.array(floor.size_m) - 0.4)
        assert all(math.dist(p, d.position) > d.radius_m + 0.4 for d in floor.obstacles)


def test_unknown_behaviour_is_refused():
    with pytest.raises(ValueError, match="behaviour"):
        NoncooperativeAgent("nc0", floor_of(SCENARIO), 1, WanderConfig(behaviour="polite"))


def test_paths_go_around_a_gap_too_narrow_for_the_robot():
    from agents.interface import Disc, Floor
    from agents.paths import FloorPaths

    floor = Floor((5.0, 5.0), (Disc((3.8, 3.9), 0.05), Disc((4.0, 3.5), 0.05)))
    paths = FloorPaths(floor, 0.2)
    start, goal = (3.0, 3.3), (4.18, 3.81)
    assert not paths.clear(start, goal)  # straight through the 0.45 m gap
    route = paths.route(start, goal)
    assert route[-1] == goal and len(route) >= 2
    points = [start, *route]
    assert all(paths.clear(a, b) for a, b in itertools.pairwise(points))


def test_paths_grown_by_the_static_margin_leave_a_gap_orca_would_not_pass():
    from agents.interface import Disc, Floor
    from agents.paths import FloorPaths

    # 0.6 m between centres: room for a 0.2 m robot keeping 0.03 m, none keeping 0.12 m.
    floor = Floor((5.0, 5.0), (Disc((2.5, 2.2), 0.05), Disc((2.5, 2.8), 0.05)))
    paths = FloorPaths(floor, 0.2)
    start, goal = (1.5, 2.5), (3.5, 2.5)
    assert paths.clear(start, goal)
    grown = paths.grown(0.12)
    assert grown is paths.grown(0.11) and paths.grown(0.0) is paths
    assert not grown.clear(start, goal)
    route = grown.route(start, goal)
    assert min(abs(y - 2.5) for _x, y in route[:-1]) > 0.3  # around a disc, not through the gap


def test_paths_build_their_grid_for_the_first_route_that_needs_it_and_are_shared_per_floor():
    from agents.interface import Disc, Floor
    from agents.paths import FloorPaths, floor_paths

    floor = Floor((5.0, 5.0), (Disc((2.5, 2.5), 0.3),))
    paths = FloorPaths(floor, 0.2)
    assert paths.route((0.5, 0.5), (4.5, 0.6)) == [(4.5, 0.6)]  # a clear line: no grid
    assert "graph" not in vars(paths) and "free" not in vars(paths)
    around = paths.route((0.5, 2.5), (4.5, 2.5))
    assert len(around) > 1 and "graph" in vars(paths)
    assert all(paths.clear(a, b) for a, b in itertools.pairwise([(0.5, 2.5), *around]))
    # Every robot of one radius on one floor (equal by value) drives on the same paths object.
    assert floor_paths(floor, 0.2) is floor_paths(Floor((5.0, 5.0), (Disc((2.5, 2.5), 0.3),)), 0.2)
    assert floor_paths(floor, 0.2) is not floor_paths(floor, 0.25)


def test_a_line_may_leave_a_disc_it_is_too_near_but_not_approach_it():
    from agents.interface import Disc, Floor
    from agents.paths import FloorPaths

    paths = FloorPaths(Floor((5.0, 5.0), (Disc((2.5, 2.5), 0.05),)), 0.2)
    assert paths.clear((2.5, 2.75), (2.5, 3.5))  # 0.25 m from the centre, moving away
    assert not paths.clear((2.5, 2.75), (2.7, 2.6))  # nearer still


def test_the_wet_robot_with_an_uncertain_estimate_goes_around_a_gap_orca_would_not_pass():
    from agents.interface import Disc, Floor
    from agents.paths import FloorPaths
    from agents.safety import SafetyConfig
    from agents.wet import Dwell, Stop, WetAgent, WetConfig

    floor = Floor((5.0, 5.0), (Disc((2.5, 2.2), 0.05), Disc((2.5, 2.8), 0.05)))
    grown = WetConfig(safety=SafetyConfig(static_sigmas=2.0))
    agent = WetAgent([Stop((3.5, 2.5), (Dwell(0, 0.0, 0.5),))], (1.5, 2.5), floor, grown,
                     paths=FloorPaths(floor, 0.2))
    x, y, yaw = 1.5, 2.5, 0.0
    for k in range(400):  # 0.06 m sigma: a 0.12 m static margin, capped by nothing at this goal
        cmd = agent.step(Observation((x, y), yaw, (0.0, 0.0), position_sigma_m=0.06), k * 0.1)
        yaw += cmd.omega_rps * 0.1
        x, y = x + cmd.v_mps * math.cos(yaw) * 0.1, y + cmd.v_mps * math.sin(yaw) * 0.1
        if agent.done:
            break
    events = [e.kind for e in agent.drain_events()]
    # There and home, about 2.5 m each way around a disc at 0.2 m/s, with turns; on paths through
    # the gap it stood in front of it and never arrived.
    assert events[:2] == ["arrive", "dwell_start"], events
    assert agent.done and k * 0.1 < 36.0


def test_the_wet_robot_reaches_an_anchor_behind_a_narrow_gap():
    from agents.interface import Disc, Floor
    from agents.paths import FloorPaths
    from agents.wet import Dwell, Stop, WetAgent

    floor = Floor((5.0, 5.0), (Disc((3.8, 3.9), 0.05), Disc((4.0, 3.5), 0.05)))
    agent = WetAgent([Stop((4.18, 3.81), (Dwell(0, 0.0, 1.0),))], (3.0, 3.3), floor,
                     paths=FloorPaths(floor, 0.2))
    _pose, _ = kinematic(agent, (3.0, 3.3, 0.0), 200.0)
    assert agent.done
