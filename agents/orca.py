"""ORCA (optimal reciprocal collision avoidance) after RVO2, with a share of responsibility per neighbour.

One call computes one robot's new velocity from its own state, the robots it perceives and the static
floor, exactly as RVO2's `Agent::computeNewVelocity` does for one agent: an ORCA half-plane per obstacle
and per neighbour, then the closest velocity to the preferred one inside all of them and the max-speed
disc (linear programs 1 and 2), or, when the robots' half-planes cannot all be met, the velocity that
minimises the largest penetration of them while still meeting every static one (linear program 3).

Differences from RVO2, on purpose:
- Each neighbour's half-plane is moved by `responsibility` times the escape vector u instead of u/2
  (RECIPROCAL, the default for ids not in the mapping), so a robot can take the whole avoidance (1.0)
  against a robot that does not avoid.
- Harvesters are discs, not polygons: a disc is the exact velocity obstacle of a round static body, built
  like an agent's with zero velocity, the obstacle horizon and full responsibility.
- Walls are the limit of RVO2's obstacle segment when the segment is infinitely long: its velocity
  obstacle within the obstacle horizon is the half-plane v.n > c/tau (n the outward normal, c the
  clearance left once the radius is taken off), which is exactly the cut-off line RVO2 builds for a
  segment seen from the front (tests/test_orca.py checks it against RVO2 with the floor as a boundary
  polygon). Inside the radius margin (c < 0) the wall is resolved within one time step, as RVO2 resolves
  a collision between agents, rather than merely not made worse; when that needs more than max speed,
  the fallback below backs off at max speed.
- If the static half-planes alone cannot be met inside the speed disc (pressed into a corner or against
  a harvester faster than max speed can undo), every half-plane is relaxed alike by linear program 3
  instead of keeping RVO2's unmet-constraint result.

The arithmetic is on plain floats: there are at most a few walls and discs and max_neighbours robots, and
at that size numpy's per-call overhead costs more than it saves (a numpy version took 4x longer).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from agents.interface import Disc, Floor, Neighbour

RECIPROCAL = 0.5
_EPSILON = 1e-5  # RVO_EPSILON: below this two lines count as parallel

# An ORCA line: a point on it and its unit direction (px, py, dx, dy); allowed velocities lie to its left.
Line = tuple[float, float, float, float]
Vec2 = tuple[float, float]


@dataclass(frozen=True)
class OrcaParams:
    """RVO2's per-agent parameters."""

    neighbour_dist_m: float = 4.0
    max_neighbours: int = 10
    time_horizon_s: float = 10.0
    obstacle_horizon_s: float = 5.0
    radius_m: float = 0.2
    max_speed_mps: float = 0.2


def orca_velocity(position, velocity, preferred, neighbours: Sequence[Neighbour], floor: Floor,
                  params: OrcaParams, responsibility: Mapping[str, float] | None = None,
                  time_step_s: float = 0.1, include_robots: bool = True, static_margin_m: float = 0.0,
                  sensed: Sequence[Disc] = ()) -> np.ndarray:
    """The collision-free velocity (2,) closest to `preferred`.

    The floor's walls and discs are kept `static_margin_m` farther than the radius (they are placed by
    the robot's estimate of itself); `sensed` are static obstacles placed by its own sensors, kept at
    the radius alone."""
    px, py = float(position[0]), float(position[1])
    v = (float(velocity[0]), float(velocity[1]))
    r = params.radius_m
    inv_step = 1.0 / time_step_s

    lines = wall_lines((px, py), floor.size_m, r + static_margin_m, params.obstacle_horizon_s, time_step_s,
                       params.max_speed_mps)
    # RVO2's obstacle range: nothing farther than max speed covers within the horizon can constrain.
    reach = params.obstacle_horizon_s * params.max_speed_mps
    for margin, discs in ((static_margin_m, floor.obstacles), (0.0, sensed)):
        for disc in discs:
            rel = (disc.position[0] - px, disc.position[1] - py)
            combined = r + disc.radius_m + margin
            if math.hypot(*rel) - combined < reach:
                lines.append(round_line(rel, v, combined, 1.0 / params.obstacle_horizon_s, 1.0, inv_step, v))
    for polygon in floor.polygons:
        lines.extend(polygon_lines((px, py), v, polygon, r + static_margin_m, params.obstacle_horizon_s,
                                   reach + r + static_margin_m, lines))
    num_static = len(lines)

    if include_robots:
        shares = responsibility or {}
        for other in nearest_neighbours((px, py), neighbours, params):
            rel = (other.position[0] - px, other.position[1] - py)
            rel_vel = (v[0] - other.velocity[0], v[1] - other.velocity[1])
            lines.append(round_line(rel, rel_vel, r + other.radius_m, 1.0 / params.time_horizon_s,
                                    shares.get(other.id, RECIPROCAL), inv_step, v))

    pref = (float(preferred[0]), float(preferred[1]))
    return np.array(solve(lines, num_static, params.max_speed_mps, pref))


