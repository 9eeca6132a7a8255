"""The safety layer: its pieces one by one, a robot driving at a dwelling WET robot evaded in both
modes (a real round each), and a round that stops making progress ended by testbed.stall_s."""

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import small_scenario

from agents.drive import DriveLimits
from agents.interface import Command, Disc, Floor, Neighbour, Observation
from agents.safety import (
    SafetyConfig,
    brake,
    evasion,
    locate,
    sensed_obstacles,
    static_margin,
    threat,
    time_to_contact,
)
from agents.wet import Dwell, Stop, WetAgent, WetConfig
from planner.schemes import plan_scheme
from testbed.api import load_scenario
from testbed.config.scenario import scenario_from_dict, to_toml
from testbed.experiments.round import execute_round
from testbed.log.reader import read_log
from testbed.sim.stall import StallWatch

RAMMER = Path(__file__).parent / "helpers" / "rammer.py"
SAFETY = SafetyConfig()
LIMITS = DriveLimits()


def test_time_to_contact_of_closing_passing_and_touching_bodies():
    assert time_to_contact((1.0, 0.0), (-0.2, 0.0), 0.4) == pytest.approx(3.0)
    assert time_to_contact((1.0, 0.0), (0.2, 0.0), 0.4) == math.inf  # moving apart
    assert time_to_contact((1.0, 1.0), (-0.2, 0.0), 0.4) == math.inf  # passing wide
    assert time_to_contact((0.3, 0.0), (0.0, 0.0), 0.4) == 0.0


def test_the_brake_stops_short_of_a_point_ahead_and_ignores_one_behind_or_beside():
    ahead = brake(Command(0.2, 0.3), [(0.25, 0.0)], SAFETY)
    assert ahead.omega_rps == 0.3 and ahead.v_mps == pytest.approx((0.25 - 0.21) / 0.5)
    assert brake(Command(0.2, 0.0), [(-0.25, 0.0), (0.0, 0.3)], SAFETY) == Command(0.2, 0.0)
    assert brake(Command(-0.2, 0.0), [(-0.22, 0.0)], SAFETY).v_mps == pytest.approx(-0.02)
    assert brake(Command(0.2, 0.0), [(0.1, 0.0)], SAFETY).v_mps == 0.0  # already too close


def test_the_brake_follows_the_commanded_arc_into_a_point_beside_the_straight_line():
    beside = [(0.107, -0.211)]  # a robot's nearest point ahead on the right, just off the straight path
    assert brake(Command(0.18, 0.0), beside, SAFETY) == Command(0.18, 0.0)
    turning = brake(Command(0.18, -1.2), beside, SAFETY)
    assert turning.omega_rps == -1.2 and 0.0 < turning.v_mps < 0.1
    assert brake(Command(0.18, 1.2), beside, SAFETY) == Command(0.18, 1.2)  # turning away


def test_a_robot_the_ring_sees_is_placed_behind_its_sensed_nearest_point_and_others_left_alone():
    floor = Floor((5.0, 5.0), (Disc((1.0, 2.6), 0.05),))
    believed = Neighbour("nc0", (1.55, 2.1), (0.1, 0.0), 0.3)  # truly at (1.4, 2.0): 0.18 m off
    far = Neighbour("nc1", (4.0, 4.0), (0.0, 0.0), 0.2)
    # The robot at (1.0, 2.0) facing +y sees nc0's nearest point 0.22 m to its right, and the harvester.
    seen = Observation((1.0, 2.0), math.pi / 2, (0.0, 0.0), (believed, far), ((0.0, -0.22), (0.55, 0.0)))
    located, gaps = locate(seen, floor, 0.2, SAFETY)
    assert located[0].position == pytest.approx((1.4, 2.0)) and located[0].velocity == (0.1, 0.0)
    assert gaps == {"nc0": pytest.approx(0.04)}
    assert located[0].radius_m == 0.2  # no longer grown for the estimates' errors
    assert located[1] == far
    # A point on the harvester is not taken for a robot believed near it.
    near_harvester = Neighbour("nc0", (1.0, 2.9), (0.0, 0.0), 0.2)
    only_harvester = Observation((1.0, 2.0), math.pi / 2, (0.0, 0.0), (near_harvester,), ((0.55, 0.0),))
    assert locate(only_harvester, floor, 0.2, SAFETY) == ((near_harvester,), {})


