"""Large floors planned by regions: cluster first, plan each region alone, stitch, improve globally.

The joint search's cost grows steeply with the number of harvesters (its LPs have a row per
harvester and its moves rank every candidate). A floor of hundreds or thousands is therefore
split: DBSCAN clusters (never cut) are grouped by weighted k-means into regions of about
REGION_SIZE harvesters, small enough for the search's densest start. The regions are visited in
the order of a tour over their centres, and each region's route runs from the door it is entered
by (midway between its closest harvesters and the previous region's) to the door it is left by, so
that what a stop costs inside a region is what it costs in the whole tour. Each region is planned
alone by the joint search; their stops together already charge every harvester (each region's its
own, and a neighbour's power only adds). Stitching chains the regions' routes into one tour,
improves it (OR-Tools' descent from the chained order, window by window on long tours), allocates
dwell by one LP over every stop (power across a seam now counts, so stops near seams need less),
and then tries dropping the most promising tenth of the stops (at least 200) one by one, keeping each drop that
gains. Regions are independent: they are planned in `SearchBudget.workers` processes side by side
(the CLI uses every core), with the same result as in one (each region's search has its own seed
and budget, and a floor map with fresh caches)."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from planner.anchors import dbscan_clusters, kmeans, repair_anchor
from planner.joint import finish, plan_joint, sweep_drops
from planner.models import motion_times
from planner.parallel import map_parts, usable_workers
from planner.plan import Plan
from planner.problem import Problem
from planner.route import solve_tour

REGION_SIZE = 30  # harvesters per region, about: small enough for the search's densest start
# A region plans around the obstacles that come within this of its harvesters and doors.
OBSTACLE_REACH_M = 4.0
CLUSTER_EPS_M = 1.0  # the DBSCAN radius whose clusters a region never cuts
# The stitched plan's stops whose drop is tried: the most promising tenth, at least 200 (all of them
# on a floor of a few hundred harvesters: on `large`, 50 tries left 12 good drops undone). On 5,000
# harvesters 11 of the 12 stops a sweep of all 1,671 drops were in its first 110 (BENCHMARKS.md).
SWEEP_SHARE, SWEEP_MIN = 0.1, 200


def split_regions(problem: Problem, size: int = REGION_SIZE) -> list[np.ndarray]:
    """Harvester indices per region: whole DBSCAN clusters grouped by k-means on their centres."""
    clusters = dbscan_clusters(problem.harvesters, CLUSTER_EPS_M)
    count = max(1, math.ceil(len(problem.harvesters) / size))
    if count == 1 or len(clusters) <= count:
        return [np.sort(c) for c in clusters] if count > 1 else [np.arange(len(problem.harvesters))]
    centres = np.array([problem.harvesters[c].mean(axis=0) for c in clusters])
    weights = np.array([len(c) for c in clusters], float)
    labels = kmeans(centres, count, problem.seed, weights=weights).labels_
    regions = [np.sort(np.concatenate([clusters[i] for i in np.nonzero(labels == r)[0]]))
               for r in range(count)]
    return [r for r in regions if len(r)]


def region_order(problem: Problem, parts: list[np.ndarray]) -> list[int]:
    """The regions in the order of the shortest closed tour from the start through their centres."""
    centres = np.vstack([problem.start, [problem.harvesters[p].mean(axis=0) for p in parts]])
    straight = dataclasses.replace(problem.motion, floor=None, kinematics=None, edges=(), pace=None)
    order, _ = solve_tour(motion_times(straight, centres, centres), None)
    return [r - 1 for r in order]


def door(problem: Problem, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Where the route passes from region a to region b (harvester indices): midway between their
    closest harvesters, moved to an allowed point."""
    d = np.linalg.norm(problem.harvesters[a][:, None, :] - problem.harvesters[b][None, :, :], axis=-1)
    i, j = np.unravel_index(int(np.argmin(d)), d.shape)
    middle = (problem.harvesters[a][i] + problem.harvesters[b][j]) / 2.0
    fixed = repair_anchor(problem, middle)
    return middle if fixed is None else fixed


