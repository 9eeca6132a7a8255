"""A robot's safety layer below ORCA: what its range sensors see, braking, and robots to evade.

ORCA keeps a robot clear of what it believes: the map's harvesters and walls around its own estimated
position, and the other robots where their estimates put them. With a position known only to about a
decimetre (UWB through a Kalman filter), belief is not enough for the last decimetres. Real bases carry
bumpers and a ring of short-range sensors for exactly this; here the physics gives each such robot the
nearest point of every body within range, in its own frame (`Observation.proximity`). This module:

- places each robot the ring sees where the ring sees it: two UWB estimates a decimetre off each can
  put a neighbour a quarter metre from where it is, while the nearest point of its round base, sensed,
  fixes its centre relative to this robot to a centimetre;
- turns the other points into zero-radius obstacles for ORCA, at their sensed place relative to the
  robot, so the static constraints near the robot are exact whatever its position estimate says;
- grows the map's obstacles by a few standard deviations of the robot's own estimate, but never so far
  that the goal becomes unreachable;
- brakes: cuts the forward speed of the final command (after the differential drive's own rounding of
  ORCA's velocity) so that the base, driving the command's arc, keeps a gap from every sensed point;
- finds robots on course to hit this one: one that never yields (responsibility 1.0) within a few
  seconds, a reciprocal one only at the last moment;
- and evades them the way a differential drive can (ORCA assumes a base that moves in any direction
  at once, and with a robot bearing down beside a harvester its half-planes often leave nothing):
  a dynamic window of (forward speed, turn rate) pairs, each rolled out as an arc for a few seconds
  against the robots moving on and the static obstacles, the one that stays clear longest and
  widest chosen, ties going to the one that ends nearest the goal.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from agents.drive import DriveLimits
from agents.interface import Command, Disc, Floor, Neighbour, Observation
from agents.paths import floor_polygons as _polygons

Vec = tuple[float, float]

# The brake tries the commanded speed scaled down in this many steps, each rolled out at this many
# instants of its horizon (a fine enough grid: 0.2 m/s in steps of 5 mm/s, 5 cm of arc per sample).
BRAKE_SCALES = 41
BRAKE_SAMPLES = 10


@dataclass(frozen=True)
class SafetyConfig:
    """How cautious the safety layer is."""

    # The base's footprint (robots/urdf: a 0.18 m cylinder); ORCA's radius adds its own margin to it.
    body_radius_m: float = 0.18
    # The brake keeps this much surface gap ahead, reached no sooner than brake_horizon_s at the command.
    brake_gap_m: float = 0.03
    brake_horizon_s: float = 0.5
    # A sensed point is taken for a robot's nearest point when it lies within this of the robot's
    # believed outline (and nearer it than to any map obstacle): both estimates' errors together.
    locate_gate_m: float = 0.3
    # The map's harvesters and walls grow by this many standard deviations of the own position estimate.
    static_sigmas: float = 2.0
    # A robot that never yields is evaded when it would touch this one within threat_horizon_s; a
    # reciprocal one, which yields by itself, within reciprocal_threat_horizon_s: by default never,
    # as through noisy estimates passing reciprocal robots look like threats all the time (a 0.7 s
    # horizon interrupted 3 to 7 dwells a round on paper20 and cost 20 to 40 s of mission).
    threat_horizon_s: float = 4.0
    reciprocal_threat_horizon_s: float = 0.0
    threat_margin_m: float = 0.05
    # Any robot the ring senses this close (surface to surface) is evaded too, whatever it does: ORCA
    # cannot back a differential drive away, and a robot turning or jittering in place beside this one
    # drifts the last centimetres into it. Below the 4 cm ORCA keeps between bases (radii of 0.2 m on
    # 0.18 m bodies), so robots passing as ORCA means them to do not trigger it (at 5 cm, reciprocal
    # robots interrupted a dwell in one centralized round of three on paper20), above the ring's 1 cm noise.
    crowd_gap_m: float = 0.025
    # A robot that never yields may set off toward this one at any moment, and a fix shows that
    # only after it has closed a decimetre: ORCA keeps oblivious_room_m more from it than from a
    # robot that yields, and one the ring senses within oblivious_crowd_gap_m is evaded. Found by
    # the 50 distributed seeds: an oblivious robot turning in place 0.13 m from the passing WET
    # robot drove into it 0.6 s later (tried as 0.15 m; see BENCHMARKS.md).
    oblivious_room_m: float = 0.15
    oblivious_crowd_gap_m: float = 0.15
    # The evasion rolls its candidates out against such a robot, when it seems slower than half
    # oblivious_speed_mps (standing, turning in place), twice: moving on at its estimated velocity,
    # and setting off straight at this one at oblivious_speed_mps. A robot that has just turned in
    # place and set off is seen moving only half a second later (the 50 distributed seeds: two of
    # three remaining contacts); a robot already on its way is where its estimate says.
    oblivious_speed_mps: float = 0.2
    # Evasion samples this many forward speeds and turn rates of the base and rolls each out for
    # evade_horizon_s against the robots moving on at their velocities and the static obstacles.
    evade_speeds: int = 9
    evade_turns: int = 11
    evade_horizon_s: float = 3.0
    evade_step_s: float = 0.1
    # After its roll-out a candidate stands still for this long while the robots move on: a path
    # that only outruns a threat along its line (backing away at its speed) is caught once it stops,
    # one that leaves the line is not. As long as the threat horizon, so any threat gets there.
    evade_hold_s: float = 4.0
    # Beyond this least clearance over the roll-out an evasion counts as safe, and progress decides.
    evade_clear_m: float = 0.2
    # An evasion keeps to the side it chose (the signs of its forward speed and turn rate) while the
    # best candidate on that side touches nothing over its roll-out, or stays within commit_clear_m
    # of the best overall. Chosen afresh each tick, estimate noise of a few centimetres flipped
    # it between backing and driving on, or turning left and right, and the robot went nowhere while
    # the threat came on (the 50 distributed seeds of 7d4ee4b: both contacts in the first 25).
    commit_clear_m: float = 0.05
    # An evasion ends once no robot has been a threat for this long.
    clear_s: float = 1.0


def to_world(position: Vec, yaw_rad: float, point: Vec) -> Vec:
    """A point in a robot's frame (x ahead, y left), on the floor."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    x, y = point
    return position[0] + c * x - s * y, position[1] + s * x + c * y


