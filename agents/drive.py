"""Differential drive: desired velocity vector -> (v, omega) -> wheel speeds, within limits."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents.interface import Command


@dataclass(frozen=True)
class DriveLimits:
    """A Turtlebot2-like base (Kobuki wheel radius and separation) and its steering gains."""

    max_speed_mps: float = 0.2
    max_omega_rps: float = 1.5
    wheel_radius_m: float = 0.035
    axle_m: float = 0.23
    heading_gain: float = 3.0
    # Beyond this heading error the base turns in place instead of driving an arc.
    turn_in_place_rad: float = math.radians(45.0)


def wrap_angle(angle_rad: float) -> float:
    """The same angle in [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def _clip(value: float, bound: float) -> float:
    # Plain floats: this runs for every robot at every control tick, where numpy's overhead shows.
    return max(-bound, min(bound, float(value)))


def turn_command(target_yaw_rad: float, yaw_rad: float, limits: DriveLimits) -> Command:
    """Turn in place toward a heading, proportionally, capped at the yaw-rate limit."""
    error = wrap_angle(target_yaw_rad - yaw_rad)
    return Command(0.0, _clip(limits.heading_gain * error, limits.max_omega_rps))


def velocity_command(desired: np.ndarray | tuple[float, float], yaw_rad: float,
                     limits: DriveLimits) -> Command:
    """(v, omega) that best realises a world-frame velocity vector with a non-holonomic base."""
    vx, vy = float(desired[0]), float(desired[1])
    speed = math.hypot(vx, vy)
    if speed < 1e-6:
        return Command(0.0, 0.0)
    error = wrap_angle(math.atan2(vy, vx) - yaw_rad)
    omega = _clip(limits.heading_gain * error, limits.max_omega_rps)
    if abs(error) > limits.turn_in_place_rad:
        return Command(0.0, omega)
    # Project onto the heading so the base never overshoots sideways along a wrong arc.
    v = min(speed * math.cos(error), limits.max_speed_mps)
    return Command(max(v, 0.0), omega)


def wheel_speeds(command: Command, limits: DriveLimits) -> tuple[float, float]:
    """Left and right wheel angular speeds (rad/s) for a body command."""
    half = limits.axle_m / 2.0
    left = (command.v_mps - command.omega_rps * half) / limits.wheel_radius_m
    right = (command.v_mps + command.omega_rps * half) / limits.wheel_radius_m
    return left, right


def body_command(left_rps: float, right_rps: float, limits: DriveLimits) -> Command:
    """The body command that wheel speeds produce (inverse of wheel_speeds)."""
    r = limits.wheel_radius_m
    return Command(r * (left_rps + right_rps) / 2.0, r * (right_rps - left_rps) / limits.axle_m)