def polygon_lines(position: Vec2, velocity: Vec2, polygon: Sequence[Vec2], radius_m: float, horizon_s: float,
                  range_m: float, earlier: Sequence[Line] = ()) -> list[Line]:
    """ORCA lines of a convex counter-clockwise polygon, one per edge seen from outside within range_m,
    nearest edge first, skipping an edge the lines so far (`earlier` and its own) already cover: RVO2's
    obstacle lines, with every vertex convex."""
    n = len(polygon)
    edges = []
    for i in range(n):
        a, b = polygon[i], polygon[(i + 1) % n]
        # RVO2 takes an edge into account only from its outer (right-hand) side.
        if _det((b[0] - a[0], b[1] - a[1]), (position[0] - a[0], position[1] - a[1])) < 0.0:
            dist_sq = _point_segment_sq(position, a, b)
            if dist_sq < range_m * range_m:
                edges.append((dist_sq, i))
    lines: list[Line] = []
    inv = 1.0 / horizon_s
    for _, i in sorted(edges):
        line = _edge_line(position, velocity, polygon, i, radius_m, inv, [*earlier, *lines])
        if line is not None:
            lines.append(line)
    return lines


def _edge_line(position: Vec2, velocity: Vec2, polygon: Sequence[Vec2], i: int, r: float, inv: float,
               lines: Sequence[Line]) -> Line | None:
    """The ORCA line of edge i (from vertex i to i + 1) of a convex polygon, None if none is needed."""
    n = len(polygon)
    p1, p2 = polygon[i], polygon[(i + 1) % n]
    rel1 = (p1[0] - position[0], p1[1] - position[1])
    rel2 = (p2[0] - position[0], p2[1] - position[1])
    for qx, qy, dx, dy in lines:
        if (_det((inv * rel1[0] - qx, inv * rel1[1] - qy), (dx, dy)) - inv * r >= -_EPSILON
                and _det((inv * rel2[0] - qx, inv * rel2[1] - qy), (dx, dy)) - inv * r >= -_EPSILON):
            return None  # already covered
    unit1 = _unit((p2[0] - p1[0], p2[1] - p1[1]))
    dist_sq1, dist_sq2 = _dot(rel1, rel1), _dot(rel2, rel2)
    r_sq = r * r
    edge = (p2[0] - p1[0], p2[1] - p1[1])
    s = -_dot(rel1, edge) / _dot(edge, edge)
    dist_sq_line = _dot((-rel1[0] - s * edge[0], -rel1[1] - s * edge[1]), (-rel1[0] - s * edge[0],
                                                                             -rel1[1] - s * edge[1]))
    if s < 0.0 and dist_sq1 <= r_sq:  # touching the edge's first vertex
        return (0.0, 0.0, *_unit((-rel1[1], rel1[0])))
    if s > 1.0 and dist_sq2 <= r_sq:  # touching its second vertex: the next edge's line, unless it is behind
        unit2 = _unit((polygon[(i + 2) % n][0] - p2[0], polygon[(i + 2) % n][1] - p2[1]))
        return (0.0, 0.0, *_unit((-rel2[1], rel2[0]))) if _det(rel2, unit2) >= 0.0 else None
    if 0.0 <= s <= 1.0 and dist_sq_line <= r_sq:  # touching the edge itself
        return (0.0, 0.0, -unit1[0], -unit1[1])

    first, second = i, (i + 1) % n
    if s < 0.0 and dist_sq_line <= r_sq:  # seen obliquely: the first vertex alone makes the obstacle
        second = first
        left, right = _legs(rel1, dist_sq1, r)
    elif s > 1.0 and dist_sq_line <= r_sq:  # the second vertex alone
        first = second
        left, right = _legs(rel2, dist_sq2, r)
    else:
        left, right = _legs(rel1, dist_sq1, r)[0], _legs(rel2, dist_sq2, r)[1]

    # A leg pointing into the neighbouring edge is replaced by that edge's cut-off line; a velocity
    # projected on such a "foreign" leg needs no line.
    before = polygon[first - 1]
    before_unit = _unit((polygon[first][0] - before[0], polygon[first][1] - before[1]))
    after_unit = _unit((polygon[(second + 1) % n][0] - polygon[second][0],
                        polygon[(second + 1) % n][1] - polygon[second][1]))
    left_foreign = _det(left, (-before_unit[0], -before_unit[1])) >= 0.0
    if left_foreign:
        left = (-before_unit[0], -before_unit[1])
    right_foreign = _det(right, after_unit) <= 0.0
    if right_foreign:
        right = after_unit

    left_cut = (inv * (polygon[first][0] - position[0]), inv * (polygon[first][1] - position[1]))
    right_cut = (inv * (polygon[second][0] - position[0]), inv * (polygon[second][1] - position[1]))
    cut = (right_cut[0] - left_cut[0], right_cut[1] - left_cut[1])
    single = first == second
    from_left = (velocity[0] - left_cut[0], velocity[1] - left_cut[1])
    from_right = (velocity[0] - right_cut[0], velocity[1] - right_cut[1])
    t = 0.5 if single else _dot(from_left, cut) / _dot(cut, cut)
    t_left, t_right = _dot(from_left, left), _dot(from_right, right)

    if (t < 0.0 and t_left < 0.0) or (single and t_left < 0.0 and t_right < 0.0):
        w = _unit(from_left)  # on the left cut-off circle
        return (left_cut[0] + r * inv * w[0], left_cut[1] + r * inv * w[1], w[1], -w[0])
    if t > 1.0 and t_right < 0.0:
        w = _unit(from_right)  # on the right cut-off circle
        return (right_cut[0] + r * inv * w[0], right_cut[1] + r * inv * w[1], w[1], -w[0])

    def gap_sq(origin: Vec2, direction: Vec2, along: float) -> float:
        d = (velocity[0] - origin[0] - along * direction[0], velocity[1] - origin[1] - along * direction[1])
        return _dot(d, d)

    on_cut = math.inf if t < 0.0 or t > 1.0 or single else gap_sq(left_cut, cut, t)
    on_left = math.inf if t_left < 0.0 else gap_sq(left_cut, left, t_left)
    on_right = math.inf if t_right < 0.0 else gap_sq(right_cut, right, t_right)
    if on_cut <= on_left and on_cut <= on_right:
        d = (-unit1[0], -unit1[1])
        return (left_cut[0] - r * inv * d[1], left_cut[1] + r * inv * d[0], d[0], d[1])
    if on_left <= on_right:
        if left_foreign:
            return None
        return (left_cut[0] - r * inv * left[1], left_cut[1] + r * inv * left[0], left[0], left[1])
    if right_foreign:
        return None
    d = (-right[0], -right[1])
    return (right_cut[0] - r * inv * d[1], right_cut[1] + r * inv * d[0], d[0], d[1])


