"""The floor's static obstacles and the shortest paths around them (a visibility graph).

An obstacle is a convex core (a polygon, or a cylinder's centre) grown by a round radius (0 for a
polygon): its body is every point within that radius of the core. A robot keeping `margin` from it keeps
its centre farther than radius + margin from the core. A segment is clear when it nowhere comes closer
than that or, starting closer already (a robot pushed in), comes no closer than its nearer end: the
distance to a convex core along a segment is convex, so one segment-to-core distance decides.

Shortest paths around convex bodies bend only on the bodies' grown outlines. The graph's nodes are the
vertices of polygons circumscribing each grown body (so an edge between two of them never cuts a corner),
its edges every clear pair; all pairs by Dijkstra (scipy's csgraph). Between two query points the path
is the straight line when clear, else the best pair of nodes the two points see.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np
from scipy.sparse.csgraph import shortest_path

Vec = tuple[float, float]

# A grown corner is circumscribed by segments of at most this turn: the outline then lies at most
# 1 / cos(15 deg) - 1 = 3.5% of the margin outside the true rounded body.
CORNER_STEP_DEG = 30.0
# How much farther than the margin the graph's nodes are placed, so that they count as clear.
_NODE_SLACK = 1e-6
_TOL = 1e-9
# Query points are tested against the graph's nodes in blocks of about this many segment-edge pairs.
_BLOCK = 4_000_000
# Path lengths are cached between at most this many distinct points (a matrix of their square).
LENGTH_CACHE_POINTS = 4096
KINDS = ("box", "cylinder", "polygon")


@dataclass(frozen=True)
class Obstacle:
    """A static body: a convex core (counter-clockwise polygon, or one point) grown by `radius_m`."""

    kind: str
    core: tuple[Vec, ...]
    radius_m: float = 0.0
    height_m: float = 1.0

    def core_array(self) -> np.ndarray:
        """The core's vertices, shape (n, 2)."""
        return np.asarray(self.core, float).reshape(-1, 2)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance from each point (P, 2) to the body's surface, negative inside: (P,)."""
        pts = np.asarray(points, float).reshape(-1, 2)
        core = self.core_array()
        if len(core) == 1:
            return np.linalg.norm(pts - core[0], axis=1) - self.radius_m
        a, b = core, np.roll(core, -1, axis=0)
        edge = _point_segment(pts[:, None, :], a[None], b[None]).min(axis=1)
        cross = (b - a)[None, :, 0] * (pts[:, None, 1] - a[None, :, 1]) \
            - (b - a)[None, :, 1] * (pts[:, None, 0] - a[None, :, 0])
        inside = np.all(cross >= 0.0, axis=1)
        return np.where(inside, -edge, edge) - self.radius_m

    def area_m2(self) -> float:
        """The footprint's area: the core's, its perimeter times the radius, and the radius's disc."""
        core = self.core_array()
        nxt = np.roll(core, -1, axis=0)
        shoelace = 0.5 * abs(float(np.sum(core[:, 0] * nxt[:, 1] - nxt[:, 0] * core[:, 1])))
        perimeter = float(np.linalg.norm(nxt - core, axis=1).sum()) if len(core) > 1 else 0.0
        return shoelace + perimeter * self.radius_m + math.pi * self.radius_m ** 2

    def outline(self, margin_m: float = 0.0) -> np.ndarray:
        """A counter-clockwise polygon circumscribing the body grown by `margin_m`: (n, 2)."""
        core = self.core_array()
        grow = self.radius_m + margin_m
        if len(core) == 1:
            count = 16
            angles = (np.arange(count) + 0.5) * 2.0 * math.pi / count
            reach = grow / math.cos(math.pi / count)
            return core[0] + reach * np.column_stack([np.cos(angles), np.sin(angles)])
        if grow <= 0.0:
            return core.copy()
        points = []
        n = len(core)
        for i in range(n):
            before, here, after = core[i - 1], core[i], core[(i + 1) % n]
            # Outward normals of the edges into and out of this corner (counter-clockwise: right of travel).
            n_in = _unit_normal(here - before)
            n_out = _unit_normal(after - here)
            start = math.atan2(n_in[1], n_in[0])
            turn = (math.atan2(n_out[1], n_out[0]) - start) % (2.0 * math.pi)
            steps = max(1, math.ceil(math.degrees(turn) / CORNER_STEP_DEG - 1e-9))
            half = turn / (2.0 * steps)
            reach = grow / math.cos(half)
            for k in range(steps):
                angle = start + (2 * k + 1) * half
                points.append(here + reach * np.array([math.cos(angle), math.sin(angle)]))
        return np.array(points)


