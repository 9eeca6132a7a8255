"""A robot's safety layer below ORCA: what its range sensors see, braking, and robots to evade.

ORCA keeps a robot clear of what it believes: the map's harvesters and walls around its own estimated
position, and the other robots where their estimates put them. With a position known only to about a
decimetre (UWB through a Kalman filter), belief is not enough for the last decimetres. Real bases carry
bumpers and a ring of short-range sensors for exactly this; here the physics gives each such robot the
nearest point of every body within range, in its own frame (`Observation.proximity`). This module:

- turns those points into zero-radius obstacles for ORCA, at their sensed place relative to the robot,
  so the static constraints near the robot are exact whatever its position estimate says;
- grows the map's obstacles by a few standard deviations of the robot's own estimate, but never so far
  that the goal becomes unreachable;
- brakes: cuts the forward speed of the final command (after the differential drive's own rounding of
  ORCA's velocity) so that the base, driving straight on, keeps a gap from every sensed point;
- finds robots on course to hit this one when it stands still: one that never yields (responsibility
  1.0) within a few seconds, a reciprocal one only at the last moment.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from agents.interface import Command, Disc, Floor, Neighbour

Vec = tuple[float, float]


@dataclass(frozen=True)
class SafetyConfig:
    """How cautious the safety layer is."""

    # The base's footprint (robots/urdf: a 0.18 m cylinder); ORCA's radius adds its own margin to it.
    body_radius_m: float = 0.18
    # The brake keeps this much surface gap ahead, reached no sooner than brake_horizon_s at the command.
    brake_gap_m: float = 0.03
    brake_horizon_s: float = 0.5
    # The map's harvesters and walls grow by this many standard deviations of the own position estimate.
    static_sigmas: float = 2.0
    # A robot that never yields is evaded when it would touch this one within threat_horizon_s; a
    # reciprocal one, which should yield by itself, only within reciprocal_threat_horizon_s.
    threat_horizon_s: float = 4.0
    reciprocal_threat_horizon_s: float = 1.5
    threat_margin_m: float = 0.05
    # An evasion ends once no robot has been a threat for this long.
    clear_s: float = 1.0


def sensed_obstacles(position: Vec, yaw_rad: float, proximity: Iterable[Vec]) -> tuple[Disc, ...]:
    """The sensed points (robot frame) as zero-radius discs placed around the estimated position."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    px, py = position
    return tuple(Disc((px + c * x - s * y, py + s * x + c * y), 0.0) for x, y in proximity)


def static_margin(position_sigma_m: float, goal: Vec, floor: Floor, radius_m: float,
                  config: SafetyConfig) -> float:
    """How far to grow the map's obstacles: static_sigmas of the estimate, less than the goal's own room."""
    wanted = config.static_sigmas * position_sigma_m
    if wanted <= 0.0:
        return 0.0
    gx, gy = goal
    w, h = floor.size_m
    room = min(gx, gy, w - gx, h - gy) - radius_m
    for disc in floor.obstacles:
        room = min(room, math.dist(goal, disc.position) - disc.radius_m - radius_m)
    # Keep a centimetre of the goal's room, so ORCA can still reach it.
    return max(0.0, min(wanted, room - 0.01))


def brake(command: Command, proximity: Sequence[Vec], config: SafetyConfig) -> Command:
    """The command with its forward speed cut so the base, straight on, keeps brake_gap_m from every point."""
    if command.v_mps <= 0.0 or not proximity:
        return command
    reach = config.body_radius_m + config.brake_gap_m
    room = math.inf
    for x, y in proximity:
        if x > 0.0 and abs(y) < reach:
            # Driving along x, the base's disc first touches the point after this far.
            room = min(room, x - math.sqrt(reach * reach - y * y))
    limit = max(room, 0.0) / config.brake_horizon_s
    return command if command.v_mps <= limit else Command(limit, command.omega_rps)


def time_to_contact(rel_pos: Vec, rel_vel: Vec, radius_m: float) -> float:
    """Seconds until a body at rel_pos moving at rel_vel comes within radius_m; 0 if it is, inf if never."""
    px, py = rel_pos
    wx, wy = rel_vel
    c = px * px + py * py - radius_m * radius_m
    if c <= 0.0:
        return 0.0
    a = wx * wx + wy * wy
    b = 2.0 * (px * wx + py * wy)
    discriminant = b * b - 4.0 * a * c
    if b >= 0.0 or a <= 0.0 or discriminant < 0.0:
        return math.inf  # not closing, or passing wide
    return (-b - math.sqrt(discriminant)) / (2.0 * a)


def threat(position: Vec, velocity: Vec, neighbours: Iterable[Neighbour], radius_m: float,
           responsibility: Mapping[str, float], config: SafetyConfig) -> Neighbour | None:
    """The robot soonest on course to touch this one within its threat horizon, if any."""
    soonest, first = math.inf, None
    for n in neighbours:
        horizon = (config.threat_horizon_s if responsibility.get(n.id, 0.5) >= 1.0
                   else config.reciprocal_threat_horizon_s)
        rel_pos = (n.position[0] - position[0], n.position[1] - position[1])
        rel_vel = (n.velocity[0] - velocity[0], n.velocity[1] - velocity[1])
        t = time_to_contact(rel_pos, rel_vel, radius_m + n.radius_m + config.threat_margin_m)
        if t < horizon and t < soonest:
            soonest, first = t, n
    return first