def _legs(rel: Vec2, dist_sq: float, r: float) -> tuple[Vec2, Vec2]:
    """The left and right tangent directions from the robot to a disc of radius r at rel."""
    leg = math.sqrt(max(dist_sq - r * r, 0.0))
    left = ((rel[0] * leg - rel[1] * r) / dist_sq, (rel[0] * r + rel[1] * leg) / dist_sq)
    right = ((rel[0] * leg + rel[1] * r) / dist_sq, (-rel[0] * r + rel[1] * leg) / dist_sq)
    return left, right


def _point_segment_sq(p: Vec2, a: Vec2, b: Vec2) -> float:
    """Squared distance from p to the segment a-b."""
    d = (b[0] - a[0], b[1] - a[1])
    t = min(max(_dot((p[0] - a[0], p[1] - a[1]), d) / _dot(d, d), 0.0), 1.0)
    return (p[0] - a[0] - t * d[0]) ** 2 + (p[1] - a[1] - t * d[1]) ** 2


def _det(a: Vec2, b: Vec2) -> float:
    return a[0] * b[1] - a[1] * b[0]


def _dot(a: Vec2, b: Vec2) -> float:
    return a[0] * b[0] + a[1] * b[1]


def _unit(a: Vec2) -> Vec2:
    length = math.hypot(*a)
    return (a[0] / length, a[1] / length) if length > 0.0 else (1.0, 0.0)


