"""Independent parts of a plan (a large floor's regions, the search's descents) in worker processes,
with the same result in any number of them: each part is planned from its own inputs alone."""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import TypeVar

PR_SET_PDEATHSIG = 1  # prctl(2): the signal a process gets when its parent ends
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
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context(method), initializer=_die_with,
                             initargs=(os.getpid(),)) as pool:
        return list(pool.map(fn, parts))


def _die_with(parent: int) -> None:
    """In a worker: end when the planning process does, however it ends (no orphan plans on)."""
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != parent:  # it ended before the signal was armed
        os._exit(1)
