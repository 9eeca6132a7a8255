"""Several WET robots charging one floor together: which anchors, which robot serves each, every
tour's order and the dwell that minimise the makespan while every harvester receives its requirement
from all robots' dwells summed.

Schemes: `joint` (the fleet's joint local search below), `split` (the floor cut into one balanced
k-means region of harvesters per robot, each robot planning its region alone with a single-robot
scheme, `joint` by default) and `single` (the first robot does everything, the others stay home).

The joint search starts from the split plan and from the single robot's tour cut into consecutive
pieces; its moves hand an anchor to another robot, drop one or add one from the candidate pool, each
move's routes by cheapest insertion and its dwell by the makespan LP (planner.allocation), every
tour re-ordered exactly (Held-Karp, OR-Tools beyond) after each pass. It only accepts a lower
makespan, so it is never worse than the split plan it starts from. Energy is counted per robot and
summed: two robots charging one harvester at once are planned as two charges (the physics adds their
RF powers before the harvester's curve).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from planner.allocation import allocate_makespan
from planner.anchors import candidate_anchors, kmeans
from planner.errors import BadInputError
from planner.fleet_plan import FleetPlan
from planner.models import harvested_energy_j, motion_times
from planner.plan import make_plan
from planner.problem import Problem
from planner.route import cheapest_insertion, solve_tour, tour_cost

FLEET_SCHEMES = ("joint", "split", "single")
MAX_MOVES = 400  # moves the joint search accepts at most
GAIN = 1e-4  # a move must cut the makespan by this fraction
ADDS_PER_PASS = 24  # candidate anchors tried for addition per pass, the most promising by the LP's duals


def fleet_problem(problem: Problem, start: np.ndarray) -> Problem:
    """The problem as one robot starting (and ending) at `start` sees it."""
    return replace(problem, start=np.asarray(start, float), end=None)


def balanced_regions(points: np.ndarray, groups: int, seed: int, rounds: int = 8) -> list[np.ndarray]:
    """`groups` regions of points whose sizes differ by at most one: k-means centres, then each point
    assigned to a centre with a capacity (a linear assignment), the centres moved to their regions."""
    k = len(points)
    if groups >= k:
        return [np.array([i]) for i in range(k)] + [np.zeros(0, int) for _ in range(groups - k)]
    centres = kmeans(points, groups, seed).cluster_centers_
    sizes = [k // groups + (1 if g < k % groups else 0) for g in range(groups)]
    slots = np.repeat(np.arange(groups), sizes)
    label = np.zeros(k, int)
    for _ in range(rounds):
        cost = np.linalg.norm(points[:, None, :] - centres[slots][None, :, :], axis=-1)
        rows, cols = linear_sum_assignment(cost)
        new = slots[cols[np.argsort(rows)]]
        if np.array_equal(new, label):
            break
        label = new
        centres = np.array([points[label == g].mean(axis=0) for g in range(groups)])
    return [np.nonzero(label == g)[0] for g in range(groups)]


def match_regions(starts: np.ndarray, points: np.ndarray, regions: Sequence[np.ndarray]) -> list[np.ndarray]:
    """The regions reordered so robot r gets the one whose centre is nearest, all robots together."""
    centres = np.array([points[r].mean(axis=0) if len(r) else s for r, s in zip(regions, starts, strict=True)])
    cost = np.linalg.norm(starts[:, None, :] - centres[None, :, :], axis=-1)
    _, cols = linear_sum_assignment(cost)
    return [regions[c] for c in cols]


def plan_fleet(problem: Problem, starts: np.ndarray, scheme: str = "joint", *, region_scheme: str = "joint") -> FleetPlan:
    """The fleet plan of `scheme` (FLEET_SCHEMES) for robots starting at `starts` (R, 2)."""
    starts = np.asarray(starts, float).reshape(-1, 2)
    t0 = time.perf_counter()
    if scheme == "split":
        plan = plan_split(problem, starts, region_scheme)
    elif scheme == "single":
        plan = plan_single(problem, starts, region_scheme)
    elif scheme == "joint":
        plan = plan_fleet_joint(problem, starts)
    else:
        raise BadInputError(f"fleet scheme {scheme!r} is not one of {', '.join(FLEET_SCHEMES)}")
    return replace(plan, solve_s=time.perf_counter() - t0)


def _assemble(problem: Problem, scheme: str, starts: np.ndarray, tours: Sequence[tuple[np.ndarray, np.ndarray]],
              extra: dict | None = None) -> FleetPlan:
    """A FleetPlan from each robot's (anchors in order, dwell), dwell stretched so no harvester is short."""
    energy = problem.planning_energy
    total = sum((harvested_energy_j(energy, problem.harvesters, a, d) for a, d in tours if len(a)),
                np.zeros(len(problem.harvesters)))
    # The LPs meet requirements to their tolerance; stretch dwell so no harvester is a hair short.
    stretch = max(1.0, float(np.max(problem.requirement_j / np.maximum(total, 1e-300))))
    plans = tuple(make_plan(fleet_problem(problem, s), scheme, a, d * stretch) for s, (a, d) in zip(starts, tours, strict=True))
    return FleetPlan(scheme, plans, np.sum([p.energy_j for p in plans], axis=0), problem.motion.velocity_mps,
                     scenario=problem.name, extra=dict(extra or {}))


