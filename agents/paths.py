"""Paths around the floor's static obstacles: shortest paths on a grid graph, pulled taut.

ORCA only avoids collisions locally: aimed straight at a goal behind two harvesters closer together
than the robot is wide, it stops in front of the gap for good. A robot therefore drives along a path
that goes around static obstacles (Dijkstra over free grid cells, scipy's csgraph), and ORCA handles
the robots it meets on the way.
"""

from __future__ import annotations

import math
from functools import cached_property, lru_cache

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import dijkstra

from agents.interface import Floor
from planner.floor import Obstacle, convex_polygon, segment_distance

Vec = tuple[float, float]
Point = Vec | np.ndarray  # a position as agents pass it around: a pair or a numpy (2,) array


def _segment_clear(a: np.ndarray, b: np.ndarray, centres: np.ndarray, keep: np.ndarray) -> bool:
    """Whether the segment a-b keeps keep[i] from every centre i."""
    if not len(centres):
        return True
    d = b - a
    length2 = float(d @ d)
    t = np.clip(((centres - a) @ d) / length2, 0.0, 1.0) if length2 > 0 else np.zeros(len(centres))
    closest = a + t[:, None] * d
    return bool(np.all(np.linalg.norm(centres - closest, axis=1) >= keep))


def floor_polygons(floor: Floor) -> tuple[Obstacle, ...]:
    """The floor's polygons as obstacles that measure distances (built once per set of polygons)."""
    return _as_obstacles(floor.polygons) if floor.polygons else ()


@lru_cache(maxsize=64)
def _as_obstacles(polygons: tuple[tuple[Vec, ...], ...]) -> tuple[Obstacle, ...]:
    return tuple(convex_polygon(p) for p in polygons)


def static_distance(floor: Floor, points: np.ndarray) -> np.ndarray:
    """Distance from each point (P, 2) to the surface of the nearest wall, disc or polygon: (P,)."""
    pts = np.asarray(points, float).reshape(-1, 2)
    w, h = floor.size_m
    out = np.minimum(np.minimum(pts[:, 0], w - pts[:, 0]), np.minimum(pts[:, 1], h - pts[:, 1]))
    for d in floor.obstacles:
        out = np.minimum(out, np.hypot(pts[:, 0] - d.position[0], pts[:, 1] - d.position[1]) - d.radius_m)
    for polygon in floor_polygons(floor):
        out = np.minimum(out, polygon.distance(pts))
    return out


# The static margins paths are built for come in steps of this: a handful of graphs per floor.
GROW_STEP_M = 0.025


