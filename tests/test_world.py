"""The PyBullet world: driving, energy integration, contact episodes, clearance, clients, determinism."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pybullet as pb
import pytest

from agents.drive import wrap_angle
from agents.interface import Command
from planner.models import bearings_deg, harvested_power_w, in_sector, received_power_w
from testbed.config.bodies import HARVESTER_RADIUS_M, ROBOT_RADIUS_M
from testbed.config.scenario import Scenario, scenario_from_dict
from testbed.sim.world import SEPARATION_S, World, beam_half_width_rad

HZ = 100


def scenario(harvesters: list[list[float]], **tables: Any) -> Scenario:
    """A 6 m x 6 m floor with the given harvesters, physics at HZ."""
    data: dict[str, Any] = {
        "name": "world-test",
        "area": {"size_m": [6.0, 6.0]},
        "wet_robot": {"start": [0.5, 0.5]},
        "harvesters": {"positions": harvesters},
        "testbed": {"physics_hz": HZ},
    }
    data.update(tables)
    return scenario_from_dict(data)


def run(world: World, seconds: float, commands: dict[str, Command] | None = None) -> None:
    """Set the commands, then step for the given simulated time."""
    for robot_id, command in (commands or {}).items():
        world.set_command(robot_id, command)
    for _ in range(round(seconds * world.physics_hz)):
        world.step()


FAR = [[5.5, 5.5]]


# --- driving ----------------------------------------------------------------------------------


def test_forward_one_metre_straight_with_ramps() -> None:
    with World(scenario(FAR), {"wet0": (1.0, 3.0, 0.0)}) as world:
        assert world.dt == pytest.approx(1.0 / HZ)
        world.set_command("wet0", Command(0.2, 0.0))
        speeds, tilts = [], []
        for _ in range(round(5.0 * HZ)):
            world.step()
            speeds.append(math.hypot(*world.velocity("wet0")))
            orientation = pb.getBasePositionAndOrientation(world.wet_body, physicsClientId=world.client_id)[1]
            tilts.append(max(abs(a) for a in pb.getEulerFromQuaternion(orientation)[:2]))
        # The casters neither tip the base when it accelerates nor steer it.
        assert math.degrees(max(tilts)) < 0.5
        # The ramp: about 1 m/s^2, so 0.1 m/s after 0.1 s and full speed from about 0.2 s.
        assert 0.06 < speeds[round(0.1 * HZ) - 1] < 0.14
        assert speeds[round(0.5 * HZ)] == pytest.approx(0.2, abs=2e-3)
        run(world, 0.1, {"wet0": Command()})
        assert 0.05 < math.hypot(*world.velocity("wet0")) < 0.15
        run(world, 0.9)
        assert math.hypot(*world.velocity("wet0")) < 1e-3
        x, y, yaw = world.pose("wet0")
        # The ramp down gives back what the ramp up lost.
        assert x - 1.0 == pytest.approx(1.0, abs=0.02)
        assert abs(y - 3.0) < 0.005 and abs(math.degrees(yaw)) < 0.5
        assert world.time_s == pytest.approx(6.0)


def test_turn_in_place_and_arc() -> None:
    with World(scenario(FAR), {"wet0": (3.0, 3.0, 0.0)}) as world:
        run(world, 1.5, {"wet0": Command(0.0, math.pi / 3)})
        assert world.yaw_rate("wet0") == pytest.approx(math.pi / 3, abs=0.02)
        run(world, 1.0, {"wet0": Command()})
        x, y, yaw = world.pose("wet0")
        assert math.hypot(x - 3.0, y - 3.0) < 0.02
        assert math.degrees(yaw) == pytest.approx(90.0, abs=1.5)
        # An arc of radius 0.5 m through a quarter turn: from heading +y to heading -x.
        run(world, math.pi / 2 / 0.4, {"wet0": Command(0.2, 0.4)})
        run(world, 1.0, {"wet0": Command()})
        x, y, yaw = world.pose("wet0")
        assert math.hypot(x - 2.5, y - 3.5) < 0.03
        assert abs(math.degrees(wrap_angle(yaw - math.pi))) < 2.0


def test_noncooperative_robots_use_their_own_body_and_commands_are_per_robot() -> None:
    with World(scenario(FAR), {"wet0": (1.0, 1.0, 0.0), "nc0": (1.0, 3.0, math.pi / 2)}) as world:
        names = {r: pb.getBodyInfo(b, physicsClientId=world.client_id)[1].decode() for r, b in world.bodies.items()}
        assert names == {"wet0": "wet_robot", "nc0": "noncooperative"}
        run(world, 3.0, {"nc0": Command(0.2, 0.0)})
        assert world.pose("wet0")[:2] == pytest.approx((1.0, 1.0), abs=1e-3)
        x, y, yaw = world.pose("nc0")
        assert (x, y) == pytest.approx((1.0, 3.0 + 0.2 * 3.0 - 0.02), abs=0.02)
        assert yaw == pytest.approx(math.pi / 2, abs=0.01)
        with pytest.raises(KeyError):
            world.set_command("nc9", Command())


# --- energy -----------------------------------------------------------------------------------


def test_stationary_robot_harvests_y_times_t_in_the_beam_and_nothing_behind() -> None:
    # Ahead at 1 m, behind at 1 m, and at 60 and 70 degrees off the heading (half beamwidth 65).
    off = [math.radians(60.0), math.radians(70.0)]
    positions = [[3.0, 3.0], [1.0, 3.0]] + [[2.0 + math.cos(a), 3.0 + math.sin(a)] for a in off]
    s = scenario(positions)
    with World(s, {"wet0": (2.0, 3.0, 0.0)}) as world:
        run(world, 3.0)
        energy = world.energy_j
    y1m = harvested_power_w(s.harvesters.model, received_power_w(3.0, s.channel, 1.0))
    assert float(y1m) == pytest.approx(3.855e-3, rel=1e-3)  # CONTRACTS.md's check value
    assert energy[0] == pytest.approx(float(y1m) * 3.0, rel=0.01)
    assert energy[1] == 0.0
    assert energy[2] == pytest.approx(float(y1m) * 3.0, rel=0.01)
    assert energy[3] == 0.0


def test_power_matches_the_planner_models_for_a_turning_robot() -> None:
    rng = np.random.default_rng(3)
    positions = rng.uniform(0.5, 5.5, size=(12, 2))
    s = scenario(positions.tolist(), transmitter={"beams_deg": [[-30.0, 30.0], [30.0, 150.0]]})
    half = beam_half_width_rad(s.world_energy())
    assert math.degrees(half) == pytest.approx(30.0)  # the narrowest sector
    with World(s, {"wet0": (3.0, 3.0, 0.0)}) as world:
        world.set_command("wet0", Command(0.05, 1.0))
        energy = np.zeros(len(positions))
        fine = np.zeros(len(positions))
        p_prev = fine_prev = world.power()[1]
        for _ in range(round(4.0 * HZ)):
            world.step()
            x, y, yaw = world.pose("wet0")
            d = np.hypot(positions[:, 0] - x, positions[:, 1] - y)
            bearing = bearings_deg(np.array([[x, y]]), positions)[:, 0]
            inside = in_sector(bearing, math.degrees(yaw) - 30.0, math.degrees(yaw) + 30.0)
            p_in = received_power_w(3.0, s.channel, d) * inside
            p_in_w, p_dc_w = world.power()
            np.testing.assert_allclose(p_in_w, p_in, rtol=1e-9, atol=1e-15)
            np.testing.assert_allclose(p_dc_w, harvested_power_w(s.harvesters.model, p_in), rtol=1e-9, atol=1e-15)
            fine += world.dt * (fine_prev + p_dc_w) / 2
            fine_prev = p_dc_w
            if world.steps % world.energy_every == 0:
                energy += world.dt * world.energy_every * (p_prev + p_dc_w) / 2
                p_prev = p_dc_w
        # The world's running integral is the trapezoid rule over its samples (at least 50 Hz); the
        # sweeping beam reached several harvesters and missed others.
        assert world.physics_hz / world.energy_every >= 50
        np.testing.assert_allclose(world.energy_j, energy, rtol=1e-9, atol=1e-15)
        assert 3 <= np.count_nonzero(energy) < len(energy)
        # Against a per-step integral, the coarser samples lose little even with the beam sweeping.
        np.testing.assert_allclose(world.energy_j, fine, rtol=0.03, atol=2e-6)


def test_world_channel_and_curve_are_the_physics() -> None:
    world_tables = {"channel": {"exponent": 2.0}, "harvester_model": {"p_max_w": 4e-3}}
    s = scenario([[4.0, 3.0]], world=world_tables)
    with World(s, {"wet0": (2.0, 3.0, 0.0)}) as world:
        run(world, 2.0)
        energy = float(world.energy_j[0])
    truth = s.world_energy()
    believed = s.energy()
    assert truth.channel.exponent == 2.0 and believed.channel.exponent == 1.73
    y_true = float(harvested_power_w(truth.curve, received_power_w(3.0, truth.channel, 2.0)))
    y_believed = float(harvested_power_w(believed.curve, received_power_w(3.0, believed.channel, 2.0)))
    assert energy == pytest.approx(y_true * 2.0, rel=0.01)
    assert abs(y_true - y_believed) > 0.05 * y_believed


def test_no_wet_robot_no_energy() -> None:
    with World(scenario([[3.0, 3.0]]), {"nc0": (2.0, 3.0, 0.0)}) as world:
        run(world, 0.5)
        assert world.energy_j.tolist() == [0.0]
        assert world.min_clearance_m == math.inf and world.collisions == {"wet_robot": 0, "total": 0}


# --- contacts and clearance -------------------------------------------------------------------


def test_clearance_at_rest_is_the_surface_distance() -> None:
    with World(scenario([[3.0, 3.0]]), {"wet0": (2.0, 3.0, 0.0), "nc0": (2.0, 4.0, 0.0)}) as world:
        harvester = 1.0 - ROBOT_RADIUS_M - HARVESTER_RADIUS_M
        robot = 1.0 - 2 * ROBOT_RADIUS_M
        assert world.clearance_m() == pytest.approx(min(harvester, robot), abs=3e-3)
        assert world.min_clearance_m == pytest.approx(world.clearance_m(), abs=1e-9)


def test_pushing_into_a_harvester_is_one_episode_until_apart_half_a_second() -> None:
    with World(scenario([[3.0, 3.0]]), {"wet0": (2.0, 3.0, 0.0)}) as world:
        # 0.77 m to go at 0.2 m/s; then keep pushing.
        run(world, 6.0, {"wet0": Command(0.2, 0.0)})
        assert world.collisions == {"wet_robot": 1, "total": 1}
        assert world.min_clearance_m <= 1e-3
        assert set(world.collision_log[0][1:]) == {"harvester0", "wet0"}
        # Back off briefly and touch again: apart for less than 0.5 s, the same episode.
        apart = 0
        world.set_command("wet0", Command(-0.2, 0.0))
        for step in range(round(1.3 * HZ)):
            if step == round(0.3 * HZ):
                world.set_command("wet0", Command(0.2, 0.0))
            world.step()
            apart += world.clearance_m() > 1e-3
        assert 0 < apart * world.dt < SEPARATION_S
        assert world.collisions == {"wet_robot": 1, "total": 1}
        # Back off for a second, wait, and come back: a second episode.
        run(world, 1.0, {"wet0": Command(-0.2, 0.0)})
        run(world, 0.5, {"wet0": Command()})
        assert world.clearance_m() > 0.1
        run(world, 2.0, {"wet0": Command(0.2, 0.0)})
        assert world.collisions == {"wet_robot": 2, "total": 2}


def test_robot_robot_contacts_count_in_total_and_wet_robot_only_with_wet0() -> None:
    robots = {"wet0": (1.0, 1.0, 0.0), "nc0": (1.0, 3.0, 0.0), "nc1": (2.0, 3.0, 0.0), "nc2": (2.0, 1.0, 0.0)}
    with World(scenario(FAR), robots) as world:
        run(world, 4.5, {"nc0": Command(0.2, 0.0)})
        assert world.collisions == {"wet_robot": 0, "total": 1}
        assert world.min_clearance_m > 0.5
        # wet0 drives into nc2 (from 1 m away; 0.64 m gap).
        run(world, 4.0, {"nc0": Command(), "wet0": Command(0.2, 0.0)})
        assert world.collisions == {"wet_robot": 1, "total": 2}
        assert world.min_clearance_m <= 1e-3
        assert {frozenset(pair) for _, *pair in world.collision_log} == {
            frozenset(("nc0", "nc1")), frozenset(("wet0", "nc2"))}


def test_walls_stop_robots_and_count() -> None:
    with World(scenario(FAR), {"wet0": (1.0, 3.0, math.pi)}) as world:
        run(world, 5.0, {"wet0": Command(0.2, 0.0)})
        x, _, _ = world.pose("wet0")
        assert x == pytest.approx(ROBOT_RADIUS_M, abs=5e-3)
        assert world.collisions == {"wet_robot": 1, "total": 1}
        assert set(world.collision_log[0][1:]) == {"walls", "wet0"}
        assert -5e-3 < world.min_clearance_m <= 1e-3


# --- clients and determinism ------------------------------------------------------------------


def test_two_worlds_coexist_and_close_releases_the_client() -> None:
    s = scenario([[3.0, 3.0]])
    a = World(s, {"wet0": (1.0, 1.0, 0.0)})
    with World(s, {"wet0": (4.0, 4.0, 0.0)}) as b:
        assert a.client_id != b.client_id
        run(a, 1.0, {"wet0": Command(0.2, 0.0)})
        run(b, 0.5, {"wet0": Command(0.0, 1.0)})
        assert a.pose("wet0")[0] > 1.1 and b.pose("wet0")[:2] == pytest.approx((4.0, 4.0), abs=0.01)
        a.close()
        assert a.closed and not pb.isConnected(physicsClientId=a.client_id)
        a.close()  # twice is fine
        run(b, 0.1)
        assert pb.isConnected(physicsClientId=b.client_id)
    assert b.closed and not pb.isConnected(physicsClientId=b.client_id)


def test_same_commands_same_poses() -> None:
    s = scenario([[3.0, 3.0], [2.0, 4.5]])
    robots = {"wet0": (1.0, 1.0, 0.3), "nc0": (3.0, 1.2, 2.0), "nc1": (4.0, 4.0, -1.0)}
    script = [Command(0.2, 0.3), Command(0.0, -1.0), Command(0.2, 0.0), Command(0.1, 1.2)]

    def poses() -> list[tuple[float, float, float]]:
        with World(s, robots) as world:
            out = []
            for i, command in enumerate(script * 3):
                for j, robot_id in enumerate(robots):
                    world.set_command(robot_id, script[(i + j) % len(script)] if j else command)
                run(world, 0.7)
                out.extend(world.pose(r) for r in robots)
            out.append(tuple(world.energy_j))
            return out

    assert poses() == poses()


def _by_hand_p_in(distance_m: float) -> float:
    """RF power 1 m-PL 31.6284 dB, exponent 1.73, 6 dBi, 3 W EIRP put at `distance_m` (the default world)."""
    return 3.0 * 10 ** (6.0 / 10) * 10 ** (-(31.6284 + 17.3 * math.log10(distance_m)) / 10)


def _by_hand_p_dc(p_in_w: float) -> float:
    """The paper's logistic harvester (p_max 4.927 mW, p0 64 uW, tau 274, nu 0.29) at p_in_w."""
    e0 = math.exp(-274.0 * 6.4e-5 + 0.29)
    return max(4.927e-3 / e0 * ((1 + e0) / (1 + math.exp(-274.0 * p_in_w + 0.29)) - 1), 0.0)


