"""Spawning and supervision with real processes: process groups, no orphans, PDEATHSIG, exit_with_parent."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import HELPERS, ROOT, SLEEPER, alive, read_line, reap, start_child, wait_gone, wait_until

from testbed.transport.bus import ORCHESTRATOR, RECONNECT_GRACE_S, AliveSet, Bus
from testbed.transport.processes import PARENT_GONE_STATUS, Supervisor, spawn

# Every test here must leave no process behind, the ones it means to end least of all.
pytestmark = pytest.mark.usefixtures("no_leftover_processes")


def helper(script: str, *args: str) -> list[str]:
    return [sys.executable, str(HELPERS / script), *args]


def first_line(path: Path, timeout_s: float = 10.0) -> str:
    """The first line a child writes to its log file (a bounded poll: nothing signals a write to a file)."""
    assert wait_until(lambda: path.exists() and path.read_text().endswith("\n"), timeout_s), f"{path} stayed empty"
    return path.read_text().splitlines()[0]


def test_spawn_own_session_group_log_and_deathsig(tmp_path):
    probe = ("import ctypes, os\n"
             "sig = ctypes.c_int()\n"
             "ctypes.CDLL(None).prctl(2, ctypes.byref(sig), 0, 0, 0)  # PR_GET_PDEATHSIG\n"
             "print(os.getpgid(0), os.getsid(0), sig.value, flush=True)\n")
    log = tmp_path / "logs" / "probe.log"
    child = spawn([sys.executable, "-c", probe], "probe", log_path=log)
    assert child.wait(10.0) == 0
    assert child.popen.wait(timeout=1) == 0
    assert child.name == "probe" and child.returncode == 0 and not child.running()
    assert log.read_text().split() == [str(child.pid), str(child.pid), str(int(signal.SIGKILL))]


def test_spawn_in_this_session_keeps_its_own_group_and_writes_in_the_background(tmp_path):
    probe = ("import os, signal\n"
             "print(os.getpgid(0), os.getsid(0), signal.SIGTTOU in signal.pthread_sigmask(signal.SIG_BLOCK, []),"
             " flush=True)\n")
    log = tmp_path / "probe.log"
    child = spawn([sys.executable, "-c", probe], "probe", log_path=log, own_session=False)
    assert child.wait(10.0) == 0
    # Its own group (out of the terminal's Ctrl-C), our session; SIGTTOU blocked so `stty tostop`
    # cannot stop it for writing to the terminal from a background group.
    assert log.read_text().split() == [str(child.pid), str(os.getsid(0)), "True"]


def test_stop_all_ends_child_and_grandchild(tmp_path):
    with Supervisor(grace_s=1.0) as sup:
        child = sup.spawn(helper("parent.py", "family"), "family", log_path=tmp_path / "family.log", cwd=ROOT)
        [grandchild] = json.loads(first_line(tmp_path / "family.log"))
        assert alive(child.pid) and alive(grandchild)
        assert os.getpgid(grandchild) == child.pid
        assert sup.poll() == []
        statuses = sup.stop_all()
        # stop_all returns only once the whole group is gone, nothing to wait for here.
        assert not alive(child.pid) and not alive(grandchild)
    assert statuses == {"family": -signal.SIGTERM}


def test_stop_all_ends_a_grandchild_whose_parent_already_exited(tmp_path):
    with Supervisor(grace_s=1.0) as sup:
        child = sup.spawn(helper("parent.py", "family", "leave"), "family", log_path=tmp_path / "f.log", cwd=ROOT)
        assert child.wait(10.0) == 0
        [grandchild] = json.loads(first_line(tmp_path / "f.log"))
        assert alive(grandchild) and sup.poll() == [("family", 0)] and sup.running() == []
    assert not alive(grandchild)
    assert child.returncode == 0


def test_stop_all_kills_stubborn_and_stopped_children(tmp_path):
    sup = Supervisor(grace_s=0.3)
    with sup:
        stubborn = sup.spawn(helper("parent.py", "stubborn"), "stubborn", log_path=tmp_path / "s.log", cwd=ROOT)
        stopped = sup.spawn(SLEEPER, "stopped")
        first_line(tmp_path / "s.log")  # SIGTERM is ignored from here on
        os.kill(stopped.pid, signal.SIGSTOP)
        t0 = time.monotonic()
    elapsed = time.monotonic() - t0
    assert stubborn.returncode == -signal.SIGKILL
    assert stopped.returncode == -signal.SIGTERM  # SIGCONT after SIGTERM: a stopped child still ends on TERM
    assert 0.3 <= elapsed < 1.5
    assert not alive(stubborn.pid) and not alive(stopped.pid)


def test_supervisor_stops_children_on_exception_and_poll_reports_exits():
    with pytest.raises(ValueError), Supervisor() as sup:
        quick = sup.spawn([sys.executable, "-c", "raise SystemExit(7)"], "quick")
        slow = sup.spawn(SLEEPER, "slow")
        assert quick.wait(10.0) == 7
        assert not alive(quick.pid) and Path(f"/proc/{quick.pid}").exists()  # exited, pid still held
        assert sup.poll() == [("quick", 7)]
        assert [c.name for c in sup.running()] == ["slow"]
        raise ValueError("a fault in the round")
    assert not alive(slow.pid)
    assert sup.poll() == [("quick", 7), ("slow", -signal.SIGTERM)]


def test_children_exit_within_2s_after_sigkill_of_their_parent(tmp_path):
    parent = start_child(helper("parent.py", "orphans", str(tmp_path)))
    try:
        pids = json.loads(read_line(parent.stdout))
        assert all(alive(p) for p in pids)
        t0 = time.monotonic()
        parent.kill()
        assert wait_gone(pids, 5.0), f"children outlived their parent: {[p for p in pids if alive(p)]}"
        assert time.monotonic() - t0 < 2.0  # counted from the kill
    finally:
        reap(parent)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_or_ctrl_c_of_the_orchestrator_stops_its_children(sig, tmp_path):
    parent = start_child(helper("parent.py", "supervise", str(tmp_path)))
    try:
        pids = json.loads(read_line(parent.stdout))  # the stubborn child ignores SIGTERM by now
        os.kill(parent.pid, sig)
        statuses = json.loads(read_line(parent.stdout))
        assert parent.wait(timeout=5) == (143 if sig == signal.SIGTERM else -signal.SIGINT)
        assert [name for name, _ in statuses] == ["sleeper", "stubborn"]
        assert statuses[1][1] == -signal.SIGKILL
        assert not any(alive(p) for p in pids)
    finally:
        reap(parent)


def bus_child(*args: str) -> list[str]:
    return helper("bus_child.py", *args)


def test_exit_with_parent_when_the_token_goes():
    with Bus.router("ewp") as bus:
        alive_set = AliveSet(bus)
        token = bus.declare_alive("orch")
        other = bus.declare_alive("other")
        child = start_child(bus_child("watch-others", bus.listen[0], "ewp", "orch"))
        try:
            assert read_line(child.stdout) == "connected"
            assert read_line(child.stdout) == "up"
            # Once the router has the child's token it has the child's watch of the others (declared before).
            assert alive_set.wait_for(["kid"], 10.0) == set()
            other.undeclare()  # only its parent's token matters to the child
            assert read_line(child.stdout) == "gone other"  # the child has seen it go ...
            # ... and stays: the behaviour under test is this span of time, so wait it out.
            with pytest.raises(subprocess.TimeoutExpired):
                child.wait(timeout=0.3)
            t0 = time.monotonic()
            token.undeclare()
            assert child.wait(timeout=3) == PARENT_GONE_STATUS
            assert time.monotonic() - t0 < 1.0
        finally:
            reap(child)


def test_exit_with_parent_when_the_parent_never_appears():
    with Bus.router("ewp2") as bus:
        child = start_child(bus_child("watch-parent", bus.listen[0], "ewp2", "orch", "0.5"))
        try:
            assert read_line(child.stdout) == "connected"
            t0 = time.monotonic()  # the child waits 0.5 s from here for a token that never comes
            assert child.wait(timeout=5) == PARENT_GONE_STATUS
            assert time.monotonic() - t0 < 2.0  # 0.5 s, then closing (1 s at most)
        finally:
            reap(child)


def test_a_process_whose_work_fails_because_it_is_leaving_exits_with_the_leavings_status_quietly():
    # At 150 robots the physics server, leaving (its orchestrator starved past the grace), closed its
    # log under its own loop, which then raised: a traceback, "a bug in wetbed" and exit status 1.
    orchestrator = start_child(helper("parent.py", "router", "wpq"))
    worker = None
    try:
        [listen] = json.loads(read_line(orchestrator.stdout))
        worker = start_child(bus_child("work-parent", listen, "wpq", ORCHESTRATOR), stderr=subprocess.PIPE)
        assert read_line(worker.stdout) == "connected"
        assert read_line(worker.stdout) == "up"
        os.kill(orchestrator.pid, signal.SIGKILL)
        assert worker.wait(timeout=10) == PARENT_GONE_STATUS
        said = worker.stderr.read()
        assert "exiting: " in said and "Traceback" not in said, said
    finally:
        reap(*(p for p in (orchestrator, worker) if p is not None))


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGSTOP])
def test_hand_started_agent_exits_when_the_orchestrator_dies_or_hangs(sig):
    """An agent not spawned by the orchestrator (no PDEATHSIG) still leaves, through the liveliness token."""
    orchestrator = start_child(helper("parent.py", "router", "ewp3"))
    agent = None
    try:
        [listen] = json.loads(read_line(orchestrator.stdout))
        agent = start_child(bus_child("watch-parent", listen, "ewp3", ORCHESTRATOR))
        assert read_line(agent.stdout) == "connected"
        assert read_line(agent.stdout) == "up"  # it has seen the orchestrator's token
        t0 = time.monotonic()
        os.kill(orchestrator.pid, sig)
        assert agent.wait(timeout=5 + RECONNECT_GRACE_S) == PARENT_GONE_STATUS
        took = time.monotonic() - t0
        # SIGKILL closes the socket at once and the router then refuses connections; a hung router is
        # noticed when its 1 s lease runs out and it has not come back within the grace period (a
        # starved one would have).
        if sig == signal.SIGKILL:
            assert took < 1.0
        else:
            assert RECONNECT_GRACE_S < took < 2.5 + RECONNECT_GRACE_S
    finally:
        reap(*(p for p in (orchestrator, agent) if p is not None))