def plan_split(problem: Problem, starts: np.ndarray, region_scheme: str = "joint") -> FleetPlan:
    """The split baseline: one balanced region of harvesters per robot, each planned alone."""
    from planner.schemes import plan_scheme  # a region may be planned by any scheme, plug-ins included

    regions = match_regions(starts, problem.harvesters,
                            balanced_regions(problem.harvesters, len(starts), problem.seed))
    tours = []
    for start, region in zip(starts, regions, strict=True):
        if not len(region):
            tours.append((np.zeros((0, 2)), np.zeros((0, problem.energy.codebook.size))))
            continue
        sub = replace(fleet_problem(problem, start), harvesters=problem.harvesters[region],
                      requirement_j=problem.requirement_j[region])
        plan = plan_scheme(region_scheme, sub)
        tours.append((plan.anchors, plan.dwell_s))
    return _assemble(problem, "split", starts, tours, {"regions": [[int(i) for i in r] for r in regions]})


def plan_single(problem: Problem, starts: np.ndarray, region_scheme: str = "joint") -> FleetPlan:
    """One robot (the first) does everything; the others stay where they start."""
    from planner.schemes import plan_scheme

    plan = plan_scheme(region_scheme, fleet_problem(problem, starts[0]))
    empty = (np.zeros((0, 2)), np.zeros((0, problem.energy.codebook.size)))
    return _assemble(problem, "single", starts, [(plan.anchors, plan.dwell_s)] + [empty] * (len(starts) - 1))


# --- the joint fleet search -------------------------------------------------------------------


@dataclass
class _Fleet:
    """The search's fixed data: nodes are the robots' starts (0..R-1) then the pool's anchors."""

    problem: Problem
    starts: np.ndarray  # (R, 2)
    pool: np.ndarray  # (M, 2)
    times: np.ndarray  # (R + M, R + M) travel times between nodes
    rate: np.ndarray  # (K, M, N) harvested power over requirement
    evaluations: int = 0

    @property
    def robots(self) -> int:
        return len(self.starts)

    def tour_s(self, robot: int, order: Sequence[int]) -> float:
        """Travel time of robot's closed tour through pool anchors `order`."""
        nodes = [robot, *(self.robots + a for a in order), robot]
        return float(self.times[nodes[:-1], nodes[1:]].sum())

    def insertion(self, robot: int, order: list[int], anchor: int) -> list[int]:
        """`order` with `anchor` inserted where it adds least travel."""
        sub = self._sub(robot, order + [anchor])
        pos, _ = cheapest_insertion(sub, list(range(1, len(order) + 1)), len(order) + 1)
        return order[:pos] + [anchor] + order[pos:]

    def best_order(self, robot: int, order: list[int]) -> list[int]:
        """`order` re-ordered exactly (or by OR-Tools beyond Held-Karp's size), kept if no shorter."""
        if len(order) < 3:
            return order
        sub = self._sub(robot, order)
        found, cost = solve_tour(sub, list(range(1, len(order) + 1)))
        return [order[i - 1] for i in found] if cost < tour_cost(sub, list(range(1, len(order) + 1))) - 1e-9 else order

    def _sub(self, robot: int, order: list[int]) -> np.ndarray:
        nodes = [robot, *(self.robots + a for a in order)]
        return self.times[np.ix_(nodes, nodes)]

    def solve(self, tours: Sequence[list[int]]) -> tuple[float, np.ndarray, list[float]]:
        """Makespan, dwell (per used column, tours' anchors in order, beams) and each tour's travel."""
        self.evaluations += 1
        k, _, n = self.rate.shape
        used = [a for order in tours for a in order]
        owner = np.repeat([r for r, order in enumerate(tours) for _ in order], n)
        travel = [self.tour_s(r, order) for r, order in enumerate(tours)]
        if not used:
            return math.inf, np.zeros(0), travel
        makespan, dwell = allocate_makespan(self.rate[:, used, :].reshape(k, -1), owner, np.array(travel))
        return makespan, dwell, travel


def plan_fleet_joint(problem: Problem, starts: np.ndarray) -> FleetPlan:
    """The fleet's joint plan: local search over anchors and their robots from the split plan."""
    split = plan_split(problem, starts)
    single = plan_single(problem, starts)
    fleet = _fleet(problem, starts, [split, single])
    seeds = [_tours_of(fleet, split), _cut_tour(fleet, _tours_of(fleet, single)[0])]
    best = min((_descend(fleet, tours) for tours in seeds), key=lambda found: found[0])
    makespan, tours = best
    _, dwell, _ = fleet.solve(tours)
    n = problem.energy.codebook.size
    pieces, at = [], 0
    for order in tours:
        pieces.append((fleet.pool[order].reshape(-1, 2), dwell[at:at + len(order) * n].reshape(-1, n)))
        at += len(order) * n
    return _assemble(problem, "joint", starts, pieces,
                     {"evaluations": fleet.evaluations, "split_makespan_s": split.makespan_s})


