"""The kinematic motion model (planner/kinematic.py) against the drive it models."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from agents.drive import DriveLimits, turn_command, velocity_command, wrap_angle
from planner.kinematic import Kinematics, leg_times_s
from planner.schemes import plan_scheme

KIN = Kinematics()


@pytest.mark.parametrize("angle", [0.3, 1.0, math.pi / 2, math.pi])
def test_turn_time_is_the_drive_s_own_turn_in_place(angle):
    # Step the drive's own turn command at the control period until within the tolerance.
    limits, yaw, t, dt = DriveLimits(), 0.0, 0.0, 0.001
    tick, command = 0.1, turn_command(angle, 0.0, limits)
    while abs(wrap_angle(angle - yaw)) > KIN.heading_tolerance_rad:
        if t >= tick:
            command, tick = turn_command(angle, yaw, limits), tick + 0.1
        yaw += command.omega_rps * dt
        t += dt
    assert KIN.turn_s(angle) == pytest.approx(t, abs=0.15)


def test_small_turns_and_straight_legs_cost_nothing_extra_but_the_drive():
    assert KIN.turn_s(math.radians(1.0)) == 0.0
    assert KIN.set_off_s(math.radians(30.0)) == 0.0
    # Beyond the turn itself: a control period to notice, half the wheels' spin-up to 1.5 rad/s.
    assert KIN.set_off_s(math.pi) == pytest.approx((math.pi - math.pi / 4) / 1.5 + 0.1 + 1.5 * 0.115 / 2)
    straight = leg_times_s(KIN, 0.2, [np.array([[0.0, 0.0], [4.0, 0.0]])], [[0.0], []])
    assert straight[0] == pytest.approx(4.0 / KIN.cruise_mps(0.2) + KIN.drive_overhead_s(0.2))
    assert 0.0 < KIN.drive_overhead_s(0.2) < 0.5


def test_a_leg_pays_for_setting_off_its_corners_and_the_beams_at_its_end():
    leg = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])  # one left turn of 90 degrees
    facing_away = leg_times_s(KIN, 0.2, [leg], [[math.pi], [0.0, math.pi]])[0]
    base = 4.0 / KIN.cruise_mps(0.2) + KIN.drive_overhead_s(0.2)
    corner = KIN.set_off_s(math.pi / 2)
    expected = base + KIN.set_off_s(math.pi) + corner + KIN.turn_s(-math.pi / 2) + KIN.turn_s(math.pi)
    assert facing_away == pytest.approx(expected)
    assert facing_away > base + 4.0


def test_cruise_speed_is_the_drive_s_mean_under_the_agent_s_velocity_noise():
    # The WET agent adds noise of sigma noise_mps to a preferred velocity of top speed; the drive
    # projects it on the heading and clips it at top speed.
    rng = np.random.default_rng(3)
    limits = DriveLimits()
    noise = rng.normal(0.0, KIN.noise_mps, (20000, 2))
    forward = [velocity_command(np.array([0.2 + a, b]), 0.0, limits).v_mps for a, b in noise]
    assert KIN.cruise_mps(0.2) == pytest.approx(float(np.mean(forward)), abs=5e-4)
    assert KIN.cruise_mps(0.2) < 0.2 - 0.003


def test_kinematic_plans_predict_more_and_price_each_stop(paper20):
    straight = plan_scheme("joint", paper20.problem())
    scenario = dataclasses.replace(paper20, planner=dataclasses.replace(paper20.planner, motion_model="kinematic"))
    kinematic = plan_scheme("joint", scenario.problem())
    assert kinematic.total_s > straight.total_s
    # Each leg costs at least its straight time plus the approach.
    stops = np.vstack([kinematic.start, kinematic.anchors, kinematic.start])
    lengths = np.linalg.norm(np.diff(stops, axis=0), axis=1)
    assert np.all(kinematic.legs_s >= lengths / 0.2 + KIN.drive_overhead_s(0.2) - 1e-9)


def test_the_model_s_limits_are_the_agent_s_and_the_world_s():
    from agents.wet import WetConfig
    from testbed.sim.world import MAX_WHEEL_ACCEL_MPS2

    drive, wet = DriveLimits(), WetConfig()
    assert (KIN.max_omega_rps, KIN.heading_gain, KIN.turn_in_place_rad, KIN.axle_m) == (
        drive.max_omega_rps, drive.heading_gain, drive.turn_in_place_rad, drive.axle_m)
    assert (KIN.approach_m, KIN.noise_mps, KIN.control_period_s) == (wet.approach_m, wet.noise_mps, wet.control_period_s)
    assert KIN.accel_mps2 == MAX_WHEEL_ACCEL_MPS2


def test_traffic_prices_the_robots_density_on_the_free_floor(paper20):
    from planner.kinematic import HOLD_UP_M2, traffic_fraction
    from testbed.config.scenario import ObstacleTable

    assert traffic_fraction(0, 100.0) == 0.0
    assert paper20.traffic() == pytest.approx(HOLD_UP_M2 * paper20.noncooperative.count / 100.0)
    # A box of 2 x 5 m leaves 90 m^2 of paper20's floor free: the same robots are denser there.
    box = dataclasses.replace(paper20, obstacles=(ObstacleTable(kind="box", center=(8.0, 8.0), size_m=(2.0, 5.0)),))
    assert box.traffic() == pytest.approx(HOLD_UP_M2 * paper20.noncooperative.count / 90.0)
    # Traffic lengthens the drive, in proportion, and nothing else.
    held = dataclasses.replace(KIN, traffic=0.1)
    leg = [np.array([[0.0, 0.0], [4.0, 0.0]])]
    extra = leg_times_s(held, 0.2, leg, [[0.0], []])[0] - leg_times_s(KIN, 0.2, leg, [[0.0], []])[0]
    assert extra == pytest.approx(0.1 * 4.0 / KIN.cruise_mps(0.2))
    assert held.turn_s(math.pi) == KIN.turn_s(math.pi)
