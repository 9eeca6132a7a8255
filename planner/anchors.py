"""Candidate anchors: DBSCAN clusters, their K-Chebyshev centres (beam-aware too), rings, a grid."""

from __future__ import annotations

from contextlib import AbstractContextManager
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError
from sklearn.cluster import DBSCAN, KMeans
from threadpoolctl import ThreadpoolController

from planner.highs import INF, solve_dense_lp
from planner.problem import Problem

# The min-max distance is linearised over this many directions: the radius it reports is
# at most 1 - cos(pi / 64) = 0.12 % short of the true one.
POLYGON_SIDES = 64
EDGE_SLACK_DEG = 0.05
MAX_GRID_POINTS = 1500
# Rings round a point that cannot be an anchor are tested this many at a time (nearest first).
RING_BLOCK = 8
_DIRECTIONS = np.stack(
    [np.cos(np.linspace(0, 2 * np.pi, POLYGON_SIDES, endpoint=False)),
     np.sin(np.linspace(0, 2 * np.pi, POLYGON_SIDES, endpoint=False))], axis=1)


@dataclass(frozen=True)
class Candidates:
    """Candidate anchor points and where each came from (for figures and tests)."""

    points: np.ndarray  # (M, 2)
    kinds: tuple[str, ...]  # "chebyshev", "chebyshev-beam", "ring", "grid"
    initial: tuple[tuple[int, ...], ...]  # per clustering: indices of its cluster anchors


def one_thread() -> AbstractContextManager[object]:
    """scikit-learn's OpenMP held to one thread while in this context. A process whose OpenMP has
    started its thread team and that then forks (a process pool's workers) leaves its children
    waiting on that team for good; planning's clusterings are too small to gain from threads."""
    if not _THREADPOOLS:
        _THREADPOOLS.append(ThreadpoolController())  # it reads the loaded libraries: once
    return _THREADPOOLS[0].limit(limits=1, user_api="openmp")


_THREADPOOLS: list[ThreadpoolController] = []


def kmeans(points: np.ndarray, groups: int, seed: int, *, n_init: int = 4,
           weights: np.ndarray | None = None) -> KMeans:
    """scikit-learn's k-means, fitted on one thread (one_thread)."""
    with one_thread():
        return KMeans(n_clusters=groups, n_init=n_init, random_state=seed).fit(points, sample_weight=weights)


def dbscan_clusters(points: np.ndarray, eps_m: float, min_samples: int = 2) -> list[np.ndarray]:
    """DBSCAN clusters as index arrays (found on one thread: one_thread); outliers become singleton clusters."""
    with one_thread():
        labels = DBSCAN(eps=eps_m, min_samples=min_samples).fit(points).labels_
    clusters = [np.nonzero(labels == label)[0] for label in sorted(set(labels) - {-1})]
    return clusters + [np.array([i]) for i in np.nonzero(labels == -1)[0]]


def chebyshev_centre(
    points: np.ndarray,
    *,
    sector_deg: tuple[float, float] | None = None,
    clearance_m: float = 0.0,
    bounds: tuple[tuple[float, float], tuple[float, float]] | None = None,
) -> tuple[np.ndarray, float] | None:
    """Point minimising the largest distance to `points` (the K-Chebyshev centre).

    With a sector, every point must also lie inside it as seen from the centre, at least
    `clearance_m` ahead along the sector's middle: the paper's beam-aware variant. Returns
    (centre, true radius), or None when no such centre exists inside `bounds`.
    """
    points = np.asarray(points, float).reshape(-1, 2)
    if len(points) == 1:
        # One point: the centre is the point itself, or straight behind it along the sector's middle.
        centre = points[0].copy()
        if sector_deg is not None:
            mid = np.radians((sector_deg[0] + sector_deg[1]) / 2.0)
            centre -= clearance_m * np.array([np.cos(mid), np.sin(mid)])
        inside = bounds is None or all(lo <= v <= hi for v, (lo, hi) in zip(centre, bounds, strict=True))
        if inside:
            return centre, float(np.linalg.norm(points[0] - centre))
    if sector_deg is not None and sector_deg[1] - sector_deg[0] > 180.0:
        # A sector wider than a half-plane is not convex: use its better half, a sound inner bound.
        lo, hi = sector_deg
        mid = (lo + hi) / 2.0
        halves = [chebyshev_centre(points, sector_deg=s, clearance_m=clearance_m, bounds=bounds)
                  for s in ((lo, mid), (mid, hi))]
        found = [h for h in halves if h is not None]
        return min(found, key=lambda h: h[1]) if found else None
    # Only the hull's corners constrain: distance, sector and clearance all hold for convex
    # combinations of points that satisfy them.
    corners = hull_corners(points)
    # Variables (a, b, r): for every point and direction u, u . (c - x) <= r.
    dirs = np.tile(_DIRECTIONS, (len(corners), 1))
    rows = [np.column_stack([dirs, -np.ones(len(dirs))])]
    rhs = [np.einsum("ij,ij->i", dirs, np.repeat(corners, POLYGON_SIDES, axis=0))]
    if sector_deg is not None:
        # A hair inside the sector, so that no harvester sits exactly on its edge.
        lo, hi = np.radians(sector_deg) + np.radians(EDGE_SLACK_DEG) * np.array([1.0, -1.0])
        e_lo = np.array([np.cos(lo), np.sin(lo)])
        e_hi = np.array([np.cos(hi), np.sin(hi)])
        mid = (lo + hi) / 2.0
        e_mid = np.array([np.cos(mid), np.sin(mid)])
        for x in corners:
            # x - c counter-clockwise of e_lo, clockwise of e_hi, and clearance ahead along e_mid.
            rows.append(np.array([[-e_lo[1], e_lo[0], 0.0], [e_hi[1], -e_hi[0], 0.0], [*e_mid, 0.0]]))
            rhs.append(np.array([e_lo[0] * x[1] - e_lo[1] * x[0], x[0] * e_hi[1] - x[1] * e_hi[0],
                                 e_mid.dot(x) - clearance_m]))
    lower, upper = np.array([-INF, -INF, 0.0]), np.full(3, INF)
    if bounds is not None:
        lower[:2] = [bounds[0][0], bounds[1][0]]
        upper[:2] = [bounds[0][1], bounds[1][1]]
    x = solve_dense_lp(np.array([0.0, 0.0, 1.0]), np.vstack(rows), np.concatenate(rhs), lower, upper)
    if x is None:
        return None
    centre = x[:2]
    return centre, float(np.max(np.linalg.norm(points - centre, axis=1)))


