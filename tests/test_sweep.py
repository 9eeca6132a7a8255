"""`wetbed sweep`: the spec's checks, jobs and their hashes, and sweeps on real Dask clusters (a LocalCluster;
a scheduler and two workers started as their own processes on loopback, one of them killed mid-sweep)."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import small_scenario, wait_until, wetbed

from planner.errors import BadInputError
from testbed.config.scenario import to_toml
from testbed.experiments.sweep_spec import load_spec

pytestmark = pytest.mark.e2e


def _scenario(folder: Path, noncooperative: int = 1) -> Path:
    path = folder / "small.toml"
    path.write_text(to_toml(small_scenario("small", noncooperative=noncooperative)))
    return path


def _spec(folder: Path, body: str) -> Path:
    _scenario(folder)
    path = folder / "spec.toml"
    path.write_text(body)
    return path


DETERMINISTIC = """\
scenarios = ["small.toml"]
schemes = ["joint", "sequential"]
modes = ["perfect", "centralized"]
seeds = [1, 2]
"""


def _rows(out: Path) -> list[dict]:
    with open(out / "sweep.csv", newline="") as f:
        return list(csv.DictReader(f))


# --- the spec ---------------------------------------------------------------------------------


@pytest.mark.unit
@pytest.mark.parametrize(("body", "says"), [
    ('schemes = ["joint"]\n', "scenarios: expected a non-empty list of names (the key is required)"),
    ('scenarios = ["small.toml"]\nschemes = ["joint"]\nmodes = ["fast"]\n', "modes: expected a non-empty list of"),
    ('scenarios = ["nowhere.toml"]\nschemes = ["joint"]\n', "scenarios: expected scenario files"),
    ('scenarios = ["small.toml"]\nschemes = ["jiont"]\n', "schemes:"),
    ('scenarios = ["small.toml"]\nschemes = ["joint"]\nseeds = [1, "2"]\n', "seeds: expected a list of integers"),
    ('scenarios = ["small.toml"]\nschemes = ["joint"]\nseed = [1]\n', "seed: expected one of the sweep's keys"),
    ('scenarios = ["small.toml"]\nschemes = ["joint"]\n[vary]\n"noncooperative.count" = [1, -3]\n',
     "noncooperative.count: expected an integer in [0, 1000], got -3"),
    ('scenarios = ["small.toml"]\nschemes = ["joint"]\n[vary]\n"wet_robot.colour" = ["red"]\n',
     "wet_robot.colour: expected a known key"),
    ('scenarios = ["small.toml"]\nschemes = ["joint"]\n[vary]\nnoncooperative.count = [1]\n',
     'quote a dotted key'),
    ('scenarios = ["small.toml"]\nschemes = ["exact"]\nrobots = [2]\n', "schemes: expected fleet schemes"),
])
def test_a_bad_spec_is_one_line_naming_the_file_and_key(tmp_path, body, says):
    spec = _spec(tmp_path, body)
    with pytest.raises(BadInputError) as err:
        load_spec(spec)
    assert says in str(err.value) and "\n" not in str(err.value)
    assert str(spec) in str(err.value)


@pytest.mark.unit
def test_every_combination_is_one_job_with_its_own_hash(tmp_path):
    spec = load_spec(_spec(tmp_path, DETERMINISTIC + '[vary]\n"noncooperative.count" = [0, 2]\n'))
    jobs = spec.jobs()
    assert len(jobs) == 2 * 2 * 2 * 2
    assert len({j.key for j in jobs}) == len(jobs)
    assert {j.scenario().noncooperative.count for j in jobs} == {0, 2}
    again = load_spec(tmp_path / "spec.toml").jobs()
    assert [j.key for j in again] == [j.key for j in jobs]  # the hash is of the job, not of the run
    (tmp_path / "small.toml").write_text(to_toml(small_scenario("small", noncooperative=3)))
    changed = load_spec(tmp_path / "spec.toml").jobs()
    assert not {j.key for j in changed} & {j.key for j in jobs}  # the scenario's text is in the hash


def test_a_bad_spec_exits_2_before_any_worker(tmp_path):
    spec = _spec(tmp_path, 'scenarios = ["small.toml"]\nschemes = ["joint"]\nmodes = ["perfect", "gazebo"]\n')
    done = wetbed("sweep", spec, "--out", tmp_path / "out")
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "modes" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "out").exists()


# --- on a LocalCluster ------------------------------------------------------------------------


def test_a_sweep_on_a_local_cluster_every_mode_then_a_rerun_runs_nothing(tmp_path, no_leftover_processes):
    spec = _spec(tmp_path, 'scenarios = ["small.toml"]\nschemes = ["joint"]\n'
                           'modes = ["perfect", "centralized", "distributed"]\n'
                           '[vary]\n"noncooperative.count" = [0, 1]\n')
    out = tmp_path / "out"
    done = wetbed("sweep", spec, "--workers", "2", "--out", out, timeout=600)
    assert done.returncode == 0, done.stderr
    rows = _rows(out)
    assert len(rows) == 6 and len(list((out / "jobs").glob("*.json"))) == 6
    assert {(r["mode"], r["noncooperative.count"]) for r in rows} == \
        {(m, c) for m in ("perfect", "centralized", "distributed") for c in ("0", "1")}
    assert all(r["completed"] == "True" and r["satisfied_all"] == "True" for r in rows), rows
    assert all(r["wet_collisions"] == "0" for r in rows if r["mode"] != "perfect")
    assert (out / "sweep.png").stat().st_size > 0 and "mission s" in done.stdout
    kept = {p: p.stat().st_mtime_ns for p in (out / "jobs").glob("*.json")}
    again = wetbed("sweep", spec, "--workers", "2", "--out", out)
    assert again.returncode == 0, again.stderr
    assert "6 jobs, 6 already done" in again.stdout
    assert {p: p.stat().st_mtime_ns for p in (out / "jobs").glob("*.json")} == kept
    assert _rows(out) == rows


# --- on a scheduler and workers of their own --------------------------------------------------


class DaskCluster:
    """`dask scheduler` and `dask worker`s as separate process groups on loopback."""

    def __init__(self, folder: Path, workers: int):
        self.file = folder / "scheduler.json"
        self.groups: list[subprocess.Popen] = []
        self._start([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
                     "--no-dashboard", "--scheduler-file", str(self.file)], folder / "scheduler.log")
        assert wait_until(self.file.exists, 60), "the scheduler wrote no scheduler file"
        for i in range(workers):
            self._start([sys.executable, "-m", "dask", "worker", "--scheduler-file", str(self.file),
                         "--nthreads", "1", "--nworkers", "1", "--no-dashboard", "--host", "127.0.0.1",
                         "--name", f"w{i}", "--resources", "wetbed-round=1"], folder / f"worker{i}.log")
        import json

        from dask.distributed import Client

        self.address = json.loads(self.file.read_text())["address"]
        with Client(self.address, timeout="30s") as client:
            client.wait_for_workers(workers, timeout=60)

    def _start(self, command: list[str], log: Path) -> None:
        env = dict(os.environ, DASK_LOGGING__DISTRIBUTED="warning")
        with open(log, "w") as f:
            self.groups.append(subprocess.Popen(command, stdout=f, stderr=subprocess.STDOUT, env=env,
                                                start_new_session=True))

    def kill(self, index: int) -> None:
        """SIGKILL a worker's whole process group (its nanny and its worker)."""
        os.killpg(self.groups[1 + index].pid, signal.SIGKILL)
        self.groups[1 + index].wait(timeout=10)

    def close(self) -> None:
        for p in self.groups:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in self.groups:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


