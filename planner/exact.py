"""The paper's problem P as a mixed-integer linear program, solved exactly for small instances.

Anchor selection v, a closed route W from the start through the chosen anchors, and dwell t per
(anchor, beam), minimising motion time plus total dwell subject to every harvester's energy
(Appendices A and B). Subtours are eliminated by a single-commodity flow instead of the paper's
MTZ rows, whose coefficients multiply variables.

The plain model's relaxation is weak (a fraction of a visit buys a fraction of the dwell for a
fraction of the drive), so two things tighten it without changing its integer solutions:
- each harvester's requirement is split into credits s[h, a] <= v_a earned at anchors, and
- before branching, cuts are added from the relaxation until it stops improving: the route must
  carry every harvester's credit, and every visit, from the start across any cut (min cuts of a
  max flow). This closes most of the gap and is what makes 20-25 candidates tractable.

Solver: scipy's HiGHS, the faster of the two tried. On three instances of 10 harvesters and 20
candidates in a 10 x 10 m room at 0.2 m/s (2 shared cores), branching on this model and its cuts
took HiGHS 8-17 s and SCIP (OR-Tools pywraplp) 17-26 s; on the plain model (no credits, no cuts)
HiGHS took 35-115 s and SCIP ran out of 120 s on two of three.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy import sparse
from scipy.optimize import Bounds, LinearConstraint, milp
from scipy.sparse.csgraph import maximum_flow

from planner.allocation import UnreachableHarvesterError, allocate_normalised
from planner.models import motion_times
from planner.plan import MIN_DWELL_S, Plan, make_plan
from planner.problem import Problem
from planner.route import tour_cost

# Every visited anchor dwells at least this long in total, so that make_plan (which drops stops
# whose dwell is below MIN_DWELL_S on every beam) keeps the route the MILP priced. It matters only
# when measured edges break the triangle inequality: there a dwell-free waypoint could shorten the
# route, but a plan cannot say "drive through here". It costs at most this per stop.
DWELL_FLOOR_S = 1e-4

# HiGHS stops when its gap is below this; brute force agrees to 1e-6 relative.
MIP_REL_GAP = 1e-7

# The cut loop stops after this many rounds, once the bound rose less than CUT_STALL (relative)
# over the last three rounds, or after CUT_TIME_SHARE of the time limit.
CUT_ROUNDS = 60
CUT_STALL = 2e-4
CUT_TIME_SHARE = 0.25
# Max flows run on integers: capacities are fractions of a unit times this.
FLOW_SCALE = 1_000_000


@dataclass
class _Lp:
    """A MILP in matrix form, grown a block of columns or one row at a time."""

    cost: list[float] = field(default_factory=list)
    ub: list[float] = field(default_factory=list)
    integer: list[int] = field(default_factory=list)
    rows: list[int] = field(default_factory=list)
    cols: list[int] = field(default_factory=list)
    vals: list[float] = field(default_factory=list)
    row_lo: list[float] = field(default_factory=list)
    row_hi: list[float] = field(default_factory=list)

    def columns(self, count: int, ub: float, *, integer: bool = False, cost: float = 0.0) -> np.ndarray:
        """Add `count` columns in [0, ub]; returns their indices."""
        first = len(self.cost)
        self.cost += [cost] * count
        self.ub += [ub] * count
        self.integer += [int(integer)] * count
        return np.arange(first, first + count)

    def row(self, entries: list[tuple[int, float]], low: float, high: float) -> None:
        """Add the row low <= sum(val * x[col]) <= high."""
        r = len(self.row_lo)
        for col, val in entries:
            self.rows.append(r)
            self.cols.append(int(col))
            self.vals.append(float(val))
        self.row_lo.append(low)
        self.row_hi.append(high)

    def solve(self, *, relax: bool, time_limit_s: float) -> tuple[np.ndarray | None, float, float, int]:
        """HiGHS: (solution or None, objective, lower bound, status)."""
        matrix = sparse.csr_matrix(
            (self.vals, (self.rows, self.cols)), shape=(len(self.row_lo), len(self.cost))
        )
        res = milp(
            np.array(self.cost),
            constraints=LinearConstraint(matrix, np.array(self.row_lo), np.array(self.row_hi)),
            bounds=Bounds(np.zeros(len(self.ub)), np.array(self.ub)),
            integrality=None if relax else np.array(self.integer),
            options={"time_limit": max(time_limit_s, 1e-3), "mip_rel_gap": MIP_REL_GAP},
        )
        if res.x is None:
            return None, math.inf, -math.inf, int(res.status)
        bound = res.fun if relax else getattr(res, "mip_dual_bound", None)
        return res.x, float(res.fun), -math.inf if bound is None else float(bound), int(res.status)


@dataclass(frozen=True)
class _Model:
    """The MILP of problem P and where its columns are."""

    lp: _Lp
    arcs: list[tuple[int, int]]  # (i, j) of each W column; node 0 is the start, node a + 1 candidate a
    w_cols: np.ndarray  # (len(arcs),)
    v_cols: np.ndarray  # (M,)
    t_cols: np.ndarray  # (M, N)
    s_cols: np.ndarray  # (K, M): credit column, -1 where the anchor cannot reach the harvester


def _repair(rate: np.ndarray, dwell: np.ndarray) -> np.ndarray:
    """Dwell with solver noise zeroed, scaled up so every requirement is met in full."""
    dwell = np.where(dwell > MIN_DWELL_S, dwell, 0.0)
    got = np.einsum("kmn,mn->k", rate, dwell)
    return dwell * max(1.0, float(np.max(1.0 / np.maximum(got, 1e-300))))


def _heuristic(times: np.ndarray, rate: np.ndarray) -> tuple[list[int], np.ndarray, float, float]:
    """A feasible solution (order, dwell, objective) from the dwell LP over all candidates, its
    anchors visited in nearest-neighbour order; and that LP's optimum, a lower bound on P."""
    k, m, n = rate.shape
    alloc = allocate_normalised(rate.reshape(k, m * n), (m, n))
    dwell = _repair(rate, alloc.dwell_s)
    left = {int(a) + 1 for a in np.nonzero(dwell.sum(axis=1) > 0)[0]}
    order, here = [], 0
    while left:
        here = min(left, key=lambda j: (times[here, j], j))
        order.append(here)
        left.remove(here)
        dwell[here - 1, int(np.argmax(dwell[here - 1]))] += max(0.0, DWELL_FLOOR_S - dwell[here - 1].sum())
    bound = alloc.total_s if math.isfinite(alloc.total_s) else -math.inf
    return [o - 1 for o in order], dwell, tour_cost(times, order) + float(dwell.sum()), bound


