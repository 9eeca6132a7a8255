"""Distributed mode end to end: real OS processes, real Zenoh on loopback, real MCAP logs."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import alive, small_scenario, wait_gone, wait_until

from planner.schemes import plan_scheme
from testbed.config.scenario import scenario_from_dict, to_toml
from testbed.experiments.round import execute_round
from testbed.log.reader import read_log
from testbed.log.report import report
from testbed.runners.orchestrator import agent_command, run_distributed

SMALL = small_scenario("small-distributed", seed=4)
SPEED = 20.0


@pytest.fixture(scope="module")
def small():
    return scenario_from_dict(SMALL, file="small-distributed.toml")


@pytest.fixture(scope="module")
def plan(small):
    return plan_scheme("joint", small.problem())


@pytest.fixture(scope="module")
def round_one(small, plan, tmp_path_factory):
    log = tmp_path_factory.mktemp("dist") / "round.mcap"
    # As `wetbed run` does it: the round, then its record rebuilt from the log.
    record = execute_round(small, plan, mode="distributed", seed=small.seed, log_path=str(log), speed=SPEED,
                           show_progress=False)
    return record, log


def test_round_completes_in_separate_processes(round_one, plan, report_validator):
    record, _ = round_one
    doc = report(SMALL["name"], "distributed", SMALL["seed"], [record])
    report_validator.validate(doc)
    entry = doc["rounds"][0]
    assert entry["completed"], entry["fault"]
    assert all(entry["satisfied"]), entry["energy_j"]
    assert entry["collisions"]["wet_robot"] == 0
    assert entry["mission_s"] > plan.total_s
    names = [p["name"] for p in entry["processes"]]
    assert names == ["orchestrator", "physics", "wet0", "nc0", "nc1"]
    pids = [p["pid"] for p in entry["processes"]]
    assert len(set(pids)) == len(pids) and pids[0] == os.getpid()
    # Every process of the round has ended.
    assert not any(alive(p) for p in pids[1:])
    # The filter beats the raw fixes it is fed.
    assert 0.05 < entry["uwb_rmse_m"]["raw"] < 0.3
    assert entry["uwb_rmse_m"]["filtered"] < entry["uwb_rmse_m"]["raw"]


def test_robots_see_noisy_fixes_on_their_own_clocks(round_one):
    _, path = round_one
    log = read_log(path)
    truth = log.poses("wet0")
    fixes = log.topic("/robots/wet0/uwb")
    assert len(fixes) > 50
    t = np.array([ts for ts, _ in fixes])
    xy = np.array([[m["x_m"], m["y_m"]] for _, m in fixes])
    true_xy = np.column_stack([np.interp(t, truth[:, 0], truth[:, 1]), np.interp(t, truth[:, 0], truth[:, 2])])
    err = np.linalg.norm(xy - true_xy, axis=1)
    assert 0.05 < np.median(err) < 0.3
    # Local stamps differ from simulated time by each robot's offset and drift, and differ between robots.
    offsets = {}
    for robot in ("wet0", "nc0", "nc1"):
        msgs = log.topic(f"/robots/{robot}/cmd_vel")
        assert msgs, robot
        offsets[robot] = np.median([m["stamp_local_s"] - ts for ts, m in msgs])
    assert len({round(v, 4) for v in offsets.values()}) == 3
    assert log.topic("/robots/nc0/estimate")
    # The log holds the payloads only, as it always has: no envelope, no compass heading.
    fields = {"uwb": ["stamp_local_s", "x_m", "y_m", "outlier"], "cmd_vel": ["stamp_local_s", "v_mps", "omega_rps"],
              "estimate": ["stamp_local_s", "x_m", "y_m", "vx_mps", "vy_mps", "yaw_rad", "cov_xy"]}
    for robot in ("wet0", "nc0", "nc1"):
        for topic, keys in fields.items():
            assert all(list(m) == keys for _, m in log.topic(f"/robots/{robot}/{topic}")), (robot, topic)


def test_a_killed_robot_stops_the_round_and_leaves_nothing_behind(small, plan, tmp_path):
    log = tmp_path / "killed.mcap"
    victims = []
    sessions = {}

    def kill_nc0_when_running():
        # Once the round runs (the log grows past its header), find nc0 by its command line, as a
        # user would with ps, and kill it.
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 20000):
            time.sleep(0.1)
        while time.monotonic() < deadline:
            # This test's own nc0, never another run's on the same machine.
            pid = find_process("agent", "nc0", "--role")
            if pid is not None:
                physics = find_process("physics", "--run")
                sessions.update(nc0=os.getsid(pid), physics=(os.getsid(physics), physics))
                os.kill(pid, signal.SIGKILL)
                victims.append(pid)
                return
            time.sleep(0.1)

    killer = threading.Thread(target=kill_nc0_when_running)
    killer.start()
    record = run_distributed(small, plan, seed=small.seed, log_path=str(log), speed=SPEED)
    killer.join()
    assert victims
    # Robots share the orchestrator's session (one CPU group under autogroup); the server has its own.
    assert sessions["nc0"] == os.getsid(0)
    assert sessions["physics"][0] == sessions["physics"][1]
    assert not record.completed
    assert "nc0" in record.fault and str(victims[0]) in record.fault
    assert not any(alive(p) for _, p in record.processes[1:])
    readable = read_log(log)
    assert readable.topic("/truth/wet0/pose")
    assert readable.topic("/round")[-1][1]["event"] == "fault"


def find_process(*words):
    """The pid of this test's own descendant whose command line holds every word (as `ps` would show
    it): never a process of another run on the same machine."""
    for pid in descendants(os.getpid()):
        try:
            # Split at spaces too: a forked robot's title is one string (setproctitle).
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").split()
        except OSError:
            continue
        if all(w.encode() in cmd for w in words):
            return pid
    return None


def descendants(pid):
    """Every process below `pid`, children first."""
    out, todo = [], [pid]
    while todo:
        kids = children_of(todo.pop())
        out += kids
        todo += kids
    return out


def signal_mid_round(log, sig, *words):
    """Once the round runs (its log grows past the header), send `sig` to the named process."""
    sent = {}

    def run():
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 20000):
            time.sleep(0.05)
        pid = find_process(*words)
        if pid is not None:
            sent["t"] = time.monotonic()
            sent["pid"] = pid
            os.kill(pid, sig)

    thread = threading.Thread(target=run)
    thread.start()
    return thread, sent


def test_a_dead_physics_server_stops_the_round_within_two_seconds(small, plan, tmp_path):
    # A stopped robot is given a grace period instead (tests/test_liveness.py).
    log = tmp_path / "fault.mcap"
    name = "physics"
    thread, sent = signal_mid_round(log, signal.SIGKILL, "physics", "--run")
    record = run_distributed(small, plan, seed=small.seed, log_path=str(log), speed=SPEED)
    ended = time.monotonic()
    thread.join()
    assert sent, "the process to signal was never found"
    assert not record.completed
    assert name in record.fault and str(sent["pid"]) in record.fault
    # Detected and every process ended within 2 s (a lease is 1 s), with a little slack for a busy machine.
    assert ended - sent["t"] < 2.5
    assert not any(alive(p) for _, p in record.processes[1:])
    readable = read_log(log)
    assert readable.topic("/truth/wet0/pose")


def test_a_robot_that_never_appears_is_a_clear_timeout(small, plan, tmp_path):
    from testbed.runners.orchestrator import RoundSetupError

    t0 = time.monotonic()
    with pytest.raises(RoundSetupError, match="nc1 did not come up within 3 s"):
        run_distributed(small, plan, seed=small.seed, log_path=str(tmp_path / "never.mcap"), speed=SPEED,
                        external=["nc1"], external_timeout_s=3.0)
    assert time.monotonic() - t0 < 30


def test_an_external_robot_started_by_hand_joins_the_round(small, plan, tmp_path):
    started = []

    def announce(text):
        argv = text.split("\n", 1)[1].split()
        assert argv[:2] == ["wetbed", "agent"]
        started.append(subprocess.Popen([sys.executable, "-m", "testbed", *argv[1:]]))

    record = run_distributed(small, plan, seed=small.seed, log_path=str(tmp_path / "ext.mcap"), speed=SPEED,
                             external=["nc1"], announce=announce)
    assert started and record.completed, record.fault
    assert started[0].wait(timeout=10) == 0
    assert [n for n, _ in record.processes] == ["orchestrator", "physics", "wet0", "nc0"]


def test_agent_command_names_role_and_id():
    argv = agent_command("nc3", "tcp/127.0.0.1:7447", "demo")
    assert argv[argv.index("--role") + 1] == "noncooperative" and argv[argv.index("--id") + 1] == "nc3"
    assert agent_command("wet0", "tcp/127.0.0.1:7447", "demo")[argv.index("--role") + 1] == "wet"


def children_of(pid):
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                fields = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry))
    return out


def test_sigkill_of_the_orchestrator_ends_every_child(tmp_path):
    scenario = tmp_path / "small.toml"
    scenario.write_text(to_toml(SMALL))
    orchestrator = subprocess.Popen([sys.executable, "-m", "testbed", "run", str(scenario), "--mode",
                                     "distributed", "--speed", "5", "--log", str(tmp_path / "k.mcap")],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        def all_five():
            found = descendants(orchestrator.pid)
            return found if len(found) >= 5 else []

        kids = wait_until(all_five, 60)
        # physics and the zygote its children, wet0, nc0, nc1 the zygote's
        assert len(kids) == 5 and len(children_of(orchestrator.pid)) == 2, kids
        log_path = tmp_path / "k.mcap"
        assert wait_until(lambda: log_path.exists() and log_path.stat().st_size >= 20000, 60)
    finally:
        orchestrator.send_signal(signal.SIGKILL)
        orchestrator.wait()
    assert wait_gone(kids, 2.0), [k for k in kids if alive(k)]
    # The log stays readable: finished if the physics server saw the orchestrator go in time,
    # else up to its last flush.
    log = read_log(log_path)
    assert log.topic("/truth/wet0/pose")


def test_wetbed_run_distributed_writes_report(tmp_path, report_validator):
    scenario = tmp_path / "small.toml"
    scenario.write_text(to_toml(SMALL))
    res = subprocess.run([sys.executable, "-m", "testbed", "run", str(scenario), "--speed", str(SPEED),
                          "--report", "r.json", "--log", "r.mcap"], capture_output=True, text=True,
                         cwd=tmp_path, timeout=300, check=False)
    assert res.returncode == 0, res.stderr
    doc = json.loads((tmp_path / "r.json").read_text())
    report_validator.validate(doc)
    assert doc["mode"] == "distributed" and doc["rounds"][0]["completed"]