def test_a_fleets_transmitters_add_their_rf_power_before_the_curve() -> None:
    # wet0 1.5 m west of the harvester facing east, wet1 2.5 m north of it facing south, wet2 far
    # away facing away; harvester 1 lies only in wet0's beam.
    positions = [[3.0, 2.0], [3.5, 5.2]]
    robots = {"wet0": (1.5, 2.0, 0.0), "wet1": (3.0, 4.5, -math.pi / 2), "wet2": (5.5, 5.5, math.pi / 4),
              "nc0": (5.0, 0.8, 0.0)}
    with World(scenario(positions), robots) as world:
        p_in, p_dc = world.power()
        d_second = math.dist((1.5, 2.0), positions[1])
        assert math.degrees(math.atan2(3.2, 2.0)) < 65.0  # harvester 1 inside wet0's beam (wet1's is behind)
        assert p_in[0] == pytest.approx(_by_hand_p_in(1.5) + _by_hand_p_in(2.5), rel=1e-4)
        assert p_in[1] == pytest.approx(_by_hand_p_in(d_second), rel=1e-4)
        assert p_dc[0] == pytest.approx(_by_hand_p_dc(p_in[0]), rel=1e-6)
        # The curve is not linear: at these powers it bends down, so two charges at once give less than
        # the two charges one after the other would.
        alone = _by_hand_p_dc(_by_hand_p_in(1.5)) + _by_hand_p_dc(_by_hand_p_in(2.5))
        assert p_dc[0] < alone * 0.95
        run(world, 2.0)
        assert world.energy_j[0] == pytest.approx(p_dc[0] * 2.0, rel=0.01)
        # Every WET robot's contacts count as the WET robot's.
        run(world, 6.0, {"wet2": Command(-0.2, 0.0), "nc0": Command(0.0, 0.0)})
        assert world.collisions["wet_robot"] == 0
        run(world, 14.0, {"wet2": Command(0.0, 0.0), "nc0": Command(0.2, 0.0)})
        assert world.collisions["wet_robot"] == 0 and world.collisions["total"] == 1  # nc0 into the wall
        assert world.min_clearance_m > 0.3