def _build(times: np.ndarray, rate: np.ndarray, upper_s: float) -> _Model:
    """The MILP, rows scaled to requirements of 1; `upper_s` is an upper bound on its optimum."""
    k, m, n = rate.shape
    nodes = m + 1
    lp = _Lp()
    arcs = [(i, j) for i in range(nodes) for j in range(nodes) if i != j]
    w_cols = lp.columns(len(arcs), 1.0, integer=True)
    for (i, j), col in zip(arcs, w_cols):
        lp.cost[col] = float(times[i, j])
    arc = {a: int(c) for a, c in zip(arcs, w_cols)}
    v_cols = lp.columns(m, 1.0, integer=True)
    t_cols = lp.columns(m * n, np.inf, cost=1.0).reshape(m, n)

    # Degree: one arc out of and one into every visited node; the start is always visited.
    for node in range(nodes):
        out = [(arc[(node, j)], 1.0) for j in range(nodes) if j != node]
        inn = [(arc[(j, node)], 1.0) for j in range(nodes) if j != node]
        visit = [] if node == 0 else [(v_cols[node - 1], -1.0)]
        rhs = 1.0 if node == 0 else 0.0
        lp.row([*out, *visit], rhs, rhs)
        lp.row([*inn, *visit], rhs, rhs)
    if np.allclose(times, times.T, rtol=0.0, atol=1e-12):
        # A tour and its reverse cost the same: keep the one whose first anchor has the lower index.
        lp.row(
            [
                *((arc[(0, j)], float(j)) for j in range(1, nodes)),
                *((arc[(j, 0)], -float(j)) for j in range(1, nodes)),
            ],
            -np.inf,
            0.0,
        )
    # No 2-cycles between anchors (the flow forbids them too; this tightens the relaxation).
    for i in range(1, nodes):
        for j in range(i + 1, nodes):
            lp.row([(arc[(i, j)], 1.0), (arc[(j, i)], 1.0)], -np.inf, 1.0)

    # Single-commodity flow: the start ships one unit to each visited anchor along chosen arcs.
    into = [(i, j) for (i, j) in arcs if j != 0]
    flow = dict(zip(into, lp.columns(len(into), float(m))))
    for (i, j), col in flow.items():
        cap = float(m if i == 0 else m - 1)
        lp.ub[col] = cap
        lp.row([(col, 1.0), (arc[(i, j)], -cap)], -np.inf, 0.0)
    for node in range(1, nodes):
        inn = [(flow[(i, node)], 1.0) for i in range(nodes) if i != node]
        out = [(flow[(node, j)], -1.0) for j in range(1, nodes) if j != node]
        lp.row([*inn, *out, (v_cols[node - 1], -1.0)], 0.0, 0.0)

    # Dwell only at visited anchors. The big-M is one no optimal solution exceeds: no beam need
    # dwell past the time it alone takes to fill every harvester it reaches, and a tour through an
    # anchor drives at least its cheapest way in and out, so dwells at most upper_s minus that.
    off = ~np.eye(nodes, dtype=bool)
    cheapest_in = np.min(np.where(off, times, np.inf), axis=0)[1:]
    cheapest_out = np.min(np.where(off, times, np.inf), axis=1)[1:]
    anchor_cap = upper_s - cheapest_in - cheapest_out
    for a in range(m):
        useful = []
        for b in range(n):
            col = int(t_cols[a, b])
            reach = rate[:, a, b] > 0
            cap = (
                min(max(float(np.max(1.0 / rate[reach, a, b])), DWELL_FLOOR_S), anchor_cap[a])
                if reach.any()
                else 0.0
            )
            lp.ub[col] = max(cap, 0.0)
            if cap > 0:
                useful.append((col, 1.0))
                lp.row([(col, 1.0), (v_cols[a], -cap)], -np.inf, 0.0)
        if not useful or anchor_cap[a] < DWELL_FLOOR_S:
            lp.ub[v_cols[a]] = 0.0
        else:
            lp.row([*useful, (v_cols[a], -DWELL_FLOOR_S)], 0.0, np.inf)

    # Energy: harvester h's requirement (1 after scaling) is the sum of credits s[h, a], each at
    # most the energy anchor a gives it and at most v_a. Every solution of P splits its energy so.
    s_cols = np.full((k, m), -1, dtype=int)
    for h in range(k):
        for a in range(m):
            beams = [(t_cols[a, b], -rate[h, a, b]) for b in range(n) if rate[h, a, b] > 0]
            if beams:
                s_cols[h, a] = s = int(lp.columns(1, 1.0)[0])
                lp.row([(s, 1.0), *beams], -np.inf, 0.0)
                lp.row([(s, 1.0), (v_cols[a], -1.0)], -np.inf, 0.0)
        lp.row([(s, 1.0) for s in s_cols[h] if s >= 0], 1.0, 1.0)
    return _Model(lp, arcs, w_cols, v_cols, t_cols, s_cols)