def nearest_neighbours(position: Vec2, neighbours: Sequence[Neighbour], params: OrcaParams) -> list[Neighbour]:
    """The max_neighbours nearest robots closer than neighbour_dist_m, nearest first (RVO2's k-d query)."""
    ranged = []
    for n in neighbours:
        dist_sq = (n.position[0] - position[0]) ** 2 + (n.position[1] - position[1]) ** 2
        if dist_sq < params.neighbour_dist_m ** 2:
            ranged.append((dist_sq, n))
    ranged.sort(key=lambda pair: pair[0])
    return [n for _, n in ranged[:max(params.max_neighbours, 0)]]


def wall_lines(position: Vec2, size_m: Vec2, radius_m: float, horizon_s: float, time_step_s: float,
               max_speed_mps: float) -> list[Line]:
    """ORCA lines of the four walls: v.n <= c/horizon for clearance c, or c/time_step once c < 0."""
    x, y = position
    width, height = size_m
    lines = []
    for nx, ny, clearance in ((-1.0, 0.0, x), (1.0, 0.0, width - x), (0.0, -1.0, y), (0.0, 1.0, height - y)):
        clearance -= radius_m
        bound = clearance / horizon_s if clearance >= 0.0 else clearance / time_step_s
        # A bound at or beyond max speed cannot cut the speed disc.
        if bound < max_speed_mps:
            # Allowed is left of the direction, so the direction is the outward normal turned clockwise.
            lines.append((bound * nx, bound * ny, -ny, nx))
    return lines


def round_line(rel_pos: Vec2, rel_vel: Vec2, combined_radius: float, inv_horizon: float, share: float,
               inv_step: float, velocity: Vec2) -> Line:
    """The ORCA line against a round body (RVO2's agent line), moved by `share` of the escape vector."""
    rx, ry = rel_pos
    vx, vy = rel_vel
    dist_sq = rx * rx + ry * ry
    radius_sq = combined_radius * combined_radius

    if dist_sq > radius_sq:
        # w: from the cut-off centre (the body's position over the horizon) to the relative velocity.
        wx, wy = vx - inv_horizon * rx, vy - inv_horizon * ry
        w_len_sq = wx * wx + wy * wy
        dot = wx * rx + wy * ry
        if dot < 0.0 and dot * dot > radius_sq * w_len_sq:
            # Closest to the cut-off circle.
            w_len = math.sqrt(w_len_sq)
            ux, uy = wx / w_len, wy / w_len
            dx, dy = uy, -ux
            gap = combined_radius * inv_horizon - w_len
            u = (gap * ux, gap * uy)
        else:
            # Closest to one of the legs.
            leg = math.sqrt(dist_sq - radius_sq)
            if rx * wy - ry * wx > 0.0:
                dx = (rx * leg - ry * combined_radius) / dist_sq
                dy = (rx * combined_radius + ry * leg) / dist_sq
            else:
                dx = -(rx * leg + ry * combined_radius) / dist_sq
                dy = -(-rx * combined_radius + ry * leg) / dist_sq
            along = vx * dx + vy * dy
            u = (along * dx - vx, along * dy - vy)
    else:
        # Already overlapping: get apart within one time step.
        wx, wy = vx - inv_step * rx, vy - inv_step * ry
        w_len = math.hypot(wx, wy)
        if w_len > 0.0:
            ux, uy = wx / w_len, wy / w_len
        else:
            # w vanishes when heading exactly for the cut-off centre: push straight away from the body.
            dist = math.sqrt(dist_sq)
            ux, uy = (-rx / dist, -ry / dist) if dist > 0.0 else (1.0, 0.0)
        dx, dy = uy, -ux
        gap = combined_radius * inv_step - w_len
        u = (gap * ux, gap * uy)

    return (velocity[0] + share * u[0], velocity[1] + share * u[1], dx, dy)