def test_sensed_points_are_placed_around_the_robot_and_those_on_a_known_robot_dropped():
    robot = Neighbour("nc0", (1.0, 1.3), (0.0, 0.0), 0.2)
    discs = sensed_obstacles((1.0, 1.0), math.pi / 2, [(0.1, 0.0), (0.0, -0.2)], [robot])
    assert [d.position for d in discs] == [pytest.approx((1.2, 1.0))]  # (0.1, 0) ahead, on the robot: dropped
    assert discs[0].radius_m == 0.0


def test_the_static_margin_grows_with_the_estimate_but_leaves_the_goal_reachable():
    floor = Floor((5.0, 5.0), (Disc((2.0, 2.0), 0.05),))
    assert static_margin(0.0, (2.35, 2.0), floor, 0.2, SAFETY) == 0.0
    assert static_margin(0.02, (4.0, 4.0), floor, 0.2, SAFETY) == pytest.approx(0.04)
    # 0.35 m from the disc's centre leaves 0.10 m of room beside the radius: the margin stays below it.
    assert static_margin(0.2, (2.35, 2.0), floor, 0.2, SAFETY) == pytest.approx(0.09)


def test_a_robot_that_never_yields_is_a_threat_earlier_than_a_reciprocal_one():
    coming = Neighbour("nc0", (1.2, 0.0), (-0.2, 0.0), 0.2)  # within 0.45 m (radii and margin) in 3.75 s
    assert threat((0.0, 0.0), [coming], 0.2, {"nc0": 1.0}, SAFETY) == coming
    assert threat((0.0, 0.0), [coming], 0.2, {"nc0": 0.5}, SAFETY) is None
    assert threat((0.0, 0.0), [Neighbour("nc0", (0.5, 0.0), (-0.2, 0.0), 0.2)], 0.2, {}, SafetyConfig(reciprocal_threat_horizon_s=0.7))
    assert threat((0.0, 0.0), [Neighbour("nc0", (0.5, 0.0), (0.0, 0.0), 0.2)], 0.2, {"nc0": 1.0}, SAFETY) is None


def test_a_robot_the_ring_senses_crowding_this_one_is_a_threat_whatever_its_behaviour():
    beside = Neighbour("nc0", (0.38, 0.0), (0.0, 0.0), 0.2)  # standing, 2 cm from touching
    assert threat((0.0, 0.0), [beside], 0.2, {"nc0": 0.5}, SAFETY) is None
    assert threat((0.0, 0.0), [beside], 0.2, {"nc0": 0.5}, SAFETY, {"nc0": 0.02}, 0.025) == beside
    assert threat((0.0, 0.0), [beside], 0.2, {"nc0": 0.5}, SAFETY, {"nc0": 0.04}, 0.025) is None


def test_a_dwelling_wet_agent_backs_away_from_a_reciprocal_robot_the_ring_senses_crowding_it():
    stop = Stop((2.5, 2.5), (Dwell(0, 0.0, 20.0),))
    agent = WetAgent([stop], (2.5, 2.5), Floor((5.0, 5.0)), WetConfig(), {"nc0": 0.5})
    x, y, yaw = 2.5, 2.5, 0.0
    farthest = 0.0
    for k in range(90):
        # Far off until 3 s into the dwell, then standing just off the WET robot's nose, 2 cm clear.
        robot = (4.5, 4.5) if k < 30 else (2.88, 2.5)
        dx, dy = robot[0] - x, robot[1] - y
        d = math.hypot(dx, dy)
        c, s = math.cos(yaw), math.sin(yaw)
        near = (dx - 0.18 * dx / d, dy - 0.18 * dy / d)  # its nearest point, in the robot's frame below
        seen = ((c * near[0] + s * near[1], -s * near[0] + c * near[1]),) if d - 0.36 < 0.3 else ()
        command = agent.step(Observation((x, y), yaw, (0.0, 0.0), (Neighbour("nc0", robot, (0.0, 0.0), 0.3),),
                                         seen), k * 0.1)
        yaw += command.omega_rps * 0.1
        x, y = x + command.v_mps * math.cos(yaw) * 0.1, y + command.v_mps * math.sin(yaw) * 0.1
        if k >= 30:
            farthest = max(farthest, math.dist((x, y), robot))
    assert farthest > 0.36 + 0.2  # it made room, 20 cm or more
    kinds = [(e.kind, e.detail) for e in agent.drain_events()]
    assert kinds[:3] == [("arrive", ""), ("dwell_start", "beam 0"), ("dwell_end", "interrupted")]
    assert ("dwell_start", "beam 0") in kinds[3:]  # and it dwells again, where it made room