def _add_cuts(model: _Model, x: np.ndarray, seen: set) -> int:
    """Add a violated 'arcs into S >= demand inside S' row per demand that has one; returns how many.

    The demands are each harvester's credits and each visit; S is the far side of a minimum cut
    between the start and the demand, found by max flow over the relaxation's arcs.
    """
    nodes = len(model.v_cols) + 1
    arc = dict(zip(model.arcs, model.w_cols))
    cap = np.zeros((nodes + 1, nodes + 1))
    cap[tuple(np.array(model.arcs).T)] = np.clip(x[model.w_cols], 0.0, None)
    demands = list(model.s_cols)
    demands += [np.where(np.arange(nodes - 1) == a, col, -1) for a, col in enumerate(model.v_cols)]
    added = 0
    for cols in demands:
        cap[1:nodes, nodes] = np.where(cols >= 0, np.clip(x[np.maximum(cols, 0)], 0.0, None), 0.0)
        icap = np.round(cap * FLOW_SCALE).astype(np.int32)
        need = icap[1:nodes, nodes].sum()
        if need <= 1e-4 * FLOW_SCALE:
            continue
        res = maximum_flow(sparse.csr_matrix(icap), 0, nodes)
        if res.flow_value >= need - 1e-4 * FLOW_SCALE:
            continue
        residual = icap - res.flow.toarray()
        reached = np.zeros(nodes + 1, dtype=bool)
        reached[0] = True
        stack = [0]
        while stack:
            for j in np.nonzero((residual[stack.pop()] > 0) & ~reached)[0]:
                reached[j] = True
                stack.append(int(j))
        inside = frozenset(int(j) for j in np.nonzero(~reached[:nodes])[0])
        key = (tuple(cols), inside)
        if not inside or key in seen:
            continue
        seen.add(key)
        crossing = [(arc[(i, j)], 1.0) for j in inside for i in range(nodes) if i not in inside]
        model.lp.row([*crossing, *((cols[j - 1], -1.0) for j in inside if cols[j - 1] >= 0)], 0.0, np.inf)
        added += 1
    return added