def _fleet(problem: Problem, starts: np.ndarray, plans: Sequence[FleetPlan]) -> _Fleet:
    """The search's data: a pool of the given plans' anchors and the candidate anchors."""
    given = [t.anchors for p in plans for t in p.tours]
    pool = np.vstack([*given, candidate_anchors(problem).points])
    keys = np.round(pool / 0.01).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    pool = pool[np.sort(first)]
    nodes = np.vstack([starts, pool])
    rate = problem.planning_energy.power_table(problem.harvesters, pool) / problem.requirement_j[:, None, None]
    return _Fleet(problem, starts, pool, motion_times(problem.motion, nodes, nodes), rate)


def _tours_of(fleet: _Fleet, plan: FleetPlan) -> list[list[int]]:
    """A plan's tours as pool indices, in their order."""
    out = []
    for tour in plan.tours:
        gap = np.linalg.norm(fleet.pool[None, :, :] - tour.anchors[:, None, :], axis=-1)
        out.append([int(i) for i in gap.argmin(axis=1)])
    return out


def _cut_tour(fleet: _Fleet, order: list[int]) -> list[list[int]]:
    """One tour cut into consecutive pieces of about equal length, each piece to the robot nearest it."""
    pieces = [list(p) for p in np.array_split(np.array(order, int), fleet.robots)]
    centres = np.array([fleet.pool[p].mean(axis=0) if p else fleet.starts[0] for p in pieces])
    _, cols = linear_sum_assignment(np.linalg.norm(fleet.starts[:, None, :] - centres[None], axis=-1))
    return [fleet.best_order(r, pieces[c]) for r, c in enumerate(cols)]


def _descend(fleet: _Fleet, tours: list[list[int]]) -> tuple[float, list[list[int]]]:
    """First-improvement descent over hand-over, drop and add moves, from the most loaded robot on;
    the tours a move changed re-ordered after it."""
    tours = [fleet.best_order(r, list(t)) for r, t in enumerate(tours)]
    best, dwell, travel = fleet.solve(tours)
    for _ in range(MAX_MOVES):
        for candidate in _moves(fleet, tours, _loads(fleet, tours, dwell, travel)):
            cost, _, _ = fleet.solve(candidate)
            if cost < best * (1 - GAIN):
                tours = [t if t == old else fleet.best_order(r, t)
                         for r, (t, old) in enumerate(zip(candidate, tours, strict=True))]
                best, dwell, travel = fleet.solve(tours)
                break
        else:
            break
    return best, tours


def _loads(fleet: _Fleet, tours: list[list[int]], dwell: np.ndarray, travel: list[float]) -> list[float]:
    """Each robot's travel plus dwell."""
    n = fleet.rate.shape[2]
    sizes = np.cumsum([0] + [len(t) * n for t in tours])
    return [travel[r] + float(dwell[sizes[r]:sizes[r + 1]].sum()) for r in range(len(tours))]


def _moves(fleet: _Fleet, tours: list[list[int]], loads: list[float]) -> Iterator[list[list[int]]]:
    """Neighbours of `tours`, the most loaded robot's first: each of its anchors handed to every
    other robot, each anchor dropped, promising pool anchors added to each robot."""
    order = sorted(range(fleet.robots), key=lambda r: -loads[r])
    for r in order:
        for a in tours[r]:
            for q in order[::-1]:
                if q != r:
                    moved = [list(t) for t in tours]
                    moved[r].remove(a)
                    moved[q] = fleet.insertion(q, moved[q], a)
                    yield moved
    for r in order:
        for a in tours[r]:
            yield [[x for x in t if x != a] if i == r else list(t) for i, t in enumerate(tours)]
    used = {a for t in tours for a in t}
    for a in _promising(fleet, used):
        for q in order[::-1]:
            grown = [list(t) for t in tours]
            grown[q] = fleet.insertion(q, grown[q], a)
            yield grown


def _promising(fleet: _Fleet, used: set[int]) -> list[int]:
    """Unused pool anchors ranked by how much of the harvesters' shortfall weight their best beam
    covers per second (the harvesters now served by one anchor only weigh most)."""
    served = fleet.rate[:, sorted(used), :].max(axis=2) > 0 if used else np.zeros((fleet.rate.shape[0], 0), bool)
    weight = 1.0 / (1.0 + served.sum(axis=1))
    free = np.array(sorted(set(range(len(fleet.pool))) - used), int)
    if not len(free):
        return []
    score = np.einsum("k,kmn->mn", weight, fleet.rate[:, free, :]).max(axis=1)
    return [int(free[i]) for i in np.argsort(-score, kind="stable")[:ADDS_PER_PASS]]