def test_evasion_leaves_the_path_of_a_robot_bearing_down_beside_a_harvester():
    floor = Floor((5.0, 5.0), (Disc((2.0, 2.26), 0.05),))
    here = Observation((2.0, 2.0), math.pi / 2, (0.0, 0.0), (Neighbour("nc0", (1.1, 2.0), (0.2, 0.0), 0.2),),
                       ((0.0, 0.21),))
    command = evasion(here, (2.0, 2.0), floor, 0.2, 0.0, LIMITS, SAFETY)
    # Facing the harvester with the robot coming from the left: back off (down, away from both).
    assert command.v_mps < 0.0


def test_the_evasion_keeps_its_side_while_the_estimate_jitters():
    # nc0 stands 0.6 m behind, closing 2 cm a tick; the WET robot's estimate jitters by 3 cm across
    # the line. Chosen afresh, the turn flips side with the jitter (the robot goes nowhere); given
    # the side it chose, the evasion keeps it.
    floor = Floor((5.0, 5.0))
    side, fresh, kept = None, [], []
    for k, jitter in enumerate([0.0, 0.03, -0.03, 0.02, -0.02, 0.03, -0.01, 0.01]):
        here = Observation((2.5, 2.5 + jitter), 0.0, (0.0, 0.0),
                           (Neighbour("nc0", (1.9 + 0.02 * k, 2.5), (0.0, 0.0), 0.2),))
        fresh.append(evasion(here, (2.5, 2.5), floor, 0.2, 0.0, LIMITS, SAFETY, ["nc0"]))
        command = evasion(here, (2.5, 2.5), floor, 0.2, 0.0, LIMITS, SAFETY, ["nc0"], side)
        side = command if side is None else Command(command.v_mps or side.v_mps, command.omega_rps or side.omega_rps)
        kept.append(command)
    assert len({math.copysign(1.0, c.omega_rps) for c in fresh}) == 2
    assert len({math.copysign(1.0, c.omega_rps) for c in kept if c.omega_rps}) == 1, kept
    assert all(c.v_mps > 0.0 for c in kept)  # and drives on, leaving the line


def test_the_evasion_changes_side_when_its_side_would_touch():
    # Its side (backing while turning left, which swings the base's back to the right) runs into
    # the wall 0.25 m away: the evasion leaves it.
    floor = Floor((5.0, 5.0))
    here = Observation((2.5, 0.45), 0.0, (0.0, 0.0), (Neighbour("nc0", (3.0, 0.45), (-0.2, 0.0), 0.2),))
    command = evasion(here, (2.5, 2.5), floor, 0.2, 0.0, LIMITS, SAFETY, ["nc0"], Command(-0.2, 0.9))
    assert not (command.v_mps < 0.0 and command.omega_rps > 0.0), command
    fresh = evasion(here, (2.5, 2.5), floor, 0.2, 0.0, LIMITS, SAFETY, ["nc0"])
    assert command == fresh