def _strengthen(model: _Model, deadline: float) -> float:
    """Cut the relaxation until it stalls; returns its final bound, a lower bound on P."""
    seen: set = set()
    history: list[float] = []
    for _ in range(CUT_ROUNDS):
        x, bound, _, status = model.lp.solve(relax=True, time_limit_s=deadline - time.perf_counter())
        if x is None or status != 0:  # a relaxation cut short bounds nothing
            break
        history.append(bound)
        stalled = len(history) > 3 and history[-1] - history[-4] <= CUT_STALL * abs(history[-1])
        if stalled or time.perf_counter() >= deadline or not _add_cuts(model, x, seen):
            break
    return history[-1] if history else -math.inf


def _tour(model: _Model, x: np.ndarray) -> list[int]:
    """Candidate indices in the order the chosen arcs visit them from the start."""
    succ = {i: j for (i, j), col in zip(model.arcs, model.w_cols) if x[col] > 0.5}
    order: list[int] = []
    here = succ.get(0, 0)
    while here != 0 and len(order) < len(model.v_cols):
        order.append(here - 1)
        here = succ[here]
    return order


def solve_exact(problem: Problem, candidates: np.ndarray, *, time_limit_s: float = 120.0) -> Plan:
    """Optimal plan of problem P over the candidate anchors (MILP; for up to about 25 candidates)."""
    began = time.perf_counter()
    deadline = began + time_limit_s
    candidates = np.asarray(candidates, float).reshape(-1, 2)
    requirement = np.broadcast_to(np.asarray(problem.requirement_j, float), (len(problem.harvesters),))
    needy = np.nonzero(requirement > 0)[0]
    energy = problem.planning_energy
    power = energy.power_table(problem.harvesters, candidates)
    if len(needy) == 0:
        # Nothing to deliver: the best mission is to stay at the start.
        return make_plan(
            problem,
            "exact",
            np.zeros((0, 2)),
            np.zeros((0, energy.codebook.size)),
            candidates=candidates,
            solve_s=time.perf_counter() - began,
            extra={"mip_gap": 0.0, "optimal": True, "objective_s": 0.0},
        )
    reached = power[needy].reshape(len(needy), -1).max(axis=1, initial=0.0) > 0
    if not reached.all():
        raise UnreachableHarvesterError([int(i) for i in needy[~reached]])

    rate = power[needy] / requirement[needy, None, None]
    nodes = np.vstack([np.asarray(problem.start, float).reshape(1, 2), candidates])
    times = motion_times(problem.motion, nodes, nodes)
    order, dwell, objective, bound = _heuristic(times, rate)
    model = _build(times, rate, objective)
    bound = max(bound, _strengthen(model, began + CUT_TIME_SHARE * time_limit_s))
    x, mip_objective, mip_bound, status = model.lp.solve(
        relax=False, time_limit_s=deadline - time.perf_counter()
    )
    bound = max(bound, mip_bound)
    proven = False
    if x is not None and mip_objective <= objective:
        order, dwell, objective = _tour(model, x), _repair(rate, x[model.t_cols]), mip_objective
        proven = status == 0
    bound = min(bound, objective)
    gap = max(0.0, (objective - bound) / objective) if objective > 0 else 0.0
    return make_plan(
        problem,
        "exact",
        candidates[order],
        dwell[order],
        candidates=candidates,
        solve_s=time.perf_counter() - began,
        extra={"mip_gap": gap, "optimal": proven or gap <= 1e-6, "objective_s": objective},
    )