def hull_corners(points: np.ndarray) -> np.ndarray:
    """The corners of the points' convex hull (all points when they are too few or collinear)."""
    if len(points) < 4:
        return points
    try:
        return points[ConvexHull(points).vertices]
    except QhullError:
        return points


def repair_anchor(problem: Problem, point: np.ndarray, rounds: int = 12) -> np.ndarray | None:
    """Nearby point that keeps the clearances from harvesters and walls, or None."""
    p = np.asarray(point, float).copy()
    c = problem.min_anchor_clearance_m
    lo = np.full(2, problem.wall_clearance_m)
    hi = np.asarray(problem.area_m, float) - problem.wall_clearance_m
    for _ in range(rounds):
        p = np.clip(p, lo, hi)
        diff = p - problem.harvesters
        d = np.linalg.norm(diff, axis=1)
        k = int(np.argmin(d))
        if d[k] >= c - 1e-9:
            break
        direction = diff[k] / d[k] if d[k] > 1e-9 else np.array([1.0, 0.0])
        p = problem.harvesters[k] + direction * (c + 1e-3)
    p = np.clip(p, lo, hi)
    if problem.anchor_is_allowed(p)[0]:
        return p
    # Pushing oscillates inside a dense cluster: take the nearest allowed point on growing rings.
    angles = np.linspace(0.0, 2 * np.pi, 32, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    origin = np.asarray(point, float)
    radii = np.arange(0.05, max(problem.area_m), 0.05)
    for first in range(0, len(radii), RING_BLOCK):
        around = (origin + radii[first:first + RING_BLOCK, None, None] * ring[None]).reshape(-1, 2)
        ok = problem.anchor_is_allowed(around)
        if ok.any():
            return around[np.argmax(ok)]
    return None


def cluster_anchors(problem: Problem, cluster: np.ndarray) -> list[tuple[np.ndarray, float, str]]:
    """The omnidirectional and every beam-aware K-Chebyshev centre of one cluster."""
    pts = problem.harvesters[cluster]
    bounds = ((problem.wall_clearance_m, problem.area_m[0] - problem.wall_clearance_m),
              (problem.wall_clearance_m, problem.area_m[1] - problem.wall_clearance_m))
    found = []
    omni = chebyshev_centre(pts, bounds=bounds)
    if omni is not None:
        fixed = repair_anchor(problem, omni[0])
        if fixed is not None:
            found.append((fixed, float(np.max(np.linalg.norm(pts - fixed, axis=1))), "chebyshev"))
    for sector in problem.planning_energy.codebook.sectors_deg:
        beam = chebyshev_centre(pts, sector_deg=sector, clearance_m=problem.min_anchor_clearance_m,
                                bounds=bounds)
        if beam is not None:
            fixed = repair_anchor(problem, beam[0])
            if fixed is not None:
                found.append((fixed, float(np.max(np.linalg.norm(pts - fixed, axis=1))), "chebyshev-beam"))
    return found


def _quickest(problem: Problem, cluster: np.ndarray, found: list[tuple[np.ndarray, float, str]]) -> int:
    """Which of a cluster's centres charges the cluster alone in the least dwell (ties: the
    smallest worst-case distance): a beam-aware centre beside the cluster often beats the
    omnidirectional one in its middle that needs every beam."""
    table = problem.planning_energy.power_table(problem.harvesters[cluster], np.array([f[0] for f in found]))
    need = np.asarray(problem.requirement_j, float)[cluster][:, None, None] / np.maximum(table, 1e-30)
    # The dwell when each harvester is charged by its best beam alone: feasible, and cheaper to
    # rank by than the LP.
    best = np.argmin(need, axis=2)  # (K, M)
    beams = table.shape[2]
    dwell = [sum(np.max(need[best[:, m] == n, m, n], initial=0.0) for n in range(beams)) for m in range(len(found))]
    return min(range(len(found)), key=lambda m: (dwell[m], found[m][1]))


def ring_points(problem: Problem) -> np.ndarray:
    """Points beside every harvester, placed so it sits mid-beam or between two beams."""
    c = problem.min_anchor_clearance_m
    radii = (c + 0.05, c + 0.45) if len(problem.harvesters) <= 150 else (c + 0.15,)
    middles = np.radians(problem.planning_energy.codebook.middles_deg())
    angles = np.concatenate([middles, middles + np.pi / problem.energy.codebook.size])
    offsets = np.concatenate([r * np.stack([np.cos(angles), np.sin(angles)], axis=1) for r in radii])
    # The robot sits behind the harvester as seen along the beam, hence the minus.
    return (problem.harvesters[:, None, :] - offsets[None, :, :]).reshape(-1, 2)


def grid_points(problem: Problem) -> np.ndarray:
    """A coarse grid over the floor inside the wall clearance."""
    w = problem.wall_clearance_m
    # Never more than about MAX_GRID_POINTS: on large floors the grid coarsens.
    s = max(problem.grid_spacing_m, float(np.sqrt(problem.area_m[0] * problem.area_m[1] / MAX_GRID_POINTS)))
    xs = np.arange(w, problem.area_m[0] - w + 1e-9, s)
    ys = np.arange(w, problem.area_m[1] - w + 1e-9, s)
    return np.array([(x, y) for x in xs for y in ys]).reshape(-1, 2)


def candidate_anchors(problem: Problem) -> Candidates:
    """Candidate anchors from several DBSCAN radii, enriched by rings around harvesters and a grid."""
    points: list[np.ndarray] = []
    kinds: list[str] = []
    initial = []
    everything = [np.arange(len(problem.harvesters))]
    # Most clusters recur across radii: their centres are computed once.
    centres: dict[tuple[int, ...], list[tuple[np.ndarray, float, str]]] = {}
    quickest: dict[tuple[int, ...], int] = {}
    # Each DBSCAN radius gives a clustering; so does the whole floor as one cluster (one stop).
    for clusters in [dbscan_clusters(problem.harvesters, eps) for eps in problem.dbscan_eps_m] + [everything]:
        chosen, quick = [], []
        for cluster in clusters:
            key = tuple(int(i) for i in cluster)
            if key not in centres:
                centres[key] = cluster_anchors(problem, cluster)
            found = centres[key]
            for p, _, kind in found:
                points.append(p)
                kinds.append(kind)
            if found:
                # The cluster's initial anchor: the centre with the smallest worst-case distance,
                # and in a second selection the one that charges the cluster quickest.
                first = len(points) - len(found)
                chosen.append(first + min(range(len(found)), key=lambda i: found[i][1]))
                if key not in quickest:
                    quickest[key] = _quickest(problem, cluster, found)
                quick.append(first + quickest[key])
        initial.extend([chosen, quick])
    extra = [(ring_points(problem), "ring"), (grid_points(problem), "grid")]
    for pts, kind in extra:
        ok = pts[problem.anchor_is_allowed(pts)]
        points.extend(ok)
        kinds.extend([kind] * len(ok))
    pts = np.array(points).reshape(-1, 2)
    # Merge near-duplicates (within 2 cm) keeping the first, so cluster centres keep their kind.
    keys = np.round(pts / 0.02).astype(np.int64)
    _, firsts, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    keep = np.sort(firsts)
    remap = {old: new for new, old in enumerate(keep)}
    index_of = np.array([remap[firsts[inverse[i]]] for i in range(len(pts))])
    init = tuple(tuple(sorted({int(index_of[i]) for i in chosen})) for chosen in initial)
    return Candidates(pts[keep], tuple(kinds[i] for i in keep), init)


def exact_candidates(candidates: Candidates, limit: int = 25) -> np.ndarray:
    """The K-Chebyshev anchors of every DBSCAN radius (coarsest first), at most `limit` of them."""
    chosen: list[int] = []
    for init in reversed(candidates.initial):
        for i in init:
            if i not in chosen and len(chosen) < limit:
                chosen.append(i)
    return candidates.points[chosen]