class FloorPaths:
    """Shortest obstacle-free paths for a robot of a given radius on one floor."""

    def __init__(self, floor: Floor, robot_radius_m: float, cell_m: float = 0.1, margin_m: float = 0.03):
        self.floor = floor
        self.robot_radius_m = robot_radius_m
        self.margin_m = margin_m
        self._grown: dict[int, FloorPaths] = {}
        self.centres = np.array([d.position for d in floor.obstacles], float).reshape(-1, 2)
        radii = np.array([d.radius_m for d in floor.obstacles], float)
        self.keep_m = robot_radius_m + radii + margin_m  # per disc
        self.wall_m = robot_radius_m + margin_m
        self.polygons = floor_polygons(floor)
        w, h = floor.size_m
        self.cell_m = cell_m
        self.xs = np.arange(self.wall_m, w - self.wall_m + 1e-9, cell_m)
        self.ys = np.arange(self.wall_m, h - self.wall_m + 1e-9, cell_m)

    # The grid and its graph are built on the first route that needs them: most robots' lines stay
    # clear for a round, and a hundred robot processes building a 44 m floor's 2 x 10^5 nodes each
    # took half their start-up.

    @cached_property
    def nodes(self) -> np.ndarray:
        """(N, 2): the grid's nodes, x-major."""
        gx, gy = np.meshgrid(self.xs, self.ys, indexing="ij")
        return np.column_stack([gx.ravel(), gy.ravel()])

    @cached_property
    def free(self) -> np.ndarray:
        """(N,): whether each node keeps the robot clear of every disc and polygon."""
        free = self._clear_of_discs().ravel()
        for polygon in self.polygons:
            free &= polygon.distance(self.nodes) >= self.wall_m
        return free

    @cached_property
    def graph(self) -> csr_matrix:
        """The free nodes' 8-neighbour graph, edge weights their lengths."""
        free, cell_m = self.free, self.cell_m
        nx, ny = len(self.xs), len(self.ys)
        index = np.arange(nx * ny).reshape(nx, ny)
        rows, cols, weights = [], [], []
        for dx, dy in ((1, 0), (0, 1), (1, 1), (1, -1)):
            a = index[max(0, -dx):nx - max(0, dx), max(0, -dy):ny - max(0, dy)].ravel()
            b = index[max(0, dx):nx - max(0, -dx) or None, max(0, dy):ny - max(0, -dy) or None].ravel()
            ok = free[a] & free[b]
            rows.append(a[ok])
            cols.append(b[ok])
            weights.append(np.full(int(ok.sum()), cell_m * math.hypot(dx, dy)))
        rows_a, cols_a, w_a = np.concatenate(rows), np.concatenate(cols), np.concatenate(weights)
        return coo_matrix((np.concatenate([w_a, w_a]), (np.concatenate([rows_a, cols_a]),
                                                       np.concatenate([cols_a, rows_a]))),
                          shape=(len(self.nodes), len(self.nodes))).tocsr()

    def _clear_of_discs(self) -> np.ndarray:
        """(nx, ny): whether each grid node keeps its distance from every disc; each disc looks only at
        the nodes in its own box (a large floor's 200 discs against all its nodes at once took 300 MB)."""
        free = np.ones((len(self.xs), len(self.ys)), bool)
        for (cx, cy), keep in zip(self.centres, self.keep_m):
            i = slice(*np.searchsorted(self.xs, [cx - keep, cx + keep], side="left"))
            j = slice(*np.searchsorted(self.ys, [cy - keep, cy + keep], side="left"))
            free[i, j] &= np.hypot(self.xs[i, None] - cx, self.ys[None, j] - cy) >= keep
        return free

    def grown(self, margin_m: float) -> FloorPaths:
        """These paths for a robot keeping `margin_m` from every static body (rounded up to
        GROW_STEP_M; never less than this one's margin), built once per step."""
        steps = math.ceil(max(margin_m - self.margin_m, 0.0) / GROW_STEP_M - 1e-9)
        if steps == 0:
            return self
        if steps not in self._grown:
            self._grown[steps] = FloorPaths(self.floor, self.robot_radius_m, self.cell_m,
                                            self.margin_m + steps * GROW_STEP_M)
        return self._grown[steps]

    def clear(self, a: Point, b: Point, polygon_extra_m: float = 0.0) -> bool:
        """Whether the straight line from a to b keeps clear of every static disc and polygon (the
        polygons by `polygon_extra_m` more); from a point already nearer one, the line may leave it
        but not go nearer."""
        pa, pb = np.asarray(a, float), np.asarray(b, float)
        keep = self.keep_m - 0.02
        if len(self.centres):
            keep = np.minimum(keep, np.linalg.norm(self.centres - pa, axis=1) - 1e-9)
        if not _segment_clear(pa, pb, self.centres, keep):
            return False
        keep = self.wall_m - 0.02 + polygon_extra_m
        # A robot already nearer a polygon (pushed in) may leave it, but not go nearer still.
        return all(float(segment_distance(pa, pb, p)[0]) >= min(keep, float(p.distance(pa)[0]) - 1e-9)
                   for p in self.polygons)

    def _nearest_free(self, p: np.ndarray) -> int:
        """The free node nearest p (the lowest index among equals), looking at the nodes around p first."""
        nx, ny = len(self.xs), len(self.ys)
        i0, j0 = (int(round((p[k] - self.wall_m) / self.cell_m)) for k in (0, 1))
        if 0 <= i0 < nx and 0 <= j0 < ny:
            for r in (2, 8, 32):
                i, j = np.arange(max(i0 - r, 0), min(i0 + r + 1, nx)), np.arange(max(j0 - r, 0), min(j0 + r + 1, ny))
                index = (i[:, None] * ny + j[None, :]).ravel()  # ascending, as in the whole grid
                d = np.linalg.norm(self.nodes[index] - p, axis=1)
                d[~self.free[index]] = np.inf
                k = int(np.argmin(d))
                # p lies within half a cell of node (i0, j0): every node outside the box is farther.
                if d[k] < (r + 0.5) * self.cell_m - 1e-9:
                    return int(index[k])
        d = np.linalg.norm(self.nodes - p, axis=1)
        d[~self.free] = np.inf
        return int(np.argmin(d))

    def _tree(self, start: int, goal: int) -> np.ndarray:
        """Dijkstra's predecessors from `start`, far enough to hold the shortest path to `goal`.

        A search bounded at a few times the straight distance settles only the nodes near the two
        points (a large floor has 10^5); the bound is doubled until the goal is inside it, and lifted
        once it would reach across the floor."""
        straight = float(np.linalg.norm(self.nodes[goal] - self.nodes[start]))
        across = float(np.hypot(*self.floor.size_m)) * 2.0
        bound = 1.5 * straight + 2.0
        while bound < across:
            _, predecessors = dijkstra(self.graph, indices=start, return_predecessors=True, limit=bound)
            if predecessors[goal] >= 0 or goal == start:
                return predecessors
            bound *= 2.0
        return dijkstra(self.graph, indices=start, return_predecessors=True)[1]

    def route(self, a: Point, b: Point) -> list[Vec]:
        """Waypoints from a to b (b last) around the static discs; [b] when the line is clear or no path exists."""
        pa, pb = np.asarray(a, float), np.asarray(b, float)
        end = (float(pb[0]), float(pb[1]))
        if self.clear(pa, pb) or not self.free.any():
            return [end]
        start, goal = self._nearest_free(pa), self._nearest_free(pb)
        predecessors = self._tree(start, goal)
        if predecessors[goal] < 0 and goal != start:
            return [end]
        chain = [goal]
        while chain[-1] != start:
            chain.append(int(predecessors[chain[-1]]))
        points = [pa] + [self.nodes[i] for i in reversed(chain)] + [pb]
        # Pull the path taut: from each point, jump to the farthest one still in plain sight.
        taut, i = [], 0
        while i < len(points) - 1:
            j = len(points) - 1
            while j > i + 1 and not self.clear(points[i], points[j]):
                j -= 1
            taut.append((float(points[j][0]), float(points[j][1])))
            i = j
        return taut


