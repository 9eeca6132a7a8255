"""Sweeps on dask.distributed: every job of a sweep (or a comparison) a Dask task, on a LocalCluster of
this machine or on any scheduler; each result kept as `DIR/jobs/<hash>.json`, so a re-run runs only
what is missing (docs/sweeps.md).

A distributed-mode round is a router and a process per robot: it claims the ROUND_RESOURCE, which each
host offers as many times as its cores hold such rounds (ROUND_CORES each), so that two never share
two cores and distort each other.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import socket
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from planner.errors import BadInputError
from testbed.experiments.compare import Outcome, run_job
from testbed.experiments.sweep_spec import Job, SweepJob

ROUND_RESOURCE = "wetbed-round"
ROUND_CORES = 2  # a distributed round's processes want about this many cores to keep real time
JOB_FORMAT = "wetbed.sweep-job/1"
CONNECT_TIMEOUT_S = 10.0


def local_rounds(cores: int) -> int:
    """How many distributed rounds a host of `cores` runs at once."""
    return max(1, cores // ROUND_CORES)


def execute(job: SweepJob, log_dir: str) -> dict:
    """Run one job where Dask put it and return its result document (jobs/<hash>.json)."""
    t0 = time.perf_counter()
    outcome = run_job(job, log_dir)
    return result_json(job, outcome, time.perf_counter() - t0, socket.gethostname())


def result_json(job: SweepJob, outcome: Outcome, wall_s: float, host: str) -> dict:
    """A job's result document: what defines it, what it measured, its report (or plan), where it ran."""
    return {"format": JOB_FORMAT, "key": job.key, "scenario": job.name, "scenario_file": job.scenario_file,
            "job": asdict(job.job), "vary": dict(job.vary), "hil_rounds": job.hil_rounds, "speed": job.speed,
            "completed": outcome.completed, "mission_s": outcome.mission_s, "energy_j": outcome.energy_j,
            "satisfied_all": outcome.satisfied, "wet_collisions": outcome.wet_collisions, "note": outcome.note,
            "wall_s": wall_s, "host": host, "report": outcome.report}


def outcome_of(data: dict) -> Outcome:
    """The outcome a result document holds."""
    return Outcome(Job(**data["job"]), data["mission_s"], data["energy_j"], data["satisfied_all"], data["note"],
                   completed=data["completed"], wet_collisions=data["wet_collisions"], report=data["report"])


def kept_jobs(jobs: Sequence[SweepJob], out: str | Path) -> int:
    """How many of the jobs already have a result in `out/jobs/`."""
    return sum(_read(Path(out) / "jobs" / f"{key}.json") is not None for key in {j.key for j in jobs})


def run_sweep(jobs: Sequence[SweepJob], out: str | Path, *, cluster: str | None = None, workers: int | None = None,
              progress: Callable[[dict, int, int], None] | None = None) -> list[dict]:
    """Every job's result document, in the jobs' order: read from `out/jobs/` where there, the rest run on
    Dask (`cluster`: a scheduler's address; None: a LocalCluster of `workers`, default one per core). A job
    that raised gives a document with `completed` false and its error, not kept: a re-run tries it again."""
    jobs_dir, log_dir = Path(out) / "jobs", Path(out) / "logs"
    jobs_dir.mkdir(parents=True, exist_ok=True)
    log_dir.mkdir(parents=True, exist_ok=True)
    results = {j.key: _read(jobs_dir / f"{j.key}.json") for j in jobs}
    todo = list({j.key: j for j in jobs if results[j.key] is None}.values())
    done = len(jobs) - len(todo)
    if todo:
        with dask_client(cluster, workers, rounds=any(j.job.mode == "distributed" for j in todo)) as client:
            for job, data in _submitted(client, todo, str(log_dir)):
                if data.get("error") is None:
                    _write(jobs_dir / f"{job.key}.json", data)
                results[job.key] = data
                done += 1
                if progress is not None:
                    progress(data, done, len(jobs))
    return [results[j.key] or {} for j in jobs]


