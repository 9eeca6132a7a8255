"""Joint anchor selection, route and dwell: iterated local search around route + allocation.

Drop, add and swap moves over the candidate anchors, and splits (a second stop 10-25 cm beside a
stop, whose beams' edges fall elsewhere), ranked by the LP's reduced costs and travel estimates so
that only promising ones are solved (and skipped when the LP's dual bound shows they cannot gain),
descend from several starts (each DBSCAN radius's K-Chebyshev anchors, one stop for all, a stop
beside each harvester). The best local optima are then polished: kicks (shakes to nearby
candidates, or drop-and-add) from the best make it an iterated local search; deep drops re-search
the best without one anchor; relocation (L-BFGS-B on the gradient the LP's duals give) moves
anchors off the candidate list to where motion and charging balance; last, a compass search steps
each anchor across the beams' edges, which gradients do not see. Every random choice comes from
the problem's seed and every budget is a count, so a seed fixes the plan."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from planner.allocation import DwellLp, allocate
from planner.anchors import Candidates, candidate_anchors, kmeans, repair_anchor
from planner.models import leg_times, motion_bounds, motion_times
from planner.parallel import map_parts
from planner.plan import Plan, make_plan
from planner.problem import Problem
from planner.route import solve_tour

# During the search, power below this fraction of a harvester's best candidate power counts as
# zero: the LP gets sparse and conservative; the final allocation uses the full table.
TRUNCATE_FRACTION = 0.005
RELOCATE_EVALUATIONS = 10
RELOCATE_STEPS_M = (0.3, 0.1, 0.03)  # one anchor at a time: steps tried along its gradient
RELOCATE_AGAIN = 2e-3  # relocate again only after a relocation that gained this fraction
STARTS = 6  # descents from the best of the starting selections
ELITE = 2  # local optima polished by kicks (the best only), deep drops and relocation
SHAKE_P = 0.5  # a kick's chance to move anchors to nearby candidates (else drop and add)
SHAKE_NEAR = 12  # a shaken anchor moves to one of this many nearest candidates
SHAKE_ADD = 0.5  # a shake's chance to also add a candidate near the moved anchor
DENSE_START_MAX = 40  # up to this many harvesters, also start from a stop beside each
POOL_MIN = 200  # columns the LP pool may hold before it is rebuilt ...
POOL_FACTOR = 2  # ... or this many times the columns of the LP at hand
# A move must gain at least this fraction of the mission time to be taken.
GAIN = 1e-4
# Floors with more harvesters than this are planned by regions (planner/decompose.py): the search
# in one piece slows steeply with size, and its regions' plans are no worse (BENCHMARKS.md).
DECOMPOSE_ABOVE = 150
FEW_STOPS = (2, 3, 4)  # k-means groups of the few-stop starts
DEEP_ELITE = 1  # deep drops polish the best local optimum only (the second gained little for its LPs)
# A split puts a second stop this far from a stop, in 8 directions: beams whose edges fall elsewhere,
# which the candidates' spacing cannot offer (BENCHMARKS.md, the quality table).
SPLIT_RADII_M = (0.1, 0.25)
_ANGLES = np.arange(8) * np.pi / 4
_DIRECTIONS = np.column_stack([np.cos(_ANGLES), np.sin(_ANGLES)])
SPLIT_OFFSETS = np.concatenate([r * _DIRECTIONS for r in SPLIT_RADII_M])
# The last polish steps each anchor this far in 8 directions, in turn, the steps halving.
COMPASS_STEPS_M = (0.2, 0.1, 0.05)


class OutOfTime(Exception):
    """The search's time limit has passed: it stops where it is and keeps its best plan."""


@dataclass(frozen=True)
class _State:
    """Anchors in tour order with their evaluation."""

    points: np.ndarray  # (S, 2)
    cost: float
    tour_s: float
    dwell: np.ndarray  # (S, N)
    duals: np.ndarray  # (K,)