@pytest.fixture
def dask_cluster(tmp_path, no_leftover_processes):
    cluster = DaskCluster(tmp_path, workers=2)
    yield cluster
    cluster.close()


MEASURED = ("scenario", "scheme", "mode", "seed", "completed", "mission_s", "energy_j", "satisfied_all",
            "wet_collisions")


def test_a_scheduler_and_two_workers_give_the_local_clusters_results(tmp_path, dask_cluster):
    spec = _spec(tmp_path, DETERMINISTIC)
    remote = wetbed("sweep", spec, "--cluster", dask_cluster.address, "--out", tmp_path / "remote", timeout=600)
    assert remote.returncode == 0, remote.stderr
    local = wetbed("sweep", spec, "--workers", "2", "--out", tmp_path / "local", timeout=600)
    assert local.returncode == 0, local.stderr
    by_key = {r["key"]: r for r in _rows(tmp_path / "local")}
    rows = _rows(tmp_path / "remote")
    assert len(rows) == 8 and all(r["completed"] == "True" for r in rows)
    assert {r["host"] for r in rows}  # where each ran is kept
    for r in rows:
        assert {k: r[k] for k in MEASURED} == {k: by_key[r["key"]][k] for k in MEASURED}


def test_a_sweep_goes_on_when_a_worker_is_killed(tmp_path, dask_cluster):
    spec = _spec(tmp_path, DETERMINISTIC.replace('modes = ["perfect", "centralized"]', 'modes = ["centralized"]')
                 .replace("seeds = [1, 2]", "seeds = [1, 2, 3]"))
    out = tmp_path / "out"
    sweep = subprocess.Popen([sys.executable, "-m", "testbed", "sweep", str(spec), "--cluster", dask_cluster.address,
                              "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             start_new_session=True)
    try:
        assert wait_until(lambda: len(list((out / "jobs").glob("*.json"))) >= 1, 300, interval_s=0.2)
        dask_cluster.kill(0)  # it was running a job: every job is a round of several seconds
        stdout, stderr = sweep.communicate(timeout=600)
    finally:
        if sweep.poll() is None:
            os.killpg(sweep.pid, signal.SIGKILL)
    assert sweep.returncode == 0, stderr
    rows = _rows(out)
    assert len(rows) == 6 and all(r["completed"] == "True" and r["satisfied_all"] == "True" for r in rows), rows
    assert len(list((out / "jobs").glob("*.json"))) == 6


def test_a_cluster_that_does_not_answer_is_bad_input(tmp_path):
    from testbed.transport.bus import free_port

    spec = _spec(tmp_path, DETERMINISTIC)
    done = wetbed("sweep", spec, "--cluster", f"tcp://127.0.0.1:{free_port()}", "--out", tmp_path / "out",
                  timeout=120)
    assert done.returncode == 2, done.stderr
    assert "no Dask scheduler answered" in done.stderr and "Traceback" not in done.stderr