def _submitted(client: Any, jobs: Sequence[SweepJob], log_dir: str) -> Iterator[tuple[SweepJob, dict]]:
    """Each job's result as it finishes; distributed rounds last (they hold a host's cores)."""
    from dask.distributed import as_completed

    futures = {}
    for job in jobs:
        heavy = job.job.mode == "distributed"
        future = client.submit(execute, job, log_dir, key=f"wetbed-{job.key}", pure=False,
                               resources={ROUND_RESOURCE: 1} if heavy else None, priority=0 if heavy else 1)
        futures[future.key] = (future, job)
    for future in as_completed([f for f, _ in futures.values()]):
        job = futures[future.key][1]
        try:
            yield job, future.result()
        except Exception as err:  # a bug in a plug-in, a worker lost too often: a result that says so
            yield job, _failed(job, err)
        finally:
            future.release()


def _failed(job: SweepJob, err: BaseException) -> dict:
    """The result document of a job that raised."""
    data = result_json(job, Outcome(job.job, None, None, None, f"error: {type(err).__name__}: {err}"), 0.0, "")
    data["error"] = f"{type(err).__name__}: {err}"
    return data


@contextlib.contextmanager
def dask_client(cluster: str | None, workers: int | None, *, rounds: bool = False) -> Iterator[Any]:
    """A Dask client: of the scheduler at `cluster` (checked to answer, and, for `rounds`, to have a worker
    offering ROUND_RESOURCE), or of a LocalCluster started here and closed after."""
    import dask
    from dask.distributed import Client

    with dask.config.set({"distributed.worker.daemon": False}):
        if cluster is None:
            with local_cluster(workers) as local, Client(local) as client:
                yield client
            return
        try:
            client = Client(cluster, timeout=f"{CONNECT_TIMEOUT_S}s")
        except (OSError, TimeoutError, ValueError) as err:
            raise BadInputError(f"--cluster {cluster}: no Dask scheduler answered within "
                                f"{CONNECT_TIMEOUT_S:g} s ({err})") from None
        with client:
            if rounds:
                _check_round_workers(client, cluster)
            yield client


def _check_round_workers(client: Any, cluster: str) -> None:
    offered = [w for w in client.scheduler_info()["workers"].values() if w.get("resources", {}).get(ROUND_RESOURCE)]
    if not offered:
        raise BadInputError(f"--cluster {cluster}: no worker offers the {ROUND_RESOURCE} resource that distributed "
                            f"rounds claim; start one worker per host with `dask worker ... --resources "
                            f"{ROUND_RESOURCE}=1` (docs/sweeps.md)")


@contextlib.contextmanager
def local_cluster(workers: int | None = None) -> Iterator[Any]:
    """A cluster of this machine: `workers` single-threaded worker processes (default one per core), the
    first local_rounds(cores) of them offering ROUND_RESOURCE; scheduler on loopback, no dashboard."""
    from dask.distributed import Nanny, Scheduler, SpecCluster

    from planner.parallel import cores

    # The workers' own INFO lines would bury the progress bar: their processes read this at import.
    os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "error")
    logging.getLogger("distributed").setLevel(logging.ERROR)  # the nannies run in this process
    n = max(1, workers or cores())
    rounds = local_rounds(cores())
    specs = {f"wetbed-{i}": {"cls": Nanny, "options": {
        "nthreads": 1, "host": "127.0.0.1", "resources": {ROUND_RESOURCE: 1} if i < rounds else {}}}
        for i in range(n)}
    scheduler = {"cls": Scheduler, "options": {"host": "127.0.0.1", "dashboard_address": None}}
    with SpecCluster(workers=specs, scheduler=scheduler, silence_logs=40) as cluster:
        yield cluster


def _read(path: Path) -> dict | None:
    """A kept result, or None (absent, or cut short by a kill: run again)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("format") == JOB_FORMAT else None


def _write(path: Path, data: dict) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=1))
    tmp.replace(path)