def solve(lines: Sequence[Line], num_static: int, max_speed: float, preferred: Vec2) -> Vec2:
    """The velocity closest to `preferred` allowed by every line, else RVO2's least-penetration fallback."""
    result, fail = linear_program2(lines, max_speed, preferred, False)
    if fail < len(lines):
        # linear_program3 keeps lines [0, num_static) hard, which is impossible if they themselves failed.
        num_hard = num_static if fail >= num_static else 0
        result = linear_program3(lines, num_hard, fail, max_speed, result)
    return result


def linear_program1(lines: Sequence[Line], line_no: int, max_speed: float, opt: Vec2,
                    direction_opt: bool) -> Vec2 | None:
    """The best point on line `line_no` within the speed disc and the lines before it; None if empty."""
    px, py, dx, dy = lines[line_no]
    dot = px * dx + py * dy
    discriminant = dot * dot + max_speed * max_speed - (px * px + py * py)
    if discriminant < 0.0:
        return None
    root = math.sqrt(discriminant)
    t_left, t_right = -dot - root, -dot + root

    for qx, qy, ex, ey in lines[:line_no]:
        denominator = dx * ey - dy * ex
        numerator = ex * (py - qy) - ey * (px - qx)
        if abs(denominator) <= _EPSILON:
            # (Almost) parallel: either line i leaves all of this line allowed, or none of it.
            if numerator < 0.0:
                return None
            continue
        t = numerator / denominator
        if denominator >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return None

    if direction_opt:
        t = t_right if opt[0] * dx + opt[1] * dy > 0.0 else t_left
    else:
        t = min(max(dx * (opt[0] - px) + dy * (opt[1] - py), t_left), t_right)
    return (px + t * dx, py + t * dy)


def linear_program2(lines: Sequence[Line], max_speed: float, opt: Vec2,
                    direction_opt: bool) -> tuple[Vec2, int]:
    """The optimum within the speed disc and all lines, and the index of the first line that failed."""
    speed = math.hypot(*opt)
    if direction_opt:
        result = (opt[0] * max_speed, opt[1] * max_speed)
    elif speed > max_speed:
        result = (opt[0] / speed * max_speed, opt[1] / speed * max_speed)
    else:
        result = opt

    for i, line in enumerate(lines):
        if _violation(line, result) > 0.0:
            candidate = linear_program1(lines, i, max_speed, opt, direction_opt)
            if candidate is None:
                return result, i
            result = candidate
    return result, len(lines)


def linear_program3(lines: Sequence[Line], num_hard: int, begin: int, max_speed: float, result: Vec2) -> Vec2:
    """The velocity minimising the largest violation of lines from `num_hard` on, meeting the first ones."""
    distance = 0.0
    for i in range(begin, len(lines)):
        if _violation(lines[i], result) <= distance:
            continue
        px, py, dx, dy = lines[i]
        # Each softer line j before i becomes the bisector where violating i and j weighs the same.
        projected = list(lines[:num_hard])
        for qx, qy, ex, ey in lines[num_hard:i]:
            determinant = dx * ey - dy * ex
            if abs(determinant) <= _EPSILON:
                if dx * ex + dy * ey > 0.0:
                    # Same direction: line i already implies line j.
                    continue
                point = (0.5 * (px + qx), 0.5 * (py + qy))
            else:
                t = (ex * (py - qy) - ey * (px - qx)) / determinant
                point = (px + t * dx, py + t * dy)
            bx, by = ex - dx, ey - dy
            length = math.hypot(bx, by)
            projected.append((point[0], point[1], bx / length, by / length))

        candidate, fail = linear_program2(projected, max_speed, (-dy, dx), True)
        # Failing is floating-point error only (result is feasible by construction): keep the old one.
        if fail == len(projected):
            result = candidate
        distance = _violation(lines[i], result)
    return result


def _violation(line: Line, v: Vec2) -> float:
    """How far v lies on the forbidden (right) side of the line; negative when allowed."""
    px, py, dx, dy = line
    return dx * (py - v[1]) - dy * (px - v[0])
