"""Differential drive: velocity vector -> (v, omega) -> wheel speeds and back."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.drive import DriveLimits, body_command, turn_command, velocity_command, wheel_speeds, wrap_angle
from agents.interface import Command

LIMITS = DriveLimits()


@pytest.mark.parametrize("v, omega", [(0.0, 0.0), (0.2, 0.0), (0.0, 1.5), (0.0, -1.0), (0.15, 0.7), (-0.1, -0.3)])
def test_wheel_speeds_round_trip(v, omega):
    left, right = wheel_speeds(Command(v, omega), LIMITS)
    back = body_command(left, right, LIMITS)
    assert back.v_mps == pytest.approx(v, abs=1e-12)
    assert back.omega_rps == pytest.approx(omega, abs=1e-12)


def test_wheel_speeds_values():
    left, right = wheel_speeds(Command(0.2, 0.0), LIMITS)
    assert left == right == pytest.approx(0.2 / LIMITS.wheel_radius_m)
    # Turning left (positive omega) spins the right wheel forward and the left one back.
    left, right = wheel_speeds(Command(0.0, 1.0), LIMITS)
    assert right == pytest.approx(LIMITS.axle_m / 2.0 / LIMITS.wheel_radius_m)
    assert left == pytest.approx(-right)


def test_body_command_from_wheels():
    command = body_command(2.0, 4.0, LIMITS)
    assert command.v_mps == pytest.approx(LIMITS.wheel_radius_m * 3.0)
    assert command.omega_rps == pytest.approx(LIMITS.wheel_radius_m * 2.0 / LIMITS.axle_m)


@pytest.mark.parametrize("angle, wrapped", [
    (0.0, 0.0), (0.5, 0.5), (math.pi, -math.pi), (-math.pi, -math.pi), (3 * math.pi, -math.pi),
    (2 * math.pi + 0.1, 0.1), (-1.5 * math.pi, 0.5 * math.pi), (1.5 * math.pi, -0.5 * math.pi),
    (-2 * math.pi - 0.25, -0.25),
])
def test_wrap_angle(angle, wrapped):
    assert wrap_angle(angle) == pytest.approx(wrapped, abs=1e-12)


def test_wrap_angle_range_and_equivalence():
    for angle in np.linspace(-20.0, 20.0, 401):
        wrapped = wrap_angle(float(angle))
        assert -math.pi <= wrapped < math.pi
        assert math.cos(wrapped) == pytest.approx(math.cos(angle), abs=1e-9)
        assert math.sin(wrapped) == pytest.approx(math.sin(angle), abs=1e-9)


def test_straight_ahead_drives_at_the_requested_speed():
    command = velocity_command((0.1, 0.0), 0.0, LIMITS)
    assert command.v_mps == pytest.approx(0.1)
    assert command.omega_rps == pytest.approx(0.0)


def test_speed_is_capped():
    command = velocity_command((3.0, 4.0), math.atan2(4.0, 3.0), LIMITS)
    assert command.v_mps == pytest.approx(LIMITS.max_speed_mps)
    assert command.omega_rps == pytest.approx(0.0, abs=1e-12)


def test_small_heading_error_drives_the_projected_speed_and_steers():
    yaw = math.radians(20.0)
    command = velocity_command((0.1, 0.0), yaw, LIMITS)
    assert command.v_mps == pytest.approx(0.1 * math.cos(yaw))
    # Target is to the right (clockwise), so omega is negative: gain * error, under the cap.
    assert command.omega_rps == pytest.approx(-LIMITS.heading_gain * yaw)


@pytest.mark.parametrize("error_deg", [50.0, -50.0, 90.0, 135.0, 180.0, -170.0])
def test_turns_in_place_beyond_the_threshold(error_deg):
    desired = 0.15 * np.array([math.cos(math.radians(error_deg)), math.sin(math.radians(error_deg))])
    command = velocity_command(desired, 0.0, LIMITS)
    assert command.v_mps == 0.0
    assert abs(command.omega_rps) == pytest.approx(
        min(LIMITS.max_omega_rps, LIMITS.heading_gain * abs(wrap_angle(math.radians(error_deg)))))
    assert math.copysign(1.0, command.omega_rps) == math.copysign(1.0, wrap_angle(math.radians(error_deg)))


def test_just_inside_the_threshold_still_drives():
    error = LIMITS.turn_in_place_rad - math.radians(1.0)
    command = velocity_command((0.2 * math.cos(error), 0.2 * math.sin(error)), 0.0, LIMITS)
    assert command.v_mps == pytest.approx(0.2 * math.cos(error))
    assert command.omega_rps == pytest.approx(min(LIMITS.max_omega_rps, LIMITS.heading_gain * error))


def test_zero_velocity_stops():
    assert velocity_command((0.0, 0.0), 1.0, LIMITS) == Command(0.0, 0.0)
    assert velocity_command(np.array([1e-9, -1e-9]), 1.0, LIMITS) == Command(0.0, 0.0)


def test_heading_error_wraps_across_pi():
    # Heading almost west, target almost west on the other side of +-pi: a small error, not a full turn.
    command = velocity_command((-0.1, -0.001), math.pi - 0.01, LIMITS)
    assert command.v_mps > 0.09
    assert abs(command.omega_rps) < 0.1


def test_turn_command_caps_and_wraps():
    capped = turn_command(math.pi / 2, 0.0, LIMITS)
    assert capped == Command(0.0, LIMITS.max_omega_rps)
    # From 10 degrees to 350 degrees is a 20 degree turn clockwise.
    small = turn_command(math.radians(350.0), math.radians(10.0), LIMITS)
    assert small.v_mps == 0.0
    assert small.omega_rps == pytest.approx(-LIMITS.heading_gain * math.radians(20.0))