def sensed_obstacles(position: Vec, yaw_rad: float, proximity: Iterable[Vec],
                     neighbours: Sequence[Neighbour] = ()) -> tuple[Disc, ...]:
    """The sensed points (robot frame) as zero-radius discs placed around the estimated position, but
    for those on a known robot's disc: ORCA's line for that robot already covers them."""
    points = (to_world(position, yaw_rad, point) for point in proximity)
    return tuple(Disc(p, 0.0) for p in points
                 if not any(math.dist(p, n.position) <= n.radius_m for n in neighbours))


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
    for polygon in _polygons(floor):
        room = min(room, float(polygon.distance(np.array([goal]))[0]) - radius_m)
    # Keep a centimetre of the goal's room, so ORCA can still reach it.
    return max(0.0, min(wanted, room - 0.01))


def locate(observation: Observation, floor: Floor, radius_m: float,
           config: SafetyConfig) -> tuple[tuple[Neighbour, ...], dict[str, float]]:
    """The neighbours, each one the ring sees moved to where it sees it (its centre behind the sensed
    nearest point of its base, relative to this robot) with radius `radius_m`, the others as they
    were; and the surface gap the ring measures to each robot it sees, by id."""
    neighbours = observation.neighbours
    if not neighbours or not observation.proximity:
        return neighbours, {}
    here, yaw = observation.position, observation.yaw_rad
    body = config.body_radius_m
    pairs = []
    for k, sensed in enumerate(observation.proximity):
        if math.hypot(*sensed) <= 1e-6:
            continue  # touching: no direction to put a centre behind
        point = to_world(here, yaw, sensed)
        background = _static_residual(point, floor)
        for j, n in enumerate(neighbours):
            residual = abs(math.dist(point, n.position) - body)
            if residual < min(background, config.locate_gate_m):
                pairs.append((residual, k, j))
    located = list(neighbours)
    gaps: dict[str, float] = {}
    points_used: set[int] = set()
    for _, k, j in sorted(pairs):  # nearest matches first, one point per robot and one robot per point
        if k in points_used or located[j] is not neighbours[j]:
            continue
        points_used.add(k)
        x, y = observation.proximity[k]
        distance = math.hypot(x, y)
        centre = (x * (distance + body) / distance, y * (distance + body) / distance)
        # Known to the ring's centimetre, it no longer needs the room added for two estimates' errors.
        located[j] = replace(neighbours[j], position=to_world(here, yaw, centre),
                             radius_m=min(radius_m, neighbours[j].radius_m))
        gaps[neighbours[j].id] = distance - body
    return tuple(located), gaps


