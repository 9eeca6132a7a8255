"""planner.floor: obstacle geometry and shortest paths around obstacles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.floor import FloorMap, box, convex_polygon, cylinder, segment_distance

RNG = np.random.default_rng(7)


def test_distances_of_each_kind_are_exact():
    b = box((5.0, 5.0), (4.0, 1.0), yaw_deg=90.0)  # 1 m wide along x, 4 m tall along y
    np.testing.assert_allclose(b.distance(np.array([[5.0, 5.0], [6.5, 5.0], [5.0, 8.0], [6.5, 8.0]])),
                               [-0.5, 1.0, 1.0, math.hypot(1.0, 1.0)], atol=1e-9)
    c = cylinder((1.0, 1.0), 0.3)
    np.testing.assert_allclose(c.distance(np.array([[2.0, 1.0], [1.0, 1.1]])), [0.7, -0.2], atol=1e-12)
    t = convex_polygon([(0.0, 0.0), (0.0, 2.0), (2.0, 0.0)])  # clockwise: reordered
    assert t.core == ((2.0, 0.0), (0.0, 2.0), (0.0, 0.0))
    assert t.distance(np.array([[2.0, 2.0]]))[0] == pytest.approx(math.sqrt(2.0))


@pytest.mark.parametrize("points", [
    [(0, 0), (1, 0), (0.5, 0.1), (1, 1), (0, 1)],  # a dent
    [(0, 0), (1, 0), (2, 0)],  # no area
    [(0, 0), (1, 0)],
])
def test_a_polygon_that_is_not_convex_is_refused(points):
    with pytest.raises(ValueError):
        convex_polygon(points)


@pytest.mark.parametrize("body", [box((3.0, 3.0), (2.0, 0.5), 30.0), cylinder((3.0, 3.0), 0.4),
                                  convex_polygon([(2.0, 2.0), (4.0, 2.5), (3.0, 4.0)])])
def test_outline_circumscribes_the_grown_body(body):
    outline = body.outline(0.5)
    # Every corner is at least the margin away, and the edges between corners never dip inside it.
    assert body.distance(outline).min() >= 0.5 - 1e-9
    a, b = outline, np.roll(outline, -1, axis=0)
    assert (segment_distance(a, b, body) - body.radius_m).min() >= 0.5 - 1e-9
    # ... and it is close: at most 3.5% of the margin out (CORNER_STEP_DEG), 2% for a cylinder's 16-gon.
    assert body.distance(outline).max() <= 0.5 * 1.036


def test_segment_distance_sees_crossings_and_containment():
    square = box((0.0, 0.0), (2.0, 2.0))
    a = np.array([[-3.0, 0.0], [-0.5, -0.5], [-3.0, 3.0], [-3.0, 1.5]])
    b = np.array([[3.0, 0.0], [0.5, 0.5], [3.0, 3.0], [3.0, 1.5]])
    np.testing.assert_allclose(segment_distance(a, b, square), [0.0, 0.0, 2.0, 0.5], atol=1e-12)


def _polyline_clear(fm: FloorMap, path: list) -> bool:
    pts = np.asarray(path, float)
    return bool(fm.clear(pts[:-1], pts[1:]).all())


def test_path_goes_round_a_wall_and_keeps_the_margin():
    wall = box((5.0, 5.0), (6.0, 0.4))
    fm = FloorMap((10.0, 10.0), [wall], margin_m=0.5, wall_m=0.3)
    path = fm.path((5.0, 3.0), (5.0, 7.0))
    assert len(path) > 2 and _polyline_clear(fm, path)
    dense = np.concatenate([np.linspace(p, q, 50) for p, q in zip(path[:-1], path[1:], strict=True)])
    assert wall.distance(dense).min() >= 0.5 - 1e-6
    length = sum(math.dist(p, q) for p, q in zip(path[:-1], path[1:], strict=True))
    # The exact shortest path round the grown wall's end: tangent to the quarter circle of radius 0.5
    # round the corner (2, 4.8), over the arc and the 0.4 m end, and the same up to (5, 7).
    d, r = math.hypot(3.0, 1.8), 0.5
    arc = math.atan2(-1.8, 3.0) - math.acos(r / d) + math.pi
    best = 2 * math.sqrt(d * d - r * r) + 0.4 + 2 * r * arc
    assert best - 1e-9 <= length <= best * 1.01
    assert fm.lengths(np.array([[5.0, 3.0]]), np.array([[5.0, 7.0]]))[0, 0] == pytest.approx(length)


def test_lengths_match_paths_and_are_at_least_the_straight_line():
    bodies = [box((4.0, 4.0), (3.0, 0.5), 20.0), cylinder((7.0, 7.0), 0.6),
              convex_polygon([(2.0, 7.0), (3.5, 7.2), (2.6, 8.5)])]
    fm = FloorMap((10.0, 10.0), bodies, margin_m=0.45, wall_m=0.3)
    pts = RNG.uniform(0.3, 9.7, (60, 2))
    pts = pts[fm.free(pts)]
    lengths = fm.lengths(pts, pts)
    straight = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    assert np.all(np.isfinite(lengths)) and np.all(lengths >= straight - 1e-9)
    np.testing.assert_allclose(lengths, lengths.T, atol=1e-9)
    for i, j in [(0, 1), (2, 5), (3, 7), (4, 9)]:
        path = fm.path(pts[i], pts[j])
        assert _polyline_clear(fm, path)
        assert sum(math.dist(p, q) for p, q in zip(path[:-1], path[1:], strict=True)) == pytest.approx(lengths[i, j])


def test_a_point_the_obstacles_enclose_has_no_path():
    # Four walls round (5, 5), touching at the corners.
    walls = [box((5.0, 4.0), (2.4, 0.4)), box((5.0, 6.0), (2.4, 0.4)), box((4.0, 5.0), (0.4, 2.4)),
             box((6.0, 5.0), (0.4, 2.4))]
    fm = FloorMap((10.0, 10.0), walls, margin_m=0.3, wall_m=0.3)
    assert fm.lengths(np.array([[5.0, 5.0]]), np.array([[1.0, 1.0]]))[0, 0] == math.inf


def test_a_robot_pushed_inside_the_margin_may_leave_but_not_go_deeper():
    wall = box((5.0, 5.0), (4.0, 0.4))
    fm = FloorMap((10.0, 10.0), [wall], margin_m=0.5, wall_m=0.3)
    inside = (5.0, 5.4)  # 0.2 m from the wall's face
    assert fm.clear(inside, (5.0, 8.0))[0]  # straight out
    assert fm.clear(inside, (6.0, 5.4))[0]  # along the face, no closer
    assert not fm.clear(inside, (8.0, 5.25))[0]  # past the wall's end, 0.1 m from it on the way


def test_without_obstacles_lengths_are_straight():
    fm = FloorMap((10.0, 10.0), [], margin_m=0.5, wall_m=0.3)
    a, b = RNG.uniform(1, 9, (5, 2)), RNG.uniform(1, 9, (4, 2))
    np.testing.assert_allclose(fm.lengths(a, b), np.linalg.norm(a[:, None] - b[None], axis=-1))
    assert fm.path((1.0, 1.0), (2.0, 2.0)) == [(1.0, 1.0), (2.0, 2.0)]


def test_the_floor_s_distance_and_cached_lengths_are_each_obstacle_s_and_fresh_ones(monkeypatch):
    import planner.floor as floor

    bodies = [box((3.0, 3.0), (2.0, 0.6), yaw_deg=30.0), cylinder((6.0, 2.0), 0.5),
              convex_polygon([(5.0, 5.0), (7.0, 5.5), (6.0, 7.0)]), box((2.0, 7.0), (1.0, 3.0))]
    size, margin, wall = (9.0, 9.0), 0.45, 0.3
    pts = RNG.uniform(0.0, 9.0, (400, 2))
    each = np.min([b.distance(pts) for b in bodies], axis=0)
    assert np.array_equal(FloorMap(size, bodies, margin, wall).distance(pts), each)
    free = FloorMap(size, bodies, margin, wall)
    a, b = pts[:30][free.free(pts[:30])], pts[30:90][free.free(pts[30:90])]
    # A small cache that fills: lengths asked in pieces and again agree with one fresh map's.
    monkeypatch.setattr(floor, "LENGTH_CACHE_POINTS", 40)
    cached = FloorMap(size, bodies, margin, wall)
    first = cached.lengths(a[:10], b)
    again = np.vstack([cached.lengths(a[:10], b), cached.lengths(a[10:], b)])
    reference = FloorMap(size, bodies, margin, wall).lengths(a, b)
    assert np.array_equal(again, reference) and np.array_equal(first, reference[:10])
    np.testing.assert_allclose(cached.lengths(b, a), reference.T, rtol=1e-12)  # the way back: the same paths


def test_every_obstacle_s_clearance_at_once_is_each_obstacle_s():
    bodies = [box((3.0, 3.0), (2.0, 0.6), yaw_deg=30.0), cylinder((6.0, 2.0), 0.5),
              convex_polygon([(5.0, 5.0), (7.0, 5.5), (6.0, 7.0)]), box((2.0, 7.0), (1.0, 3.0))]
    fm = FloorMap((9.0, 9.0), bodies, margin_m=0.45, wall_m=0.3)
    a, b = RNG.uniform(0.0, 9.0, (300, 2)), RNG.uniform(0.0, 9.0, (300, 2))
    each = np.min([segment_distance(a, b, body) - body.radius_m for body in bodies], axis=0)
    np.testing.assert_allclose(fm._cores.segment_clearance(a, b), each, atol=1e-12)


def test_pair_lengths_and_leg_times_are_the_matrices_diagonals():
    from planner.models import MotionModel, leg_times, motion_times

    bodies = [box((4.0, 4.0), (3.0, 0.5), 20.0), cylinder((7.0, 7.0), 0.6)]
    pts = RNG.uniform(0.3, 9.7, (80, 2))
    fm = FloorMap((10.0, 10.0), bodies, margin_m=0.45, wall_m=0.3)
    a, b = pts[:40][fm.free(pts[:40])][:20], pts[40:][fm.free(pts[40:])][:20]
    np.testing.assert_array_equal(fm.pair_lengths(a, b), np.diagonal(FloorMap(fm.size_m, bodies, 0.45, 0.3).lengths(a, b)))
    model = MotionModel(velocity_mps=0.2, scale=1.1, overhead_s=0.7, floor=fm)
    np.testing.assert_allclose(leg_times(model, a, b), np.diagonal(motion_times(model, a, b)), rtol=1e-12)


def test_a_map_of_the_obstacles_near_a_box_keeps_those_and_their_paths():
    far, near = box((15.0, 15.0), (2.0, 2.0)), box((3.0, 3.0), (3.0, 0.4))
    whole = FloorMap((20.0, 20.0), [near, far], margin_m=0.4, wall_m=0.3)
    part = whole.near(np.array([0.0, 0.0]), np.array([6.0, 6.0]))
    assert part.obstacles == (near,)
    a, b = np.array([[3.0, 1.5], [1.0, 5.0]]), np.array([[3.0, 4.5], [5.5, 1.0]])
    np.testing.assert_array_equal(part.lengths(a, b), whole.lengths(a, b))
    assert part.lengths(a, b)[0, 0] > 3.0  # round the wall, not through it


def test_many_blocked_pairs_are_measured_in_blocks_with_the_same_lengths(monkeypatch):
    import planner.floor as floor

    bodies = [box((5.0, 5.0), (6.0, 0.4)), cylinder((2.0, 2.0), 0.5)]
    pts = RNG.uniform(0.3, 9.7, (80, 2))
    whole = FloorMap((10.0, 10.0), bodies, margin_m=0.45, wall_m=0.3)
    pts = pts[whole.free(pts)]
    reference = whole.lengths(pts, pts)
    monkeypatch.setattr(floor, "_BLOCK", 50)  # a few pairs a block
    np.testing.assert_array_equal(FloorMap((10.0, 10.0), bodies, 0.45, 0.3).lengths(pts, pts), reference)