def box(center: Vec, size_m: Vec, yaw_deg: float = 0.0, height_m: float = 1.0) -> Obstacle:
    """A box: `size_m[0]` along `yaw_deg` (counter-clockwise from +x), `size_m[1]` across it."""
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    hx, hy = size_m[0] / 2.0, size_m[1] / 2.0
    corners = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
    core = tuple((center[0] + c * x - s * y, center[1] + s * x + c * y) for x, y in corners)
    return Obstacle("box", core, 0.0, height_m)


def cylinder(center: Vec, radius_m: float, height_m: float = 1.0) -> Obstacle:
    """An upright cylinder."""
    return Obstacle("cylinder", ((float(center[0]), float(center[1])),), float(radius_m), height_m)


def convex_polygon(points: Sequence[Vec], height_m: float = 1.0) -> Obstacle:
    """A convex polygon given in either orientation; ValueError if it is not convex or has no area."""
    pts = np.asarray(points, float).reshape(-1, 2)
    if len(pts) < 3:
        raise ValueError("a polygon needs at least 3 points")
    edges = np.roll(pts, -1, axis=0) - pts
    cross = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
    scale = float(np.abs(edges).max()) ** 2
    if np.all(cross <= 1e-12 * scale):
        pts, cross = pts[::-1], -cross[::-1]
    if not np.all(cross > 1e-12 * scale):
        raise ValueError("the points are not a convex polygon with every corner a turn the same way")
    if _turns(pts) > 1:
        raise ValueError("the points wind round more than once: not a convex polygon")
    return Obstacle("polygon", tuple((float(x), float(y)) for x, y in pts), 0.0, height_m)


def _turns(points: np.ndarray) -> int:
    """How many times a closed polygon winds round."""
    edges = np.roll(points, -1, axis=0) - points
    angles = np.arctan2(edges[:, 1], edges[:, 0])
    total = np.sum((np.diff(np.append(angles, angles[0])) + math.pi) % (2.0 * math.pi) - math.pi)
    return round(abs(total) / (2.0 * math.pi))


def _unit_normal(edge: np.ndarray) -> np.ndarray:
    """The outward (right-hand) unit normal of a counter-clockwise polygon's edge."""
    return np.array([edge[1], -edge[0]]) / float(np.hypot(*edge))


def _point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p to segments a-b, broadcasting over leading axes."""
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    px, py = p[..., 0] - a[..., 0], p[..., 1] - a[..., 1]
    length2 = dx * dx + dy * dy
    t = np.clip((px * dx + py * dy) / np.where(length2 > 0.0, length2, 1.0), 0.0, 1.0)
    ex, ey = px - t * dx, py - t * dy
    return np.sqrt(ex * ex + ey * ey)


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


def segment_distance(a: np.ndarray, b: np.ndarray, obstacle: Obstacle) -> np.ndarray:
    """Least distance from each segment a-b ((S, 2) each) to the obstacle's core: (S,), 0 if it touches."""
    a = np.asarray(a, float).reshape(-1, 2)
    b = np.asarray(b, float).reshape(-1, 2)
    core = obstacle.core_array()
    if len(core) == 1:
        return _point_segment(core[0][None], a, b)
    c, e = core[None], np.roll(core, -1, axis=0)[None]
    sa, sb = a[:, None], b[:, None]
    d = np.minimum(np.minimum(_point_segment(sa, c, e), _point_segment(sb, c, e)),
                   np.minimum(_point_segment(c, sa, sb), _point_segment(e, sa, sb)))
    crosses = ((_cross(sa, sb, c) * _cross(sa, sb, e) < 0.0) & (_cross(c, e, sa) * _cross(c, e, sb) < 0.0))
    inside = np.all(_cross(c, e, sa) >= 0.0, axis=1)
    return np.where(inside | np.any(crosses, axis=1), 0.0, d.min(axis=1))