def _static_residual(point: Vec, floor: Floor) -> float:
    """How far a point is from the outline of the nearest wall or map disc."""
    w, h = floor.size_m
    x, y = point
    residual = abs(min(x, w - x, y, h - y))
    for d in floor.obstacles:
        residual = min(residual, abs(math.dist(point, d.position) - d.radius_m))
    for polygon in _polygons(floor):
        residual = min(residual, abs(float(polygon.distance(np.array([point]))[0])))
    return residual





def brake(command: Command, proximity: Sequence[Vec], config: SafetyConfig) -> Command:
    """The command with its speed cut so the base, driving the command's arc (ahead or back) for
    brake_horizon_s, comes no nearer than brake_gap_m to any sensed point (nor nearer than it is)."""
    if command.v_mps == 0.0 or not proximity:
        return command
    points = np.asarray(proximity, dtype=float)
    keep = np.minimum(np.hypot(points[:, 0], points[:, 1]), config.body_radius_m + config.brake_gap_m)
    scales = np.linspace(1.0, 0.0, BRAKE_SCALES)
    t = np.linspace(0.0, config.brake_horizon_s, BRAKE_SAMPLES + 1)[1:]
    x, y = arc(command.v_mps * scales[:, None], command.omega_rps, t[None, :])
    distance = np.hypot(x[..., None] - points[:, 0], y[..., None] - points[:, 1])  # (scale, time, point)
    safe = (distance >= keep - 1e-9).all(axis=(1, 2))
    return command if safe[0] else Command(float(command.v_mps * scales[np.argmax(safe)]), command.omega_rps)


