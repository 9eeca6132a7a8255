"""The joint search's move machinery: lazy rankings, straight-line bounds, incremental tours, starts."""


import contextlib
import dataclasses
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import wait_until

from planner.anchors import candidate_anchors
from planner.joint import _Search, _smallest, few_stop_starts, plan_joint
from planner.models import motion_bounds, motion_times
from testbed.config.generate import random_scenario
from testbed.config.layouts import generate
from testbed.config.scenario import loads


def warehouse(k: int = 12, seed: int = 3):
    """A small warehouse problem: shelves the paths must go round."""
    return loads(generate("warehouse", k, size_m=(10.0, 8.6), seed=seed), "<warehouse>").problem()


@pytest.mark.parametrize("seed", range(6))
def test_the_lazy_ranking_picks_what_ranking_everything_picks(seed):
    rng = np.random.default_rng(seed)
    exact = np.round(rng.uniform(0.0, 10.0, 400), 1)  # rounded: ties, broken by index
    lower = exact - rng.uniform(0.0, 3.0, 400) * (rng.random(400) < 0.8)
    asked: list[int] = []

    def compute(idx: np.ndarray) -> np.ndarray:
        asked.extend(idx.tolist())
        return exact[idx]

    for k in (1, 4, 9):
        asked.clear()
        got = _smallest(lower, compute, k)
        assert got.tolist() == np.argsort(exact, kind="stable")[:k].tolist()
        assert len(asked) < len(exact)  # the point: most entries are never computed
        assert len(set(asked)) == len(asked)


def test_straight_line_bounds_never_exceed_the_paths_round_obstacles():
    problem = warehouse()
    motion = problem.motion
    assert motion.floor is not None
    pts = candidate_anchors(problem).points[:40]
    bound = motion_bounds(motion, pts, pts)
    exact = motion_times(motion, pts, pts)
    assert bound is not None and np.all(bound <= exact + 1e-9)
    assert np.any(bound < exact - 1e-3)  # some pairs do go round a shelf
    open_floor = random_scenario(8, 1).problem()
    q = candidate_anchors(open_floor).points[:20]
    np.testing.assert_allclose(motion_bounds(open_floor.motion, q, q), motion_times(open_floor.motion, q, q))


@pytest.mark.parametrize("which", ["warehouse", "open"])
def test_every_move_carries_the_tour_time_of_its_points(which):
    problem = warehouse() if which == "warehouse" else random_scenario(12, 2).problem()
    candidates = candidate_anchors(problem)
    search = _Search(problem, candidates)
    s = search.state(candidates.points[list(candidates.initial[0])], reorder=True)
    s = search.descend(s, 4)
    moves = 0
    for kind in (search.drops, search.additions, search.splits, search.swaps):
        for pts, floor, tour in kind(s, 4):
            assert tour == pytest.approx(search.tour_time(pts), rel=1e-9)
            assert floor <= search.state(pts, tour=tour).cost - tour + 1e-6  # the LP bound holds
            moves += 1
    assert moves >= 6


def ring_floor(k: int, seed: int):
    """Harvesters on a ring round the floor's middle (benchmarks/quality.py's `central` class), where
    one or two stops with wide beams serve everyone and many stops are a deep local optimum."""
    from testbed.config.generate import HARVESTERS_PER_M2
    from testbed.config.scenario import scenario_from_dict

    rng = np.random.default_rng(seed)
    size = max(6.0, float(np.sqrt(k / HARVESTERS_PER_M2)))
    placed: list[np.ndarray] = []
    while len(placed) < k:
        angle, radius = rng.uniform(0.0, 2.0 * np.pi), rng.uniform(0.9, 1.6 + 0.02 * len(placed))
        p = size / 2.0 + radius * np.array([np.cos(angle), np.sin(angle)])
        if all(np.linalg.norm(p - q) >= 0.2 for q in placed):
            placed.append(p)
    return scenario_from_dict({"name": "ring", "seed": seed, "area": {"size_m": [size, size]},
                               "wet_robot": {"start": [0.5, 0.5]},
                               "harvesters": {"positions": np.round(placed, 3).tolist()}}).problem()