class _Search:
    """Evaluation machinery shared by all moves: cached LPs over normalised power tables."""

    def __init__(self, problem: Problem, candidates: Candidates, relocate: bool = True,
                 deadline: float | None = None, clock: Callable[[], float] = time.monotonic):
        self.problem = problem
        self.deadline = deadline  # the clock's time past which no plan is evaluated (OutOfTime)
        self.clock = clock
        self.best: _State | None = None  # the best plan evaluated so far
        self.relocating = relocate
        self.energy = problem.planning_energy
        self.req = np.asarray(problem.requirement_j, float)
        self.cands = candidates.points
        rate = self.energy.power_table(problem.harvesters, self.cands) / self.req[:, None, None]
        self.floor = TRUNCATE_FRACTION * rate.max(axis=(1, 2))
        self.cand_rate = self._truncate(rate)
        # Power columns of every point seen so far, candidates first.
        self.columns = {self._key(p): self.cand_rate[:, i, :] for i, p in enumerate(self.cands)}
        self.covers = {key: column.max(axis=1) > 0 for key, column in self.columns.items()}
        self.start = np.asarray(problem.start, float)
        self.end = problem.home
        # Travel time is straight distance over speed unless rounds, obstacles or the kinematic model refine it.
        motion = problem.motion
        self.plain_motion = (motion.pace is None and not motion.overhead_s and not motion.edges
                             and motion.floor is None and motion.kinematics is None)
        self.lp_cache: dict[tuple, tuple[float, np.ndarray, np.ndarray]] = {}
        self.pool = DwellLp(len(self.req))
        self.pool_cols: dict[tuple, np.ndarray] = {}
        self.tour_cache: dict[tuple, tuple[list[int], float]] = {}
        self.evaluations = 0
        self.rng = np.random.default_rng(problem.seed)

    @staticmethod
    def _key(p: np.ndarray) -> tuple:
        # Exact coordinates: a point a micrometre away may see a harvester on the other side of
        # a beam edge.
        return (float(p[0]), float(p[1]))

    def _truncate(self, rate: np.ndarray) -> np.ndarray:
        return np.where(rate >= self.floor[:, None, None], rate, 0.0)

    def _ensure(self, points: np.ndarray, keys: list[tuple]) -> None:
        """Compute and keep the normalised, truncated power columns of the points not seen yet."""
        new = [i for i, key in enumerate(keys) if key not in self.columns]
        if new:
            table = self.energy.power_table(self.problem.harvesters, points[new]) / self.req[:, None, None]
            table = self._truncate(table)
            for j, i in enumerate(new):
                self.columns[keys[i]] = table[:, j, :]
                self.covers[keys[i]] = table[:, j, :].max(axis=1) > 0

    def rate_of(self, points: np.ndarray, keys: list[tuple] | None = None) -> np.ndarray:
        """Normalised, truncated power table (K, S, N) for arbitrary anchor points."""
        keys = keys or [self._key(p) for p in points]
        self._ensure(points, keys)
        return np.stack([self.columns[key] for key in keys], axis=1)

    def _pool_columns(self, keys: tuple) -> np.ndarray:
        """The LP pool's columns for these anchors (their power columns known), added if new."""
        n = self.problem.energy.codebook.size
        if self.pool.columns > max(POOL_MIN, POOL_FACTOR * len(keys) * n):
            # The warm start pays for itself only while the pool stays small next to one LP.
            self.pool = DwellLp(len(self.req))
            self.pool_cols = {}
        new = [key for key in keys if key not in self.pool_cols]
        if new:
            block = np.stack([self.columns[key] for key in new], axis=1)
            first = self.pool.add(block.reshape(block.shape[0], -1))[0]
            for j, key in enumerate(new):
                self.pool_cols[key] = np.arange(first + j * n, first + (j + 1) * n)
        return np.concatenate([self.pool_cols[key] for key in keys])

    def set_key(self, points: np.ndarray) -> tuple:
        """A key for a set of anchors, whatever their order."""
        return tuple(sorted(self._key(p) for p in points))

    def tour_time(self, points: np.ndarray) -> float:
        """Time of the route start -> points (in order) -> end (the start, unless the problem has an end)."""
        path = np.vstack([self.start, points, self.end])
        if not self.plain_motion:
            return float(leg_times(self.problem.motion, path[:-1], path[1:]).sum())
        length = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
        return float(length / self.problem.motion.velocity_mps * self.problem.motion.scale)

    def times(self, points: np.ndarray) -> np.ndarray:
        """The tour matrix of start + points (tour_matrix)."""
        return tour_matrix(self.problem, points)

    def lp(self, points: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """LP value, dwell (in the given order) and duals for a set of anchors, cached by set."""
        keys = [self._key(p) for p in points]
        order = sorted(range(len(points)), key=keys.__getitem__)
        key = tuple(keys[i] for i in order)
        hit = self.lp_cache.get(key)
        if hit is None:
            self.evaluations += 1
            self._ensure(points[order], list(key))
            k, s, n = len(self.req), len(points), self.problem.energy.codebook.size
            # Every harvester must get power from some anchor, or the LP has no solution.
            if not s or not np.logical_or.reduce([self.covers[c] for c in key]).all():
                hit = (float("inf"), np.zeros((s, n)), np.zeros(k))
            else:
                columns = self._pool_columns(key)  # may replace the pool: before the solve
                value, dwell, duals = self.pool.solve(columns)
                hit = (value, dwell.reshape(s, n), duals)
            self.lp_cache[key] = hit
        total, dwell_sorted, duals = hit
        dwell = np.empty_like(dwell_sorted)
        dwell[order] = dwell_sorted
        return total, dwell, duals

    def check_time(self) -> None:
        """OutOfTime past the deadline (once a plan is evaluated): a longer limit runs the same
        search further."""
        if self.deadline is not None and self.best is not None and self.clock() >= self.deadline:
            raise OutOfTime

    def state(self, points: np.ndarray, *, reorder: bool = False, tour: float | None = None,
              timed: bool = True) -> _State:
        """Evaluate anchors in the given order (or in the best order, with `reorder`); `tour`,
        if given, is the time of that order; past the deadline, OutOfTime unless not `timed`."""
        if timed:
            self.check_time()
        points = np.asarray(points, float).reshape(-1, 2)
        if reorder and len(points) > 1:
            # The best tour depends on the set alone: solved once per set, in sorted order.
            points = points[np.lexsort(points.T[::-1])]
            key = tuple(self._key(p) for p in points)
            if key not in self.tour_cache:
                self.tour_cache[key] = solve_tour(self.times(points), list(range(1, len(points) + 1)))
            order, tour = self.tour_cache[key]
            points = points[np.array(order) - 1]
        elif tour is None:
            tour = self.tour_time(points)
        total, dwell, duals = self.lp(points) if len(points) else (float("inf"), np.zeros((0, 0)), np.zeros(0))
        s = _State(points, tour + total, tour, dwell, duals)
        if self.best is None or s.cost < self.best.cost:
            self.best = s
        return s

    # Moves -------------------------------------------------------------------------------

    def reduced_costs(self, s: _State) -> np.ndarray:
        """Best reduced cost over beams of every candidate: negative means it would help the LP."""
        return 1.0 - np.einsum("kmn,k->mn", self.cand_rate, s.duals).max(axis=1)

    @staticmethod
    def lp_floor(s: _State, rc: float = 0.0) -> float:
        """A lower bound on the LP after dropping any anchors of `s` and adding one candidate of
        reduced cost `rc`: the old duals, scaled down until that candidate's row fits, stay
        dual feasible (weak duality)."""
        return float(s.duals.sum()) / max(1.0, 1.0 - rc)

    def gradients(self, s: _State) -> np.ndarray:
        """d(tour time + LP value)/d(anchor position) for every anchor, beams held fixed: (S, 2)."""
        motion = self.problem.motion
        nodes = np.vstack([self.start, s.points, self.end])
        grads = np.zeros_like(s.points)
        # Each anchor pulls along the unit vectors from its neighbours on the tour (from the last
        # corner of the path around obstacles, where there is one).
        for q in (nodes[:-2], nodes[2:]):
            if motion.floor is not None:
                q = motion.floor.last_turns(q, s.points)
            diff = s.points - q
            d = np.linalg.norm(diff, axis=1, keepdims=True)
            grads += np.where(d > 1e-9, diff / np.maximum(d, 1e-9), 0.0) / motion.velocity_mps * motion.scale
        grad_rate = self.energy.power_gradient(self.problem.harvesters, s.points) / self.req[:, None, None, None]
        # Envelope theorem: d(LP)/d(rate[k, j]) = -duals[k] * dwell[j].
        grads -= np.einsum("k,mn,kmnc->mc", s.duals, s.dwell, grad_rate)
        return grads

    def relocate(self, s: _State) -> _State:
        """Move every anchor at once by L-BFGS-B on tour time + LP value, the LP's duals giving
        the gradient; anchors are projected back to their clearances before each evaluation."""
        lo = self.problem.wall_clearance_m
        hi = np.asarray(self.problem.area_m, float) - lo
        best = [s]

        def cost(x: np.ndarray) -> tuple[float, np.ndarray]:
            pts = self._projected(x.reshape(-1, 2))
            cand = None if pts is None else self.state(pts)
            if cand is None or not np.isfinite(cand.cost):
                return s.cost * 10.0, np.zeros_like(x)
            if cand.cost < best[0].cost:
                best[0] = cand
            return cand.cost, self.gradients(cand).ravel()

        bounds = [(lo, hi[0]), (lo, hi[1])] * len(s.points)
        minimize(cost, s.points.ravel(), jac=True, method="L-BFGS-B", bounds=bounds,
                 options={"maxfun": RELOCATE_EVALUATIONS, "ftol": GAIN * 0.1})
        if best[0].cost < s.cost * (1 - GAIN):
            return best[0]
        s2 = s
        # Then one anchor at a time, where the joint gradient is blunted by beam edges.
        grads = self.gradients(s2)
        for i in range(len(s2.points)):
            g = grads[i]
            norm = np.linalg.norm(g)
            if norm < 1e-9:
                continue
            for step in RELOCATE_STEPS_M:
                pts = s2.points.copy()
                q = repair_anchor(self.problem, pts[i] - step * g / norm)
                if q is None:
                    continue
                pts[i] = q
                cand = self.state(pts)
                if cand.cost < s2.cost * (1 - GAIN):
                    s2 = cand
                    grads = self.gradients(s2)
                    break
        return s2 if s2.cost < s.cost * (1 - GAIN) else s

    def compass(self, s: _State) -> _State:
        """Pattern search: each anchor stepped in 8 directions, steps halving, while one gains; beam
        edges make the cost a staircase that gradients do not see."""
        for step in COMPASS_STEPS_M:
            for i in range(len(s.points)):
                for offset in step * _DIRECTIONS:
                    pts = s.points.copy()
                    q = pts[i] + offset
                    if not self.problem.anchor_is_allowed(q)[0]:
                        continue
                    pts[i] = q
                    cand = self.state(pts)
                    if cand.cost < s.cost * (1 - GAIN):
                        s = cand
        return s

    def _projected(self, points: np.ndarray) -> np.ndarray | None:
        ok = self.problem.anchor_is_allowed(points)
        if ok.all():
            return points
        moved = [p if good else repair_anchor(self.problem, p) for p, good in zip(points, ok, strict=True)]
        return None if any(q is None for q in moved) else np.array(moved)

    def shortcuts(self, s: _State) -> np.ndarray:
        """The tour's change when each anchor is dropped (its two legs replaced by one): (S,)."""
        times = self.times(s.points)
        path = np.r_[0, np.arange(1, len(s.points) + 1), 0]
        before, here, after = path[:-2], path[1:-1], path[2:]
        return times[before, after] - times[before, here] - times[here, after]

    def drop_order(self, s: _State, shortcut: np.ndarray | None = None) -> np.ndarray:
        """Anchor indices, most promising to drop first (travel saved against dwell they carry);
        `shortcut`: the state's shortcuts, where known."""
        if len(s.points) <= 1:
            return np.zeros(0, dtype=int)
        shortcut = self.shortcuts(s) if shortcut is None else shortcut
        return np.argsort(-shortcut - s.dwell.sum(axis=1))[::-1]

    def drops(self, s: _State, limit: int) -> list[tuple[np.ndarray, float, float]]:
        """Anchors removed, most promising first: (points, LP bound, tour time) each."""
        if len(s.points) <= 1:
            return []
        floor, shortcut = self.lp_floor(s), self.shortcuts(s)
        return [(np.delete(s.points, i, axis=0), floor, s.tour_s + shortcut[i])
                for i in self.drop_order(s, shortcut)[:limit]]

    def sweep_drops(self, s: _State, tries: int | None = None) -> _State:
        """One pass over the anchors (the `tries` most promising), most promising first, dropping each
        whose removal gains."""
        for key in [self._key(s.points[i]) for i in self.drop_order(s)[:tries]]:
            if len(s.points) <= 1:
                break
            i = next(j for j, p in enumerate(s.points) if self._key(p) == key)
            cand = self.state(np.delete(s.points, i, axis=0))
            if cand.cost < s.cost * (1 - GAIN):
                s = cand
        return s

    def additions(self, s: _State, limit: int) -> list[tuple[np.ndarray, float, float]]:
        """Candidates inserted where they cost least, ranked by insertion time + LP promise."""
        rc = self.reduced_costs(s)
        useful = np.nonzero(rc < -1e-9)[0]
        if not len(useful):
            return []
        scale = s.dwell.sum() / max(1, np.count_nonzero(s.dwell > 0))
        path = np.vstack([self.start, s.points, self.end])
        legs = leg_times(self.problem.motion, path[:-1], path[1:])
        # detour[i * C + c]: the detour through candidate c on leg i.
        lower, detour = self._detours(path[:-1], path[1:], legs)
        flat = np.arange(len(legs))[None, :] * len(self.cands) + useful[:, None]  # (U, legs)
        promise = rc[useful] * scale
        pos, added_s = np.zeros(len(useful), dtype=int), np.zeros(len(useful))
        bound = lower[flat]

        def exact(u: np.ndarray) -> np.ndarray:
            # Each candidate's best leg by its bound first; then only the legs whose bound is below
            # the detour found can hold a shorter one.
            first = np.argmin(bound[u], axis=1)
            found = detour(flat[u, first])
            rows, cols = np.nonzero(bound[u] <= found[:, None])
            added = np.full((len(u), flat.shape[1]), np.inf)
            added[np.arange(len(u)), first] = found
            added[rows, cols] = detour(flat[u[rows], cols])
            pos[u] = np.argmin(added, axis=1)
            added_s[u] = added.min(axis=1)
            return added_s[u] + promise[u]

        best = _smallest(bound.min(axis=1) + promise, exact, limit)
        return [(np.insert(s.points, pos[j], self.cands[useful[j]], axis=0), self.lp_floor(s, float(rc[useful[j]])),
                 float(s.tour_s + added_s[j])) for j in best]

    def splits(self, s: _State, limit: int) -> list[tuple[np.ndarray, float, float]]:
        """A point just beside a stop inserted after it: the same place with other beam edges."""
        pts = (s.points[:, None, :] + SPLIT_OFFSETS[None]).reshape(-1, 2)
        owner = np.repeat(np.arange(len(s.points)), len(SPLIT_OFFSETS))
        ok = self.problem.anchor_is_allowed(pts)
        pts, owner = pts[ok], owner[ok]
        if not len(pts):
            return []
        rate = self.rate_of(pts)
        rc = 1.0 - np.einsum("kmn,k->mn", rate, s.duals).max(axis=1)
        scale = s.dwell.sum() / max(1, np.count_nonzero(s.dwell > 0))
        # The detour there and back, straight: dearer estimates (around obstacles, with the
        # kinematic model's legs) ranked no better in the quality set and cost more LPs.
        travel = 2.0 * np.linalg.norm(pts - s.points[owner], axis=1) / self.problem.motion.velocity_mps
        score = travel + rc * scale
        best = np.array([j for j in np.argsort(score, kind="stable")[:limit] if rc[j] < -1e-9], dtype=int)
        if not len(best):
            return []
        motion, path = self.problem.motion, np.vstack([self.start, s.points, self.end])
        o = owner[best]
        legs = leg_times(motion, np.vstack([path[o + 1], pts[best], path[o + 1]]),
                         np.vstack([pts[best], path[o + 2], path[o + 2]])).reshape(3, -1)
        tours = s.tour_s + legs[0] + legs[1] - legs[2]
        return [(np.insert(s.points, owner[j] + 1, pts[j], axis=0), self.lp_floor(s, rc[j]), tour)
                for j, tour in zip(best, tours, strict=True)]

    def swaps(self, s: _State, limit: int) -> list[tuple[np.ndarray, float, float]]:
        """An anchor replaced in place by a candidate, ranked by travel change + LP promise."""
        motion, cands = self.problem.motion, self.cands
        rc = self.reduced_costs(s)
        nodes = np.vstack([self.start, s.points, self.end])
        legs = leg_times(motion, nodes[:-1], nodes[1:])
        here = legs[:-1] + legs[1:]
        # travel[i * C + c]: the travel anchor i's replacement by candidate c adds.
        lower, travel = self._detours(nodes[:-2], nodes[2:], here)
        rate = self.rate_of(s.points)
        # Two estimates of the LP's change, (S, C): the reduced cost times the dwell moved, and the
        # time the candidate needs to deliver what anchor i delivered (its best beam).
        replace = np.empty((len(s.points), len(cands)))
        for i in range(len(s.points)):
            delivered = rate[:, i, :] @ s.dwell[i]
            served = delivered > 0.05 * delivered.max(initial=0.0)
            need = delivered[served][:, None, None] / np.maximum(self.cand_rate[served], 1e-12)
            replace[i] = need.max(axis=0, initial=0.0).min(axis=1) - s.dwell[i].sum()
        moves, seen = [], set()
        for extra in ((rc[None, :] * s.dwell.sum(axis=1)[:, None]).ravel(), replace.ravel()):
            def estimate(f: np.ndarray, extra: np.ndarray = extra) -> np.ndarray:
                return travel(f) + extra[f]

            for flat in _smallest(lower + extra, estimate, limit):
                i, c = divmod(int(flat), len(cands))
                if (i, c) not in seen:
                    seen.add((i, c))
                    pts = s.points.copy()
                    pts[i] = cands[c]
                    moves.append((pts, self.lp_floor(s, rc[c]), s.tour_s + float(travel(np.array([flat]))[0])))
        return moves

    def _detours(self, before: np.ndarray, after: np.ndarray, base: np.ndarray
                 ) -> tuple[np.ndarray, Callable[[np.ndarray], np.ndarray]]:
        """Times before[i] -> candidate c -> after[i] less base[i], flattened (i * C + c): a lower
        bound on each (straight lengths), and a function giving the exact ones asked for, computed
        only when asked where paths round obstacles make them dear."""
        motion, n = self.problem.motion, len(before)
        bound = motion_bounds(motion, np.vstack([before, after]), self.cands)
        if bound is None or motion.floor is None:
            if bound is None:
                bound = np.vstack([motion_times(motion, before, self.cands), motion_times(motion, self.cands, after).T])
            known = (bound[:n] + bound[n:] - base[:, None]).ravel()
            return known, known.__getitem__
        lower = (bound[:n] + bound[n:] - base[:, None]).ravel()
        exact = np.full(lower.size, np.nan)

        def detour(flat: np.ndarray) -> np.ndarray:
            todo = flat[np.isnan(exact[flat])]
            i, c = np.divmod(todo, len(self.cands))
            # Both legs in one call: the floor's cost is per call as much as per pair.
            both = leg_times(motion, np.vstack([before[i], self.cands[c]]), np.vstack([self.cands[c], after[i]]))
            exact[todo] = both[:len(todo)] + both[len(todo):] - base[i]
            return exact[flat]

        return lower, detour

    def descend(self, s: _State, limit: int, relocate: bool = False) -> _State:
        """Local search: drop, add or swap while one improves; then (if asked) relocate, and again."""
        while True:
            moved = self._first_improvement(s, limit)
            if moved is None:
                # The tour is re-solved only once the moves run out: moves keep a good order
                # (drop, cheapest insertion, in place), and most would not change it.
                better = self.state(s.points, reorder=True)
                moved = better if better.cost < s.cost * (1 - GAIN) else None
            if moved is None:
                moved = self.relocate(s) if relocate and self.relocating else s
                if moved is s:
                    return s
                # A relocation that gains little would be followed by one that gains nothing,
                # at the price of a few dozen LPs.
                relocate = moved.cost < s.cost * (1 - RELOCATE_AGAIN)
            s = moved

    def _first_improvement(self, s: _State, limit: int) -> _State | None:
        # Moves are evaluated in the order they keep (drop, cheapest insertion, in place).
        threshold = s.cost * (1 - GAIN)
        for kind in (self.drops, self.additions, self.splits, self.swaps):
            for pts, floor, tour in kind(s, limit):
                # A move whose tour plus LP lower bound cannot gain is not worth its LP.
                if tour + floor >= threshold:
                    continue
                cand = self.state(pts, tour=tour)
                if cand.cost < threshold:
                    return cand
        return None

    def kick(self, s: _State) -> np.ndarray:
        """A random perturbation of a good plan: a shake, or drop one anchor and add one or two
        candidates of good reduced cost."""
        if self.rng.random() < SHAKE_P:
            return self.shake(s)
        pts = s.points.copy()
        if len(pts) > 1 and self.rng.random() < 0.7:
            pts = np.delete(pts, self.rng.integers(len(pts)), axis=0)
        rc = self.reduced_costs(s)
        pool = np.argsort(rc)[: max(10, len(self.cands) // 20)]
        for c in self.rng.choice(pool, size=1 + int(self.rng.random() < 0.4), replace=False):
            pts = np.vstack([pts, self.cands[c]])
        return pts

    def shake(self, s: _State) -> np.ndarray:
        """Move one or two anchors to random candidates nearby, and maybe add one near them."""
        pts = s.points.copy()
        moved = self.rng.choice(len(pts), size=min(len(pts), 1 + int(self.rng.random() < 0.5)), replace=False)
        for i in moved:
            d = np.linalg.norm(self.cands - pts[i], axis=1)
            near = np.argsort(d)[1:SHAKE_NEAR + 1]
            pts[i] = self.cands[self.rng.choice(near)]
        if self.rng.random() < SHAKE_ADD:
            d = np.linalg.norm(self.cands - pts[moved[0]], axis=1)
            near = np.argsort(d)[1:3 * SHAKE_NEAR + 1]
            pts = np.vstack([pts, self.cands[self.rng.choice(near)]])
        return pts


def _smallest(lower: np.ndarray, exact: Callable[[np.ndarray], np.ndarray], k: int) -> np.ndarray:
    """Indices of the k smallest `exact` values (ties by index), in order, computing `exact` (of an
    index array) only where `lower`, a lower bound on it, could still make the cut."""
    head = np.arange(len(lower))
    if len(lower) > 4 * k:
        # Every index whose bound is among the 4k smallest (ties included), and then those whose
        # bound is below the k-th value found: no other can be among the k.
        cut = np.partition(lower, 4 * k - 1)[4 * k - 1]
        head = np.nonzero(lower <= cut)[0]
    values = np.full(len(lower), np.inf)
    values[head] = exact(head)
    if len(head) < len(lower):
        kth = np.partition(values[head], k - 1)[k - 1] if len(head) >= k else np.inf
        more = np.nonzero((lower > cut) & (lower <= kth))[0]
        if len(more):
            values[more] = exact(more)
            head = np.union1d(head, more)
    return head[np.lexsort((head, values[head]))][:k]


def sweep_drops(problem: Problem, anchors: np.ndarray, tries: int | None = None) -> np.ndarray:
    """Anchors (in tour order) made elsewhere, each of the `tries` most promising dropped in turn where
    the rest then charge its harvesters for less than its travel and dwell; within the budget's time limit."""
    limit = problem.budget.time_limit_s
    anchors = np.asarray(anchors, float).reshape(-1, 2)
    search = _Search(problem, Candidates(anchors, ("given",) * len(anchors), ()), relocate=False,
                     deadline=None if limit is None else time.monotonic() + limit)
    try:
        search.sweep_drops(search.state(anchors), tries)
    except OutOfTime:
        pass
    assert search.best is not None
    return search.best.points


def tour_matrix(problem: Problem, points: np.ndarray) -> np.ndarray:
    """Travel times between the start (node 0) and `points` (nodes 1..), where the leg into node 0
    is the leg to the problem's end: a closed tour through it costs the route start -> ... -> end."""
    nodes = np.vstack([problem.start, np.asarray(points, float).reshape(-1, 2)])
    times = motion_times(problem.motion, nodes, nodes)
    if problem.end is not None:
        times[:, 0] = motion_times(problem.motion, nodes, problem.home[None, :])[:, 0]
    return times


def plan_joint(problem: Problem, candidates: Candidates | None = None, *, relocate: bool = True,
               clock: Callable[[], float] = time.monotonic) -> Plan:
    """The joint plan: anchors, order, beams and dwell minimising motion + charging time.

    Without `relocate`, anchors stay on the candidate list (a pure selection search). With the
    budget's `time_limit_s`, the search runs the same course as without it and goes on kicking
    until the limit, then returns the best plan it has evaluated: more time never gives a worse one.
    `clock` measures the limit (tests inject one that counts evaluations). The budget's `workers`
    descend from the starts side by side (forked processes), with the same plan as one.
    """
    if candidates is None and len(problem.harvesters) > DECOMPOSE_ABOVE:
        from planner.decompose import plan_decomposed  # it plans each region with this function

        return plan_decomposed(problem)
    t0 = time.perf_counter()
    candidates = candidates or candidate_anchors(problem)
    limit = problem.budget.time_limit_s
    deadline = None if limit is None else clock() + limit
    search = _Search(problem, candidates, relocate, deadline, clock)
    # An injected clock stays in this process.
    workers = problem.budget.workers if clock is time.monotonic else 1
    descents = _Descents(problem, candidates, relocate, deadline, clock, workers)
    try:
        best = _search(problem, candidates, search, descents)
        if limit is not None:
            _keep_kicking(search, best)
    except OutOfTime:
        pass
    assert search.best is not None  # the first start is always evaluated
    return finish(problem, "joint", search.best.points, candidates=candidates.points, t0=t0,
                  extra={"evaluations": search.evaluations + descents.evaluations})


@dataclass
class _Descents:
    """Descents from given points, each in a search of its own (so the same in any process), in
    `workers` processes side by side."""

    problem: Problem
    candidates: Candidates
    relocate: bool
    deadline: float | None
    clock: Callable[[], float]
    workers: int
    evaluations: int = 0

    def __call__(self, starts: list[np.ndarray]) -> list[np.ndarray]:
        """Each start's local optimum (or, past the deadline, the best its descent reached)."""
        jobs = [(self.problem, self.candidates, self.relocate, self.deadline, self.clock, p) for p in starts]
        done = map_parts(_descend_alone, jobs, self.workers, fork=True)
        self.evaluations += sum(n for _, n in done)
        return [points for points, _ in done]


def _descend_alone(job: tuple[Problem, Candidates, bool, float | None, Callable[[], float], np.ndarray]
                   ) -> tuple[np.ndarray, int]:
    """One descent in a search of its own: its optimum's points and the LPs it solved."""
    problem, candidates, relocate, deadline, clock, points = job
    search = _Search(problem, candidates, relocate, deadline, clock)
    try:
        optimum = search.descend(search.state(points, reorder=True), problem.budget.moves_per_pass)
    except OutOfTime:
        assert search.best is not None
        optimum = search.best
    return optimum.points, search.evaluations


def _search(problem: Problem, candidates: Candidates, search: _Search, descents: _Descents) -> _State:
    """The search a seed fixes: descents from several starts, then the best optima polished."""
    budget = problem.budget
    inits = {init for init in candidates.initial if init}
    if len(problem.harvesters) <= DENSE_START_MAX:
        # Also start from the candidate nearest each harvester and prune: another basin.
        d = np.linalg.norm(problem.harvesters[:, None, :] - candidates.points[None, :, :], axis=-1)
        inits.add(tuple(sorted({int(i) for i in np.argmin(d, axis=1)})))
    starts = sorted((search.state(candidates.points[list(init)], reorder=True) for init in sorted(inits)),
                    key=lambda s: s.cost)[:STARTS]
    # Also descend from a few stops, whatever their start costs: the basin their costs hide.
    points = [s.points for s in starts] + [candidates.points[list(init)]
                                           for init in sorted(few_stop_starts(problem, candidates.points) - inits)]
    optima: dict[tuple, _State] = {}
    for pts in descents(points):
        s = search.state(pts, timed=False)
        optima.setdefault(search.set_key(s.points), s)
    search.check_time()
    # Relocation polishes a few of the best local optima, not only the best:
    # relocation gains more on some plans than on others, and so reorders them. Kicks, the
    # dearest part, and deep drops start from the best alone.
    elite = sorted(optima.values(), key=lambda s: s.cost)[:ELITE]
    finals = []
    for rank, best in enumerate(elite):
        for _ in range(budget.kicks if rank == 0 else 0):
            s = search.descend(search.state(search.kick(best), reorder=True), budget.moves_per_pass)
            if s.cost < best.cost - 1e-9:
                best = s
        # Deep drops: an anchor removed and the rest searched again, which escapes optima where
        # one stop fewer only pays once the others have moved.
        drops = [pts for pts, _, _ in search.drops(best, budget.moves_per_pass if rank < DEEP_ELITE else 0)]
        for pts in descents(drops):
            s = search.state(pts, timed=False)
            if s.cost < best.cost - 1e-9:
                best = s
        search.check_time()
        # Relocation is dear (an LP per step): it polishes the elite, not every selection.
        finals.append(search.descend(best, budget.moves_per_pass, relocate=True))
    # Last, the staircase the beams' edges make, which relocation's gradients do not see.
    return search.compass(min(finals, key=lambda s: s.cost))


def few_stop_starts(problem: Problem, points: np.ndarray) -> set[tuple[int, ...]]:
    """Starts of a few stops: the harvesters in k-means groups (FEW_STOPS), the candidate nearest
    each group's centre; where wide beams from a few stops serve a floor, as on a ring."""
    starts = set()
    for groups in FEW_STOPS:
        if groups < len(problem.harvesters):
            centres = kmeans(problem.harvesters, groups, problem.seed).cluster_centers_
            d = np.linalg.norm(centres[:, None, :] - points[None, :, :], axis=-1)
            starts.add(tuple(sorted({int(i) for i in np.argmin(d, axis=1)})))
    return starts


def _keep_kicking(search: _Search, best: _State) -> None:
    """Anytime: kick the best plan and descend, relocating each new best, until OutOfTime."""
    moves = search.problem.budget.moves_per_pass
    while True:
        s = search.descend(search.state(search.kick(best), reorder=True), moves)
        if s.cost < best.cost * (1 - GAIN):
            best = search.compass(search.descend(s, moves, relocate=True))


def finish(problem: Problem, scheme: str, anchors: np.ndarray, *, candidates: np.ndarray | None = None,
           t0: float | None = None, extra: dict | None = None, reorder: bool = True) -> Plan:
    """Best order (or, without `reorder`, the given one) and exact (untruncated) dwell for a chosen
    anchor set, as a Plan."""
    anchors = np.asarray(anchors, float).reshape(-1, 2)
    if reorder:
        order, _ = solve_tour(tour_matrix(problem, anchors), list(range(1, len(anchors) + 1)))
        anchors = anchors[np.array(order, dtype=int) - 1] if order else anchors
    table = problem.planning_energy.power_table(problem.harvesters, anchors)
    alloc = allocate(table, problem.requirement_j)
    # The LP meets requirements to its tolerance; stretch dwell so no harvester is a hair short.
    delivered = np.einsum("kmn,mn->k", table, alloc.dwell_s) / problem.requirement_j
    dwell = alloc.dwell_s * max(1.0, 1.0 / delivered.min())
    solve_s = 0.0 if t0 is None else time.perf_counter() - t0
    return make_plan(problem, scheme, anchors, dwell, candidates=candidates, solve_s=solve_s,
                     extra=extra)