class FloorMap:
    """The floor's obstacles for a robot that keeps `margin_m` from them and `wall_m` from the walls.

    `lengths(A, B)` are shortest-path lengths, `path(a, b)` one such path as a polyline; a point the
    obstacles enclose completely has no path (inf)."""

    def __init__(self, size_m: Vec, obstacles: Sequence[Obstacle], margin_m: float, wall_m: float):
        self.size_m = (float(size_m[0]), float(size_m[1]))
        self.obstacles = tuple(obstacles)
        self.margin_m = float(margin_m)
        self.wall_m = float(wall_m)
        self._cores = _Cores(self.obstacles)
        self.nodes = self._nodes()
        self._node_distance = self.distance(self.nodes)
        self._cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
        # Lengths already computed, by point ids: a dense matrix (NaN unknown), grown as points come.
        self._ids: dict[bytes, int] = {}
        self._known = np.full((0, 0), np.nan)
        self._point_distance = np.full(0, np.nan)
        count = len(self.nodes)
        i, j = np.triu_indices(count, 1)
        seen = self._clear(self.nodes[i], self.nodes[j], self._node_distance[i], self._node_distance[j])
        weights = np.zeros((count, count))
        length = np.linalg.norm(self.nodes[i] - self.nodes[j], axis=1)
        weights[i[seen], j[seen]] = length[seen]
        weights[j[seen], i[seen]] = length[seen]
        if count:
            self._between, self._previous = shortest_path(weights, method="D", directed=False,
                                                          return_predecessors=True)
        else:
            self._between, self._previous = np.zeros((0, 0)), np.zeros((0, 0), int)

    def __getstate__(self) -> dict:
        # Sent to a worker process without what it has cached: the caches may be large, and rebuild.
        state = dict(self.__dict__)
        state.update(_cache={}, _ids={}, _known=np.full((0, 0), np.nan), _point_distance=np.full(0, np.nan))
        return state

    def fresh(self) -> FloorMap:
        """The same floor with empty caches (its graph shared): lengths then do not depend on what
        was asked before, to the last bit."""
        twin = object.__new__(FloorMap)
        twin.__dict__.update(self.__getstate__())
        return twin

    def near(self, lo: np.ndarray, hi: np.ndarray) -> FloorMap:
        """The same floor with only the obstacles that come within the box lo-hi (for a part of a
        large floor whose paths stay near it), with empty caches."""
        kept = [ob for ob in self.obstacles
                if np.all(ob.core_array().min(axis=0) - ob.radius_m <= hi) and np.all(ob.core_array().max(axis=0) + ob.radius_m >= lo)]
        return FloorMap(self.size_m, kept, self.margin_m, self.wall_m)

    def _nodes(self) -> np.ndarray:
        """Corners of every grown outline that lie clear of the walls and of every other obstacle."""
        outlines = [ob.outline(self.margin_m * (1.0 + _NODE_SLACK) + _NODE_SLACK) for ob in self.obstacles]
        if not outlines:
            return np.zeros((0, 2))
        nodes = np.concatenate(outlines)
        w, h = self.size_m
        inside = np.all((nodes >= self.wall_m) & (nodes <= np.array([w, h]) - self.wall_m), axis=1)
        nodes = nodes[inside]
        return nodes[self.distance(nodes) >= self.margin_m]

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance from each point (P, 2) to the nearest obstacle's surface (inf without obstacles)."""
        return self._cores.distance(np.asarray(points, float).reshape(-1, 2))

    def free(self, points: np.ndarray) -> np.ndarray:
        """Whether each point keeps the margin from every obstacle."""
        return self.distance(points) >= self.margin_m - _TOL

    def _clear(self, a: np.ndarray, b: np.ndarray, da: np.ndarray, db: np.ndarray) -> np.ndarray:
        """Whether each segment a-b keeps clear (see the module's docstring); da, db: the ends' distances."""
        floor = np.minimum(self.margin_m, np.minimum(da, db)) - _TOL
        return self._cores.segment_clearance(a, b, self.margin_m) >= floor

    def clear(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether each straight segment a-b ((S, 2) each, or two points) keeps clear of the obstacles."""
        a = np.asarray(a, float).reshape(-1, 2)
        b = np.asarray(b, float).reshape(-1, 2)
        return self._clear(a, b, self.distance(a), self.distance(b))

    def _sight(self, points: np.ndarray) -> np.ndarray:
        """Straight-line length from each point to each node it sees, inf where it sees none: (P, V)."""
        count = len(self.nodes)
        out = np.full((len(points), count), np.inf)
        if not count:
            return out
        dp = self.distance(points)
        p = np.repeat(points, count, axis=0)
        n = np.tile(self.nodes, (len(points), 1))
        seen = self._clear(p, n, np.repeat(dp, count), np.tile(self._node_distance, len(points)))
        length = np.linalg.norm(p - n, axis=1)
        out.reshape(-1)[seen] = length[seen]
        return out

    def _rows(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per point, cached: the nodes it sees (sight, (P, V)) and its path length to every node (reach)."""
        points = np.asarray(points, float).reshape(-1, 2)
        keys = _keys(points)
        fresh: dict[bytes, int] = {}
        for n, k in enumerate(keys):
            if k not in self._cache:
                fresh.setdefault(k, n)
        if fresh:
            sight = self._sight(points[list(fresh.values())])
            reach = _min_plus(sight, self._between)
            for k, s_row, r_row in zip(fresh, sight, reach, strict=True):
                self._cache[k] = (s_row, r_row)
        sight = np.array([self._cache[k][0] for k in keys]).reshape(len(keys), -1)
        reach = np.array([self._cache[k][1] for k in keys]).reshape(len(keys), -1)
        return sight, reach

    def lengths(self, origins: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Shortest-path length from each origin (P, 2) to each target (Q, 2): (P, Q)."""
        a = np.asarray(origins, float).reshape(-1, 2)
        b = np.asarray(targets, float).reshape(-1, 2)
        direct = np.linalg.norm(a[:, None] - b[None], axis=-1)
        if not self.obstacles:
            return direct
        # The search asks for the same points again and again: lengths are kept by pair of point ids.
        ia, ib = self._index(a), self._index(b)
        out = np.full(direct.shape, np.nan)
        ok_a, ok_b = ia >= 0, ib >= 0
        if ok_a.any() and ok_b.any():
            out[np.ix_(ok_a, ok_b)] = self._known[np.ix_(ia[ok_a], ib[ok_b])]
        ii, jj = np.nonzero(np.isnan(out))
        if len(ii):
            out[ii, jj] = self._solve(a[ii], b[jj], ia[ii], ib[jj], direct[ii, jj])
        return out

    def pair_lengths(self, origins: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Shortest-path length from each origin (P, 2) to the target of the same row (P, 2): (P,)."""
        a = np.asarray(origins, float).reshape(-1, 2)
        b = np.asarray(targets, float).reshape(-1, 2)
        direct = np.linalg.norm(a - b, axis=-1)
        if not self.obstacles:
            return direct
        ia, ib = self._index(a), self._index(b)
        out = np.full(direct.shape, np.nan)
        ok = (ia >= 0) & (ib >= 0)
        out[ok] = self._known[ia[ok], ib[ok]]
        todo = np.nonzero(np.isnan(out))[0]
        if len(todo):
            out[todo] = self._solve(a[todo], b[todo], ia[todo], ib[todo], direct[todo])
        return out

    def _solve(self, a: np.ndarray, b: np.ndarray, ia: np.ndarray, ib: np.ndarray, direct: np.ndarray) -> np.ndarray:
        """Path lengths of the pairs a[i]-b[i] (ids ia, ib; direct: their straight lengths), then kept."""
        seen = self._clear(a, b, self._distances(a, ia), self._distances(b, ib))
        got = np.where(seen, direct, np.inf)
        blocked = np.nonzero(~seen)[0]
        if len(self.nodes) and len(blocked):
            # Each distinct point's rows once; the pairs in blocks (a long tour has millions of them).
            ua, from_a = np.unique(a[blocked], axis=0, return_inverse=True)
            ub, to_b = np.unique(b[blocked], axis=0, return_inverse=True)
            from_a, to_b = from_a.reshape(-1), to_b.reshape(-1)
            _, reach = self._rows(ua)
            sight, _ = self._rows(ub)
            step = max(1, _BLOCK // len(self.nodes))
            for r in range(0, len(blocked), step):
                got[blocked[r:r + step]] = np.min(reach[from_a[r:r + step]] + sight[to_b[r:r + step]], axis=1)
        keep = (ia >= 0) & (ib >= 0)
        self._known[ia[keep], ib[keep]] = got[keep]
        self._known[ib[keep], ia[keep]] = got[keep]
        return got

    def _distances(self, points: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """distance(points), kept by point id (ids from _index; -1 computes)."""
        out = self._point_distance[np.maximum(ids, 0)]
        todo = (ids < 0) | np.isnan(out)
        if todo.any():
            out[todo] = self.distance(points[todo])
            keep = todo & (ids >= 0)
            self._point_distance[ids[keep]] = out[keep]
        return out

    def _index(self, points: np.ndarray) -> np.ndarray:
        """Each point's id in the length cache (new points get one), -1 once the cache is full."""
        keys = _keys(points)
        found = list(map(self._ids.get, keys))
        if None in found:
            for n, key in enumerate(keys):
                if found[n] is None:
                    got = self._ids.get(key)
                    if got is None:
                        got = len(self._ids) if len(self._ids) < LENGTH_CACHE_POINTS else -1
                        if got >= 0:
                            self._ids[key] = got
                    found[n] = got
        ids = np.array(found, dtype=np.int64)
        size = len(self._known)
        if len(self._ids) > size:
            grown = np.full((min(LENGTH_CACHE_POINTS, max(256, 2 * len(self._ids))),) * 2, np.nan)
            grown[:size, :size] = self._known
            self._known = grown
            self._point_distance = np.concatenate([self._point_distance, np.full(len(grown) - size, np.nan)])
        return ids

    def path(self, a: Vec | np.ndarray, b: Vec | np.ndarray) -> list[Vec]:
        """A shortest path from a to b as points, a first and b last; [a, b] if none exists."""
        pa, pb = np.asarray(a, float), np.asarray(b, float)
        ends = [(float(pa[0]), float(pa[1])), (float(pb[0]), float(pb[1]))]
        if not self.obstacles or bool(self.clear(pa, pb)[0]) or not len(self.nodes):
            return ends
        (from_a, to_b), _ = self._rows(np.array([pa, pb]))
        total = from_a[:, None] + self._between + to_b[None, :]
        k, m = np.unravel_index(int(np.argmin(total)), total.shape)
        if not np.isfinite(total[k, m]):
            return ends
        chain = [int(m)]
        while chain[-1] != k:
            chain.append(int(self._previous[k, chain[-1]]))
        middle = [(float(self.nodes[n][0]), float(self.nodes[n][1])) for n in reversed(chain)]
        return [ends[0], *middle, ends[1]]

    def last_turns(self, origins: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """For each pair (origins[i], targets[i]), the path's last point before its target: (P, 2)."""
        a = np.asarray(origins, float).reshape(-1, 2)
        b = np.asarray(targets, float).reshape(-1, 2)
        out = a.copy()
        if not self.obstacles or not len(self.nodes):
            return out
        blocked = np.nonzero(~self.clear(a, b))[0]
        if len(blocked):
            # The last turn is the node whose path from the origin plus its sight of the target is least.
            _, reach = self._rows(a[blocked])
            sight, _ = self._rows(b[blocked])
            total = reach + sight
            last = np.argmin(total, axis=1)
            found = np.isfinite(total[np.arange(len(last)), last])
            out[blocked[found]] = self.nodes[last[found]]
        return out


class _Cores:
    """Every obstacle's core at once, for distances from many points in a few array operations."""

    def __init__(self, obstacles: Sequence[Obstacle]):
        polygons = [ob for ob in obstacles if len(ob.core) > 1]
        discs = [ob for ob in obstacles if len(ob.core) == 1]
        # Each polygon's and disc's index among the obstacles given.
        self.polygon_of = np.array([i for i, ob in enumerate(obstacles) if len(ob.core) > 1], dtype=np.intp)
        self.disc_of = np.array([i for i, ob in enumerate(obstacles) if len(ob.core) == 1], dtype=np.intp)
        cores = [ob.core_array() for ob in polygons]
        self.a = np.concatenate(cores) if cores else np.zeros((0, 2))
        self.b = np.concatenate([np.roll(c, -1, axis=0) for c in cores]) if cores else np.zeros((0, 2))
        self.d = self.b - self.a
        self.first = np.cumsum([0] + [len(c) for c in cores[:-1]]).astype(np.intp)
        self.polygon_radius = np.array([ob.radius_m for ob in polygons])
        self.centres = np.array([ob.core[0] for ob in discs], float).reshape(-1, 2)
        self.disc_radius = np.array([ob.radius_m for ob in discs])
        # The polygons' edges padded to one count with empty edges at the first corner (which change
        # no distance, crossing or containment), and their boxes.
        most = max((len(c) for c in cores), default=0)
        pad = [np.repeat(c[:1], most - len(c), axis=0) for c in cores]
        self.pa = np.array([np.vstack([c, p]) for c, p in zip(cores, pad, strict=True)]).reshape(len(cores), most, 2)
        self.pb = np.array([np.vstack([np.roll(c, -1, axis=0), p])
                            for c, p in zip(cores, pad, strict=True)]).reshape(len(cores), most, 2)
        self.box_lo = np.array([c.min(axis=0) for c in cores]).reshape(-1, 2)
        self.box_hi = np.array([c.max(axis=0) for c in cores]).reshape(-1, 2)

    def _near_gaps(self, a: np.ndarray, b: np.ndarray, reach: float) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """(segment, polygon, gap) arrays for the segment-polygon pairs whose boxes come within `reach`
        (only those are measured), block by block."""
        if not len(self.pa):
            return
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        grow = (self.polygon_radius + reach)[None, :, None]
        rows = max(1, _BLOCK // max(1, 8 * len(self.pa)))
        for r in range(0, len(a), rows):
            near = (np.all(lo[r:r + rows, None] <= self.box_hi[None] + grow, axis=2)
                    & np.all(hi[r:r + rows, None] >= self.box_lo[None] - grow, axis=2))
            seg, ob = np.nonzero(near)
            if len(seg):
                yield r + seg, ob, self._polygon_gaps(a[r + seg], b[r + seg], ob)

    def _disc_gaps(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Distance from each segment a[i]-b[i] to each disc's surface: (S, discs)."""
        return _point_segment(self.centres[None], a[:, None, :], b[:, None, :]) - self.disc_radius[None]

    def segment_clearance(self, a: np.ndarray, b: np.ndarray, reach: float = math.inf) -> np.ndarray:
        """Least distance from each segment a-b ((S, 2) each) to any body's surface (0 where a core is
        touched, minus the radius), or inf where every body is farther than `reach`: (S,)."""
        out = np.full(len(a), np.inf)
        for seg, _, gap in self._near_gaps(a, b, reach):
            np.minimum.at(out, seg, gap)
        if len(self.centres):
            out = np.minimum(out, self._disc_gaps(a, b).min(axis=1))
        return out

    def crossed(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every (segment, obstacle) pair where segment a[i]-b[i] touches the obstacle's body (its core
        grown by its radius): two index arrays, obstacles in the order given."""
        segs, obs = [], []
        for seg, ob, gap in self._near_gaps(a, b, 0.0):
            segs.append(seg[gap <= 0.0])
            obs.append(self.polygon_of[ob[gap <= 0.0]])
        if len(self.centres):
            seg, ob = np.nonzero(self._disc_gaps(a, b) <= 0.0)
            segs.append(seg)
            obs.append(self.disc_of[ob])
        if not segs:
            return np.zeros(0, np.intp), np.zeros(0, np.intp)
        return np.concatenate(segs).astype(np.intp), np.concatenate(obs).astype(np.intp)

    def _polygon_gaps(self, a: np.ndarray, b: np.ndarray, ob: np.ndarray) -> np.ndarray:
        """Distance from each segment a[i]-b[i] to polygon ob[i]'s surface (0 where it touches the core)."""
        sa, sb, c, e = a[:, None, :], b[:, None, :], self.pa[ob], self.pb[ob]
        # An edge's end is the next edge's start: three distances cover all four.
        d = np.minimum(np.minimum(_point_segment(sa, c, e), _point_segment(sb, c, e)), _point_segment(c, sa, sb))
        ca, cb = _cross(c, e, sa), _cross(c, e, sb)
        crosses = np.any((_cross(sa, sb, c) * _cross(sa, sb, e) < 0.0) & (ca * cb < 0.0), axis=1)
        inside = np.all(ca >= 0.0, axis=1)
        return np.where(inside | crosses, 0.0, d.min(axis=1)) - self.polygon_radius[ob]

    def distance(self, pts: np.ndarray) -> np.ndarray:
        """Distance from each point (P, 2) to the nearest body's surface, negative inside: (P,)."""
        out = np.full(len(pts), np.inf)
        rows = max(1, _BLOCK // max(1, len(self.a) + len(self.centres)))
        for r in range(0, len(pts), rows):
            p = pts[r:r + rows]
            if len(self.a):
                edge = np.minimum.reduceat(_point_segment(p[:, None, :], self.a[None], self.b[None]), self.first, axis=1)
                d = self.d
                cross = d[None, :, 0] * (p[:, None, 1] - self.a[None, :, 1]) - d[None, :, 1] * (p[:, None, 0] - self.a[None, :, 0])
                inside = np.logical_and.reduceat(cross >= 0.0, self.first, axis=1)
                signed = np.where(inside, -edge, edge) - self.polygon_radius[None, :]
                out[r:r + rows] = np.minimum(out[r:r + rows], signed.min(axis=1))
            if len(self.centres):
                disc = np.linalg.norm(p[:, None, :] - self.centres[None], axis=-1) - self.disc_radius[None, :]
                out[r:r + rows] = np.minimum(out[r:r + rows], disc.min(axis=1))
        return out


def crossings(a: np.ndarray, b: np.ndarray, obstacles: Sequence[Obstacle]) -> tuple[np.ndarray, np.ndarray]:
    """Every (segment, obstacle) pair where segment a[i]-b[i] ((S, 2) each) touches the obstacle's
    body: two index arrays, obstacles indexed as given."""
    a = np.asarray(a, float).reshape(-1, 2)
    b = np.asarray(b, float).reshape(-1, 2)
    return footprints(obstacles).crossed(a, b)


_FOOTPRINTS: dict[tuple[Obstacle, ...], _Cores] = {}


def footprints(obstacles: Sequence[Obstacle]) -> _Cores:
    """The obstacles' cores in arrays, built once per set of obstacles (a few sets per process)."""
    key = tuple(obstacles)
    cores = _FOOTPRINTS.get(key)
    if cores is None:
        if len(_FOOTPRINTS) >= 16:
            _FOOTPRINTS.clear()
        cores = _FOOTPRINTS[key] = _Cores(key)
    return cores


def _keys(points: np.ndarray) -> list[bytes]:
    """Each point's exact coordinates as a hashable key (its 16 bytes)."""
    rows = np.ascontiguousarray(np.asarray(points, float).reshape(-1, 2)).view(np.dtype((np.void, 16))).ravel()
    return cast(list[bytes], rows.tolist())


def _min_plus(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """(min, +) matrix product: out[i, j] = min_k left[i, k] + right[k, j]."""
    out = np.empty((left.shape[0], right.shape[1]))
    rows = max(1, _BLOCK // max(1, right.size))
    for r in range(0, left.shape[0], rows):
        out[r:r + rows] = np.min(left[r:r + rows, :, None] + right[None], axis=1)
    return out