def region_problems(problem: Problem, parts: list[np.ndarray]) -> list[Problem]:
    """One problem per region, in route order: its harvesters alone, its route from the door it is
    entered by to the door it is left by (the first from the start, the last back home)."""
    order = region_order(problem, parts)
    doors = [np.asarray(problem.start, float)]
    doors += [door(problem, parts[a], parts[b]) for a, b in zip(order[:-1], order[1:], strict=True)]
    doors.append(problem.home)
    one = dataclasses.replace(problem.budget, workers=1)
    return [dataclasses.replace(problem, name=f"{problem.name}/region{n}", harvesters=problem.harvesters[parts[r]],
                                requirement_j=np.asarray(problem.requirement_j)[parts[r]], start=doors[n],
                                end=doors[n + 1], seed=problem.seed + n, budget=one)
            for n, r in enumerate(order)]


def _plan_region(region: Problem) -> tuple[np.ndarray, np.ndarray]:
    whole = region.motion.floor
    if whole is not None:
        # Only the obstacles near the region's harvesters and doors: paths there rarely go farther,
        # and each obstacle more slows every path. A new map also has fresh caches, so the region's
        # plan is the same in any process, after any other region.
        ends = np.vstack([region.harvesters, region.start, region.home])
        near = whole.near(ends.min(axis=0) - OBSTACLE_REACH_M, ends.max(axis=0) + OBSTACLE_REACH_M)
        region = dataclasses.replace(region, obstacles=near.obstacles,
                                     motion=dataclasses.replace(region.motion, floor=near))
    plan = plan_joint(region)
    anchors = plan.anchors
    if whole is not None:
        # An anchor the region's map allows may stand in an obstacle it left out.
        full = dataclasses.replace(region, obstacles=whole.obstacles,
                                   motion=dataclasses.replace(region.motion, floor=whole))
        bad = ~full.anchor_is_allowed(anchors)
        for i in np.nonzero(bad)[0]:
            moved = repair_anchor(full, anchors[i])
            anchors[i] = anchors[i] if moved is None else moved
    return anchors, plan.dwell_s


def plan_regions(regions: list[Problem], workers: int = 1) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each region's joint anchors and dwell, in region order, in `workers` processes side by side."""
    return map_parts(_plan_region, regions, workers)


def plan_decomposed(problem: Problem, *, size: int = REGION_SIZE, workers: int | None = None) -> Plan:
    """The joint plan of a large floor by regions of about `size` harvesters, stitched into one tour
    and one dwell LP; in `workers` processes (default the budget's)."""
    t0 = time.perf_counter()
    regions = region_problems(problem, split_regions(problem, size))
    workers = usable_workers(problem.budget.workers if workers is None else workers, len(regions))
    if problem.budget.time_limit_s is not None:
        # The time limit is the whole plan's: each region gets its share, and stitching the rest.
        share = 0.8 * problem.budget.time_limit_s * workers / len(regions)
        regions = [dataclasses.replace(r, budget=dataclasses.replace(r.budget, time_limit_s=share)) for r in regions]
    t1 = time.perf_counter()
    planned = plan_regions(regions, workers)
    t2 = time.perf_counter()
    # Each region's route runs from its entry door to its exit door: chained, they make one tour,
    # which finish() improves (OR-Tools' descent from this order) under one dwell LP; then stops
    # that a neighbour's power makes worth less than their travel are dropped, the order kept.
    stitched = finish(problem, "joint", np.vstack([a for a, _ in planned if len(a)]))
    remaining = None if problem.budget.time_limit_s is None else max(
        0.1, problem.budget.time_limit_s - (time.perf_counter() - t0))
    kept = sweep_drops(dataclasses.replace(problem, budget=dataclasses.replace(problem.budget, time_limit_s=remaining)),
                       stitched.anchors, max(SWEEP_MIN, math.ceil(SWEEP_SHARE * len(stitched.anchors))))
    t3 = time.perf_counter()
    return finish(problem, "joint", kept, t0=t0, reorder=False,
                  extra={"regions": len(regions), "region_stops": [len(a) for a, _ in planned], "workers": workers,
                         "split_s": t1 - t0, "regions_s": t2 - t1, "stitch_s": t3 - t2})