@lru_cache(maxsize=16)
def floor_paths(floor: Floor, robot_radius_m: float) -> FloorPaths:
    """The paths of one floor for robots of one radius, shared by every robot of a process that drives
    there (they hold only caches: the grid, its graph and the grown variants)."""
    return FloorPaths(floor, robot_radius_m)


class Pursuit:
    """Follows a route to a goal: the waypoint to head for now, re-routed when the goal changes or
    the waypoint drops out of sight (the robot was pushed off its path)."""

    def __init__(self, paths: FloorPaths | None, reached_m: float = 0.15):
        self.paths = paths
        self.reached_m = reached_m
        self._goal: Vec | None = None
        self._used: FloorPaths | None = None  # the grown paths the route was found on
        self._route: list[Vec] = []

    def target(self, position: Point, goal: Point, margin_m: float = 0.0) -> tuple[Vec, bool]:
        """The point to head for and whether it is the goal itself, on paths that keep `margin_m`
        from the static bodies (the margin ORCA grows them by: a path through a gap ORCA will not
        pass holds the robot in front of it)."""
        goal = (float(goal[0]), float(goal[1]))
        if self.paths is None:
            return goal, True
        paths = self.paths.grown(margin_m)
        if (goal != self._goal or paths is not self._used or not self._route
                or not paths.clear(position, self._route[0])):
            self._goal, self._used = goal, paths
            self._route = paths.route(position, goal)
        while len(self._route) > 1 and (math.dist(position, self._route[0]) < self.reached_m
                                        or paths.clear(position, self._route[1])):
            self._route.pop(0)
        return self._route[0], len(self._route) == 1