def test_evasion_moves_away_from_a_standing_robot_that_never_yields():
    # nc0 stands (or turns in place) 0.5 m ahead: it may set off straight at the WET robot any moment,
    # faster than an estimate shows. As a robot that never yields it is escaped; as any other, not.
    here = Observation((2.5, 2.5), 0.0, (0.0, 0.0), (Neighbour("nc0", (3.0, 2.5), (0.0, 0.0), 0.2),))
    floor = Floor((5.0, 5.0))

    def after(command, seconds=2.0):
        x, y, yaw = 2.5, 2.5, 0.0
        for _ in range(int(seconds / 0.1)):
            yaw += command.omega_rps * 0.1
            x, y = x + command.v_mps * math.cos(yaw) * 0.1, y + command.v_mps * math.sin(yaw) * 0.1
        return math.dist((x, y), (3.0, 2.5)), abs(y - 2.5)

    wary = evasion(here, (4.5, 2.5), floor, 0.2, 0.0, LIMITS, SAFETY, never_yield=["nc0"])
    trusting = evasion(here, (4.5, 2.5), floor, 0.2, 0.0, LIMITS, SAFETY)
    # Both make room; the wary one also leaves the line a robot setting off at it would take.
    assert after(wary)[0] > 0.5 + 0.2 and after(trusting)[0] > 0.5 + 0.2
    assert after(wary)[1] > 0.1 > after(trusting)[1]


def kinematic(agent, start, ram, until_s, dt=0.1):
    """Step an agent on a perfect unicycle, against a robot driving on at constant velocity."""
    x, y, yaw = start
    (rx, ry), (rvx, rvy) = ram
    closest, events, velocity = math.inf, [], (0.0, 0.0)
    for k in range(int(until_s / dt)):
        t = k * dt
        robot = Neighbour("nc0", (rx + rvx * t, ry + rvy * t), (rvx, rvy), 0.2)
        command = agent.step(Observation((x, y), yaw, velocity, (robot,)), t)
        events += [(t, e) for e in agent.drain_events()]
        yaw += command.omega_rps * dt
        velocity = (command.v_mps * math.cos(yaw), command.v_mps * math.sin(yaw))
        x, y = x + velocity[0] * dt, y + velocity[1] * dt
        closest = min(closest, math.dist((x, y), robot.position))
    return closest, events


def test_a_dwelling_wet_agent_evades_a_robot_driving_at_it_and_then_finishes_the_dwell():
    stop = Stop((2.5, 2.5), (Dwell(0, 0.0, 20.0),))
    agent = WetAgent([stop], (2.5, 2.5), Floor((5.0, 5.0)), WetConfig(), {"nc0": 1.0})
    closest, events = kinematic(agent, (2.5, 2.5, 0.0), ((2.5, 0.3), (0.0, 0.2)), 60.0)
    kinds = [(e.kind, e.detail) for _, e in events]
    assert closest > 0.36  # the two bodies' radii: never touched
    assert ("dwell_end", "interrupted") in kinds
    assert kinds[-2:] == [("dwell_end", "beam 0"), ("arrive", "")] or ("dwell_end", "beam 0") in kinds
    held = 0.0
    start = None
    for t, e in events:
        if e.kind == "dwell_start":
            start = t
        elif e.kind == "dwell_end" and start is not None:
            held, start = held + t - start, None
    assert held == pytest.approx(20.0, abs=0.25)  # the dwell's seconds, in two parts


@pytest.mark.parametrize("heading", [0.0, math.pi / 2, math.pi])
def test_a_robot_coming_along_the_line_is_escaped_sideways_by_a_margin_not_outrun(heading):
    # From behind (heading 0), the side or head on (pi): outrunning it at its own speed keeps the gap
    # only until the robot stops; leaving its line does, and by evade_clear_m, not just at the edge
    # where ORCA would hold it (the two bodies touch at 0.36 m, evasion aims for 0.6).
    stop = Stop((2.5, 2.5), (Dwell(0, heading, 30.0),))
    agent = WetAgent([stop], (2.5, 2.5), Floor((5.0, 5.0)), WetConfig(), {"nc0": 1.0})
    closest, _ = kinematic(agent, (2.5, 2.5, heading), ((0.9, 2.5), (0.2, 0.0)), 40.0)
    assert closest > 0.55