def arc(v: np.ndarray, omega: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where a base starting at the origin heading along x is after t seconds at (v, omega)."""
    if abs(omega) < 1e-9:
        return v * t, np.zeros_like(v * t)
    return v / omega * np.sin(omega * t), v / omega * (1.0 - np.cos(omega * t))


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


def threat(position: Vec, neighbours: Iterable[Neighbour], radius_m: float,
           responsibility: Mapping[str, float], config: SafetyConfig,
           gaps: Mapping[str, float] | None = None, crowd_m: float = 0.0) -> Neighbour | None:
    """The robot soonest on course to touch this one, were this one to stand still, within its
    threat horizon, or one the ring senses closer than `crowd_m` (`gaps`: from `locate`), if any.
    (Not running into robots is ORCA's job; this is about being run into.)"""
    soonest, first = math.inf, None
    gaps = gaps or {}
    for n in neighbours:
        never_yields = responsibility.get(n.id, 0.5) >= 1.0
        horizon = config.threat_horizon_s if never_yields else config.reciprocal_threat_horizon_s
        rel_pos = (n.position[0] - position[0], n.position[1] - position[1])
        t = time_to_contact(rel_pos, n.velocity, radius_m + n.radius_m + config.threat_margin_m)
        crowd = crowd_m + (config.oblivious_crowd_gap_m - config.crowd_gap_m if never_yields else 0.0)
        if gaps.get(n.id, math.inf) < crowd:
            t, horizon = 0.0, math.inf
        if t < horizon and t < soonest:
            soonest, first = t, n
    return first



def rollouts(position: Vec, yaw_rad: float, limits: DriveLimits, config: SafetyConfig) -> tuple[np.ndarray, ...]:
    """Candidate (v, omega) pairs and the (candidate, step, 2) positions each drives through."""
    grid = np.meshgrid(np.linspace(-limits.max_speed_mps, limits.max_speed_mps, config.evade_speeds),
                       np.linspace(-limits.max_omega_rps, limits.max_omega_rps, config.evade_turns))
    v, w = grid[0].ravel(), grid[1].ravel()
    step = config.evade_step_s
    t = step * np.arange(1, int(round((config.evade_horizon_s + config.evade_hold_s) / step)) + 1)
    # Driving up to the horizon, standing still after it.
    driven = np.minimum(t, config.evade_horizon_s) - np.minimum(t - step, config.evade_horizon_s)
    heading = yaw_rad + w[:, None] * (t - step / 2.0)[None, :]
    dx = np.cumsum(v[:, None] * np.cos(heading) * driven, axis=1)
    dy = np.cumsum(v[:, None] * np.sin(heading) * driven, axis=1)
    return v, w, t, np.stack([position[0] + dx, position[1] + dy], axis=-1)


def _static_gaps(paths: np.ndarray, floor: Floor, sensed: Sequence[Disc], radius_m: float, margin_m: float) -> np.ndarray:
    """(candidate, step) surface gap to the nearest wall, map disc (grown by margin_m) or sensed point."""
    w, h = floor.size_m
    x, y = paths[..., 0], paths[..., 1]
    gap = np.minimum(np.minimum(x, w - x), np.minimum(y, h - y)) - radius_m - margin_m
    for margin, discs in ((margin_m, floor.obstacles), (0.0, sensed)):
        for d in discs:
            distance = np.hypot(x - d.position[0], y - d.position[1])
            gap = np.minimum(gap, distance - d.radius_m - radius_m - margin)
    for polygon in _polygons(floor):
        gap = np.minimum(gap, polygon.distance(paths.reshape(-1, 2)).reshape(x.shape) - radius_m - margin_m)
    return gap


def _hypotheses(position: Vec, n: Neighbour, never_yields: bool, speed_mps: float) -> list[Vec]:
    """The velocities a robot is rolled out with: its estimate, and for a slow one that never yields
    also straight at `position` at `speed_mps`."""
    out = [n.velocity]
    dx, dy = position[0] - n.position[0], position[1] - n.position[1]
    d = math.hypot(dx, dy)
    if never_yields and d > 1e-9 and math.hypot(*n.velocity) < 0.5 * speed_mps:
        out.append((dx / d * speed_mps, dy / d * speed_mps))
    return out


def _beyond(gap: np.ndarray, now: float) -> np.ndarray:
    """Gaps counted from the current one where that is already negative."""
    return gap - min(now, 0.0)


def _kept(v: np.ndarray, w: np.ndarray, clear: np.ndarray, order: np.ndarray, previous: Command,
          tolerance_m: float) -> int:
    """The best candidate in `order` on the side of `previous` (signs of v and omega, zero on either),
    if its clearance is not negative or within tolerance_m of the best's; else the best."""
    same = (v * previous.v_mps >= 0.0) & (w * previous.omega_rps >= 0.0)
    best, side = order[0], order[same[order]]
    if side.size and clear[side[0]] >= min(clear[best] - tolerance_m, 0.0):
        return int(side[0])
    return int(best)


def evasion(observation: Observation, goal: Vec, floor: Floor, radius_m: float, margin_m: float,
            limits: DriveLimits, config: SafetyConfig, never_yield: Collection[str] = (),
            previous: Command | None = None) -> Command:
    """The (v, omega) that keeps clear of robots and obstacles longest and widest over its roll-out
    (robots in `never_yield` also as if setting off straight at this one), on the side of the
    `previous` evasion command while that side is about as good."""
    v, w, t, paths = rollouts(observation.position, observation.yaw_rad, limits, config)
    sensed = sensed_obstacles(observation.position, observation.yaw_rad, observation.proximity)
    here = np.asarray(observation.position, dtype=float).reshape(1, 1, 2)
    # Already inside a margin, a candidate "touches" only once it gets closer than it is now: else
    # every candidate touches at once, and the goal, not the way out, would decide.
    gap = _beyond(_static_gaps(paths, floor, sensed, radius_m, margin_m),
                  float(_static_gaps(here, floor, sensed, radius_m, margin_m)[0, 0]))
    for n in observation.neighbours:
        apart = radius_m + n.radius_m
        now = math.dist(observation.position, n.position) - apart
        for vx, vy in _hypotheses(observation.position, n, n.id in never_yield, config.oblivious_speed_mps):
            ox, oy = n.position[0] + vx * t, n.position[1] + vy * t
            gap = np.minimum(gap, _beyond(np.hypot(paths[..., 0] - ox, paths[..., 1] - oy) - apart, now))
    touching = gap < 0.0
    first_touch = np.where(touching.any(axis=1), t[np.argmax(touching, axis=1)], np.inf)
    clear = np.minimum(gap.min(axis=1), config.evade_clear_m)
    to_goal = np.hypot(paths[:, -1, 0] - goal[0], paths[:, -1, 1] - goal[1])
    # Lexicographic: latest first touch, then widest clearance (up to evade_clear_m), then nearest the goal.
    order = np.lexsort((to_goal, -clear, -first_touch))
    best = int(order[0]) if previous is None else _kept(v, w, clear, order, previous, config.commit_clear_m)
    return Command(float(v[best]), float(w[best]))
