"""Visiting order: a closed tour from node 0 (the start) through every other node of a time matrix."""

from __future__ import annotations

from functools import cache

import numpy as np
from ortools.constraint_solver import pywrapcp, routing_enums_pb2

HELD_KARP_MAX = 12  # exact dynamic programming up to this many stops; OR-Tools beyond
# Beyond this many stops OR-Tools' descent over the whole tour is slow (2 minutes at 1,700): the
# tour is improved a window of this many stops at a time, each an open path between fixed ends.
WINDOW = 300


def tour_cost(times: np.ndarray, order: list[int]) -> float:
    """Time of the closed tour 0 -> order... -> 0."""
    path = np.array([0, *order, 0])
    return float(times[path[:-1], path[1:]].sum())


def solve_tour(times: np.ndarray, initial: list[int] | None = None) -> tuple[list[int], float]:
    """Best visiting order of nodes 1..n: exact up to HELD_KARP_MAX stops, OR-Tools beyond."""
    n = times.shape[0] - 1
    if n <= HELD_KARP_MAX:
        return held_karp(times)
    if n > WINDOW and initial is not None:
        order = windowed_tour(times, list(initial))
        return order, tour_cost(times, order)
    return ortools_tour(times, initial)


def windowed_tour(times: np.ndarray, order: list[int], window: int = WINDOW) -> list[int]:
    """A long tour improved window by window (then again, the windows shifted by half): each window's
    stops reordered by OR-Tools as an open path from the stop before it to the stop after it."""
    order = list(order)
    for offset in (0, window // 2):
        for lo in range(offset, len(order), window):
            hi = min(lo + window, len(order))
            ends = (order[lo - 1] if lo > 0 else 0, order[hi] if hi < len(order) else 0)
            order[lo:hi] = ortools_path(times, ends, order[lo:hi])
    return order


def ortools_path(times: np.ndarray, ends: tuple[int, int], middle: list[int]) -> list[int]:
    """The nodes `middle` in the order OR-Tools' descent finds for the open path ends[0] -> ... -> ends[1],
    starting from their given order (kept if nothing shorter is found)."""
    nodes = [ends[0], *middle, ends[1]]
    sub = np.asarray(times)[np.ix_(nodes, nodes)]
    last = len(nodes) - 1
    given = list(range(1, last))
    found = _routing_descent(sub, 0, last, given)

    def cost(path: list[int]) -> float:
        full = [0, *path, last]
        return float(sub[full[:-1], full[1:]].sum())

    return [nodes[i] for i in (found if found is not None and cost(found) < cost(given) else given)]


def _routing_descent(times: np.ndarray, start: int, end: int, initial: list[int] | None) -> list[int] | None:
    """The nodes between `start` and `end` in the order of OR-Tools' routing solver (cheapest arc, then
    greedy descent: deterministic), from `initial` if given; None if it finds no route."""
    manager = pywrapcp.RoutingIndexManager(times.shape[0], 1, [start], [end])
    routing = pywrapcp.RoutingModel(manager)
    # Integer milliseconds: the routing solver works on integer arc costs.
    ms = np.rint(np.asarray(times) * 1000.0).astype(np.int64).tolist()
    routing.SetArcCostEvaluatorOfAllVehicles(routing.RegisterTransitMatrix(ms))
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GREEDY_DESCENT
    if initial is not None:
        routing.CloseModelWithParameters(params)
        solution = routing.SolveFromAssignmentWithParameters(routing.ReadAssignmentFromRoutes([list(initial)], True),
                                                             params)
    else:
        solution = routing.SolveWithParameters(params)
    if solution is None:
        return None
    order, index = [], solution.Value(routing.NextVar(routing.Start(0)))
    while not routing.IsEnd(index):
        order.append(manager.IndexToNode(index))
        index = solution.Value(routing.NextVar(index))
    return order


@cache
def _masks_by_size(n: int) -> tuple[np.ndarray, ...]:
    masks = np.arange(1 << n, dtype=np.int64)
    sizes = np.array([(m).bit_count() for m in range(1 << n)])
    return tuple(masks[sizes == s] for s in range(n + 1))


def held_karp(times: np.ndarray) -> tuple[list[int], float]:
    """Exact shortest closed tour by Held-Karp dynamic programming (asymmetric times allowed)."""
    n = times.shape[0] - 1
    if n == 0:
        return [], 0.0
    inner_t = times[1:, 1:].T
    dp = np.full((1 << n, n), np.inf)
    parent = np.full((1 << n, n), -1, dtype=np.int64)
    bits = 1 << np.arange(n)
    dp[bits, np.arange(n)] = times[0, 1:]
    by_size = _masks_by_size(n)
    for size in range(2, n + 1):
        # Every (subset of this size, last node j) at once: cand[m, j, i] ends ... i -> j.
        masks = by_size[size][:, None]
        has = (masks & bits) != 0
        cand = dp[masks ^ bits] + inner_t
        best = np.argmin(cand, axis=2)
        value = np.take_along_axis(cand, best[..., None], axis=2)[..., 0]
        dp[masks, np.arange(n)] = np.where(has, value, np.inf)
        parent[masks, np.arange(n)] = np.where(has, best, -1)
    full = (1 << n) - 1
    closing = dp[full] + times[1:, 0]
    last = int(np.argmin(closing))
    order, mask = [], full
    while last >= 0:
        order.append(last + 1)
        prev = int(parent[mask, last])
        mask ^= 1 << last
        last = prev
    return order[::-1], float(closing.min())


def ortools_tour(times: np.ndarray, initial: list[int] | None = None) -> tuple[list[int], float]:
    """Closed tour by OR-Tools' routing solver: cheapest arc, then greedy descent (deterministic)."""
    order = _routing_descent(np.asarray(times), 0, 0, initial)
    assert order is not None  # a complete graph always has a tour
    order_cost = tour_cost(times, order)
    if initial is not None and tour_cost(times, list(initial)) < order_cost:
        return list(initial), tour_cost(times, list(initial))
    return order, order_cost


def cheapest_insertion(times: np.ndarray, order: list[int], node: int) -> tuple[int, float]:
    """Position in `order` at which inserting `node` adds least time, and that added time."""
    path = np.array([0, *order, 0])
    added = times[path[:-1], node] + times[node, path[1:]] - times[path[:-1], path[1:]]
    pos = int(np.argmin(added))
    return pos, float(added[pos])