def test_stall_watch_counts_events_dwells_and_getting_closer_as_progress():
    watch = StallWatch([(3.0, 0.0)], (0.0, 0.0), stall_s=10.0)
    assert not watch.stalled((0.0, 0.0), 5.0)
    assert not watch.stalled((1.0, 0.0), 12.0)  # 1 m closer: progress at 12 s
    assert not watch.stalled((1.05, 0.0), 21.0)
    assert watch.stalled((1.05, 0.0), 22.5)  # dithering is not progress
    watch.event("dwell_start", 0, "beam 0", 23.0)
    assert not watch.stalled((3.0, 0.0), 100.0)  # a long dwell is not a stall
    watch.event("dwell_end", 0, "beam 0", 101.0)
    assert watch.goal == (0.0, 0.0)  # the last dwell done: home next
    assert not watch.stalled((3.0, 0.0), 101.5)
    assert watch.stalled((3.0, 0.0), 112.0)
    # Home after its last stop, a fleet's robot waits for the others: standing still is no stall.
    watch.event("arrive", None, "", 113.0)
    assert not watch.stalled((0.0, 0.0), 500.0)
    # An arrival at the start before the last stop (passing through) does not end the watch.
    early = StallWatch([(3.0, 0.0)], (0.0, 0.0), stall_s=10.0)
    early.event("arrive", None, "", 1.0)
    assert not early.stalled((0.0, 0.0), 2.0)
    assert early.stalled((0.0, 0.0), 20.0)


def rammed(tmp_path, mode, wet_agent=None):
    """A round of the small scenario with one robot that rams the WET robot once it stands still."""
    data = small_scenario("rammed", seed=1, noncooperative=1)
    data["noncooperative"].update({"behaviour": "oblivious", "agent": f"{RAMMER}:Rammer"})
    if wet_agent:
        data["wet_robot"]["agent"] = f"{RAMMER}:{wet_agent}"
    path = tmp_path / "rammed.toml"
    path.write_text(to_toml(data))
    scenario = load_scenario(path)
    plan = plan_scheme("joint", scenario.problem())
    log = tmp_path / f"{mode}.mcap"
    record = execute_round(scenario, plan, mode=mode, seed=1, log_path=str(log), show_progress=False)
    poses = read_log(log)
    wet, ram = poses.poses("wet0"), poses.poses("nc0")
    n = min(len(wet), len(ram))
    closest = float(np.min(np.hypot(*(wet[:n, 1:3] - ram[:n, 1:3]).T)))
    return record, closest


@pytest.mark.e2e
def test_a_robot_driving_at_the_dwelling_wet_robot_is_evaded_centralized(tmp_path):
    record, closest = rammed(tmp_path, "centralized")
    assert record.completed and all(record.satisfied)
    assert closest < 0.8  # the rammer did come for it
    assert record.collisions["wet_robot"] == 0
    assert any(e.kind == "dwell_end" and e.detail == "interrupted" for e in record.events)


@pytest.mark.e2e
def test_without_its_evasion_the_wet_robot_is_hit_by_the_rammer(tmp_path):
    record, _ = rammed(tmp_path, "centralized", wet_agent="UnguardedWetAgent")
    assert record.collisions["wet_robot"] >= 1  # so the test above tests something


@pytest.mark.process
def test_a_robot_driving_at_the_dwelling_wet_robot_is_evaded_distributed(tmp_path):
    record, closest = rammed(tmp_path, "distributed")
    assert record.completed and all(record.satisfied)
    assert closest < 0.8
    assert record.collisions["wet_robot"] == 0


@pytest.mark.e2e
def test_a_round_that_makes_no_progress_ends_after_stall_s_naming_the_stuck_robot():
    # The WET robot starts inside a closed ring of harvesters: its anchors lie outside.
    ring = [[0.8 + 0.32 * math.cos(a), 0.8 + 0.32 * math.sin(a)] for a in np.linspace(0, 2 * math.pi, 21)[:-1]]
    data = small_scenario("ringed", seed=1, noncooperative=0, testbed={"stall_s": 5.0, "max_round_s": 300.0})
    data["wet_robot"] = {"start": [0.8, 0.8]}
    data["harvesters"] = {"positions": ring}
    scenario = scenario_from_dict(data)
    plan = plan_scheme("joint", scenario.problem())
    record = execute_round(scenario, plan, mode="centralized", seed=1, log_path=None, show_progress=False)
    assert not record.completed
    assert record.sim_s < 60.0
    assert "stalled" in record.fault and "wet0" in record.fault and "testbed.stall_s = 5" in record.fault
