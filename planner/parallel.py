"""Independent parts of a plan (a large floor's regions, the search's descents) in worker processes,
with the same result in any number of them: each part is planned from its own inputs alone."""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")


def cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def usable_workers(asked: int, jobs: int) -> int:
    """Worker processes for `jobs` independent parts: as asked, at most one a part, none inside a
    daemon process (a Dask worker's, which may not have children)."""
    if multiprocessing.current_process().daemon:
        return 1
    return max(1, min(asked, jobs))


def map_parts(fn: Callable[[T], R], parts: Sequence[T], workers: int, *, fork: bool = False) -> list[R]:
    """fn of every part, in order: here with one worker, else in `workers` processes.

    Spawned by default (the caller may hold threads: a Zenoh session, a progress bar); forked where
    asked and the platform forks, for parts too short to pay a fresh interpreter's imports (a second
    and more): the CLI plans before it opens any session."""
    workers = usable_workers(workers, len(parts))
    if workers <= 1:
        return [fn(p) for p in parts]
    method = "fork" if fork and "fork" in multiprocessing.get_all_start_methods() else "spawn"
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context(method)) as pool:
        return list(pool.map(fn, parts))