def test_few_stop_starts_are_a_few_candidates_and_find_the_ring_s_few_stops(monkeypatch):
    import planner.joint

    problem = ring_floor(50, 5)
    points = candidate_anchors(problem).points
    starts = few_stop_starts(problem, points)
    assert {len(s) for s in starts} <= {1, 2, 3, 4} and len(starts) >= 2
    assert all(0 <= i < len(points) for s in starts for i in s)
    with_them = plan_joint(problem)
    monkeypatch.setattr(planner.joint, "FEW_STOPS", ())
    without = plan_joint(problem)
    assert with_them.total_s < without.total_s * 0.995
    assert len(with_them.anchors) < len(without.anchors)


def test_descents_side_by_side_in_two_processes_give_the_plan_of_one():
    problem = random_scenario(14, 6).problem()
    one = plan_joint(problem)
    two = plan_joint(dataclasses.replace(problem, budget=dataclasses.replace(problem.budget, workers=2)))
    np.testing.assert_array_equal(one.anchors, two.anchors)
    np.testing.assert_array_equal(one.dwell_s, two.dwell_s)
    assert one.extra["evaluations"] == two.extra["evaluations"]


def _state(pid: int) -> tuple[str, int] | None:
    """A process's state letter and parent pid (from /proc), None once it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return fields[0], int(fields[1])


def children_of(pid: int) -> set[int]:
    """The live processes whose parent is `pid`."""
    return {int(e) for e in os.listdir("/proc") if e.isdigit() and (st := _state(int(e))) and st[1] == pid
            and st[0] != "Z"}


def alive(pids: set[int]) -> set[int]:
    """Those of `pids` still running (not gone, not zombies)."""
    return {p for p in pids if (st := _state(p)) is not None and st[0] != "Z"}


@pytest.mark.process
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the death signal is Linux's prctl")
def test_the_planner_s_workers_end_with_a_killed_planning_process():
    # Two regions of about 200 harvesters: each takes its worker a quarter of a minute, far longer than
    # the workers may outlive the planner.
    script = ("from planner.decompose import plan_decomposed\n"
              "from testbed.config.generate import random_scenario\n"
              "if __name__ == '__main__':\n"
              "    p = random_scenario(400, 1).problem()\n"
              "    print('planning', flush=True)\n"
              "    plan_decomposed(p, size=200, workers=2)\n")
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True,
                            cwd=Path(__file__).resolve().parents[1])
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "planning"
        workers = wait_until(lambda: children_of(proc.pid) if len(children_of(proc.pid)) >= 2 else set(), 60)
        assert len(workers) >= 2
    finally:
        proc.kill()  # SIGKILL: no handler of the planner's runs
        proc.wait()
    wait_until(lambda: not alive(workers), 5.0)
    assert not alive(workers)


@pytest.mark.process
def test_a_process_that_planned_can_fork_workers_that_plan():
    # The compare command's pool forks after the parent has planned (k-means included): were
    # k-means to start OpenMP's thread team, the forked workers' k-means would wait on it for good.
    script = ("import multiprocessing\n"
              "from concurrent.futures import ProcessPoolExecutor\n"
              "from planner.joint import plan_joint\n"
              "from testbed.config.generate import random_scenario\n"
              "def total(seed):\n"
              "    return plan_joint(random_scenario(10, seed).problem()).total_s\n"
              "if __name__ == '__main__':\n"
              "    here = total(1)\n"
              "    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context('fork')) as pool:\n"
              "        there = pool.submit(total, 1).result(timeout=120)\n"
              "    print(here == there)\n")
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=Path(__file__).resolve().parents[1], start_new_session=True)
    try:
        out, err = proc.communicate(timeout=180)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)  # the worker too, should it hang
        proc.wait()
    assert proc.returncode == 0, err[-2000:]
    assert out.strip() == "True"
