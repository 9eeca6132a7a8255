"""Dead against starved: a robot process killed, stopped past its lease, or stopped for good, mid-round;
an orchestrator stopped past its lease.

Real processes, real Zenoh on loopback. The test joins the running round as one more client of its
router (its endpoint and run name are on every child's command line, as `ps` shows them) to learn when
the round runs (the robot's first command) and when a stopped robot's lease has run out (its token goes).
"""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import HELPERS, alive, read_line, reap, small_scenario, start_child, wait_gone, wait_until

from planner.schemes import plan_scheme
from testbed.config.scenario import scenario_from_dict, to_toml
from testbed.log.reader import read_log
from testbed.runners.distributed import MAX_ROBOT_LAG_S, MIN_SLEEP_S, PHYSICS
from testbed.runners.orchestrator import run_distributed
from testbed.transport.bus import ORCHESTRATOR, RECONNECT_GRACE_S, AliveSet, Bus

SMALL = small_scenario("small-liveness", seed=4)
SPEED = 20.0
FIND_S = 60.0  # processes start slowly on a loaded machine: numpy, scipy and Zenoh in each

pytestmark = pytest.mark.usefixtures("no_leftover_processes")


@pytest.fixture(scope="module")
def small():
    return scenario_from_dict(SMALL, file="small-liveness.toml")


@pytest.fixture(scope="module")
def plan(small):
    return plan_scheme("joint", small.problem())


def helper(name: str, *args: str) -> list[str]:
    """The command line of one of the tests' helper programs."""
    return [sys.executable, str(HELPERS / name), *args]


def robot_process(robot_id: str) -> tuple[int, str, str] | None:
    """The pid, router endpoint and run of this test's robot process `robot_id`, from its command line."""
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            # A robot the zygote forked shows its command line as one string (setproctitle).
            argv = Path(f"/proc/{entry}/cmdline").read_bytes().decode().replace("\0", " ").split()
        except OSError:
            continue
        try:
            if "agent" in argv and argv[argv.index("--id") + 1] == robot_id \
                    and os.getpid() in (parent_of(int(entry)), parent_of(parent_of(int(entry)) or 0)):
                # this test's (forked by its round's zygote), not another run's
                return int(entry), argv[argv.index("--connect") + 1], argv[argv.index("--run") + 1]
        except (ValueError, IndexError):  # a title caught while setproctitle writes it: not yet whole
            continue
    return None


def parent_of(pid: int) -> int | None:
    """A process's parent pid, from /proc."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return int(stat[stat.rindex(")") + 2:].split()[1])


def mid_round(robot_id: str, act: Callable[[int, AliveSet, dict], None]) -> tuple[threading.Thread, dict]:
    """On a thread: once robot `robot_id` acts in the round (a command of its own applied by the world),
    `act(pid, alive, outcome)` (alive: the round's tokens; outcome: what the test reads afterwards)."""
    outcome: dict = {}

    def run() -> None:
        try:
            found = wait_until(lambda: robot_process(robot_id), FIND_S, interval_s=0.05)
            assert found, f"{robot_id} never started"
            pid, connect, run_name = found
            outcome["pid"] = pid
            with Bus.client(run_name, connect) as bus:
                alive_set = AliveSet(bus)
                arrivals: list[float] = []
                applied = threading.Condition()
                world = {"sim_s": -1.0}

                def on_command(topic: str, msg: dict) -> None:
                    if not msg["lost"]:  # a lost command is never applied (nor logged)
                        with applied:
                            arrivals.append(msg["sent_sim_s"] + msg["latency_s"])
                            applied.notify_all()

                def on_clock(topic: str, msg: dict) -> None:
                    with applied:
                        world["sim_s"] = msg["sim_s"]
                        applied.notify_all()

                bus.subscribe(f"/robots/{robot_id}/cmd_vel", on_command)
                bus.subscribe("/clock", on_clock)
                # The world applies a command once its time passes the command's arrival; a world held
                # for another robot may not get there for a while, so wait for it, not for the send.
                with applied:
                    assert applied.wait_for(lambda: arrivals and world["sim_s"] > arrivals[0] + 0.05, FIND_S), \
                        f"{robot_id} never commanded, or the world never applied it"
                act(pid, alive_set, outcome)
        except BaseException as exc:  # noqa: BLE001 -- raised again by the test after the round
            outcome["error"] = exc

    thread = threading.Thread(target=run)
    thread.start()
    return thread, outcome


def finish(thread: threading.Thread, outcome: dict) -> None:
    """Join the acting thread and raise what went wrong on it."""
    thread.join()
    if "error" in outcome:
        raise outcome["error"]


def test_a_killed_robot_is_reported_dead_with_its_exit_status(small, plan, tmp_path):
    def kill(pid: int, _alive: AliveSet, outcome: dict) -> None:
        os.kill(pid, signal.SIGKILL)
        outcome["t"] = time.monotonic()

    thread, outcome = mid_round("wet0", kill)
    record = run_distributed(small, plan, seed=small.seed, log_path=str(tmp_path / "k.mcap"), speed=SPEED)
    ended = time.monotonic()
    finish(thread, outcome)
    assert not record.completed
    assert record.fault.startswith(f"wet0 (pid {outcome['pid']}) died (exit status -9: SIGKILL)"), record.fault
    assert ended - outcome["t"] < 2.5  # a death is told at once: the grace is for processes that still run
    assert not any(alive(p) for _, p in record.processes[1:])


def test_a_robot_stopped_past_its_lease_but_not_its_grace_goes_on_and_the_round_completes(small, plan, tmp_path):
    def stop_until_its_lease_runs_out(pid: int, alive_set: AliveSet, outcome: dict) -> None:
        os.kill(pid, signal.SIGSTOP)
        outcome["stopped"] = time.monotonic()
        try:
            # The router dropped it: its lease ran out, as it does for a process starved of CPU.
            outcome["lost"] = "wet0" in alive_set.wait_lost(RECONNECT_GRACE_S, ["wet0"])
        finally:
            os.kill(pid, signal.SIGCONT)
            outcome["resumed"] = time.monotonic()
        outcome["returned"] = alive_set.wait_returned("wet0", RECONNECT_GRACE_S)

    thread, outcome = mid_round("wet0", stop_until_its_lease_runs_out)
    record = run_distributed(small, plan, seed=small.seed, log_path=str(tmp_path / "s.mcap"), speed=SPEED)
    finish(thread, outcome)
    assert outcome["lost"], "wet0's lease never ran out"
    # Stopped about a lease (the router's last keep-alive from it came a moment before the stop).
    assert 0.5 < outcome["resumed"] - outcome["stopped"] < RECONNECT_GRACE_S
    assert outcome["returned"], "wet0's token did not come back"
    assert record.completed, record.fault
    assert record.fault is None and all(record.satisfied)


def test_a_robot_stopped_past_its_grace_is_reported_unresponsive(small, plan, tmp_path):
    def stop(pid: int, _alive: AliveSet, outcome: dict) -> None:
        os.kill(pid, signal.SIGSTOP)
        outcome["t"] = time.monotonic()

    log = tmp_path / "u.mcap"
    thread, outcome = mid_round("nc1", stop)
    record = run_distributed(small, plan, seed=small.seed, log_path=str(log), speed=SPEED)
    ended = time.monotonic()
    finish(thread, outcome)
    assert not record.completed
    assert record.fault.startswith(f"nc1 (pid {outcome['pid']}) was unresponsive for "), record.fault
    assert record.fault.endswith("s (stopped: process alive, lease lost)"), record.fault
    # Its lease (1 s), then the grace, then a little slack for a busy machine.
    assert RECONNECT_GRACE_S < ended - outcome["t"] < RECONNECT_GRACE_S + 4.0
    assert not any(alive(p) for _, p in record.processes[1:])  # the stopped robot was ended too
    # The world waited for the stopped robot: it ran on no further than MAX_ROBOT_LAG_S (and a latency)
    # past nc1's last command.
    readable = read_log(log)
    last_command = readable.topic("/robots/nc1/cmd_vel")[-1][0]
    assert readable.poses("wet0")[-1, 0] - last_command < MAX_ROBOT_LAG_S + 0.25


def test_a_child_whose_orchestrator_stops_past_its_lease_but_not_its_grace_stays():
    # The start-up failure of 41-process rounds: the orchestrator, starved of CPU, sends no keep-alive
    # for a lease; its children used to take the lost token for its death and exit with status 3.
    orchestrator = start_child(helper("parent.py", "router", "stalled"))
    child = None
    try:
        [listen] = json.loads(read_line(orchestrator.stdout))
        child = start_child(helper("bus_child.py", "watch-parent", listen, "stalled", ORCHESTRATOR))
        assert read_line(child.stdout) == "connected"
        assert read_line(child.stdout) == "up"  # it has seen the orchestrator's token
        with Bus.client("stalled", listen) as bus:
            alive_set = AliveSet(bus)
            assert alive_set.wait_for(["kid", ORCHESTRATOR], 10.0) == set()
            os.kill(orchestrator.pid, signal.SIGSTOP)
            try:
                # This client's lease of the stopped router runs out as the child's does.
                assert ORCHESTRATOR in alive_set.wait_lost(RECONNECT_GRACE_S, [ORCHESTRATOR])
            finally:
                os.kill(orchestrator.pid, signal.SIGCONT)
            assert alive_set.wait_returned("kid", RECONNECT_GRACE_S), "the child did not reconnect"
        # ... and stays: the behaviour under test is this span of time, so wait it out.
        with pytest.raises(subprocess.TimeoutExpired):
            child.wait(timeout=1.0)
    finally:
        reap(*(p for p in (orchestrator, child) if p is not None))


def test_a_round_whose_orchestrator_stops_past_its_lease_at_start_up_still_completes(tmp_path):
    scenario = tmp_path / "small.toml"
    scenario.write_text(to_toml(SMALL))
    orchestrator = subprocess.Popen([sys.executable, "-m", "testbed", "run", str(scenario), "--speed", str(SPEED),
                                     "--report", "r.json"], cwd=tmp_path, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.PIPE, text=True)
    try:
        found = wait_until(lambda: physics_of(orchestrator.pid), FIND_S, interval_s=0.05)
        assert found, "the physics server never started"
        connect, run = found
        with Bus.client(run, connect) as bus:
            alive_set = AliveSet(bus)
            assert alive_set.wait_for([PHYSICS], FIND_S) == set()  # it has seen the orchestrator's token
            os.kill(orchestrator.pid, signal.SIGSTOP)
            try:
                assert ORCHESTRATOR in alive_set.wait_lost(RECONNECT_GRACE_S, [ORCHESTRATOR])
            finally:
                os.kill(orchestrator.pid, signal.SIGCONT)
        _, stderr = orchestrator.communicate(timeout=300)
    finally:
        if orchestrator.poll() is None:
            os.kill(orchestrator.pid, signal.SIGCONT)
            orchestrator.kill()
            orchestrator.wait()
    assert orchestrator.returncode == 0, stderr
    assert json.loads((tmp_path / "r.json").read_text())["rounds"][0]["completed"]


def physics_of(pid: int) -> tuple[str, str] | None:
    """The router endpoint and run on the command line of the physics server `pid` started, once it runs."""
    for entry in os.listdir("/proc"):
        if entry.isdigit() and parent_of(int(entry)) == pid:
            try:
                argv = Path(f"/proc/{entry}/cmdline").read_bytes().decode().split("\0")
            except OSError:
                continue
            if "physics" in argv and "--run" in argv:
                return argv[argv.index("--connect") + 1], argv[argv.index("--run") + 1]
    return None


def test_the_start_goes_again_until_the_world_clock_shows_it_was_heard(monkeypatch):
    from testbed.runners import orchestrator

    class Publisher:
        def __init__(self):
            self.sent = []

        def publish(self, topic, msg):
            self.sent.append(topic)

    monkeypatch.setattr(orchestrator, "START_REPEAT_S", 0.0)
    bus = Publisher()
    starter = orchestrator._Starter(bus, {"processes": []})
    starter.poll(False)  # no /clock yet: lost, perhaps, with a link that went down
    assert bus.sent == ["/ctl/start", "/ctl/start"]
    starter.poll(True)
    starter.poll(False)
    assert bus.sent == ["/ctl/start", "/ctl/start"]


ARMED_CHILD = ("from testbed.transport.processes import die_with_parent; import time; die_with_parent(); "
               "print('armed', flush=True); time.sleep(60)")
ARMING_PARENT = f"""
import sys, time
from testbed.transport.processes import spawn
child = spawn([sys.executable, "-c", {ARMED_CHILD!r}], "armed", arms_deathsig=True, own_session=False)
print(child.pid, flush=True)
time.sleep(60)
"""


def test_a_child_that_arms_its_own_death_signal_dies_with_its_parent():
    # Spawned without code of ours between fork and exec (so with vfork), it arms PR_SET_PDEATHSIG itself.
    parent = start_child([sys.executable, "-c", ARMING_PARENT])
    try:
        child = int(read_line(parent.stdout))
        assert read_line(parent.stdout) == "armed"
        os.kill(parent.pid, signal.SIGKILL)
        assert wait_gone([child], 2.0)
    finally:
        reap(parent)


def test_a_world_held_for_a_robot_tells_its_clock_again_while_it_waits(tmp_path):
    # A robot whose link was lost and re-opened lost the last /clock messages; it ticks only on a fresh
    # one, and the world waits for its command: without the repeats, both would wait for good.
    from test_loops import SMALL as LOOPS
    from test_loops import Served

    from planner.plan import plan_to_json
    from testbed.runners.physics_server import CLOCK_REPEAT_S

    small = scenario_from_dict(LOOPS, file="small-loops.toml")
    served = Served(small, plan_to_json(plan_scheme("visit-each", small.problem()), small.name),
                    tmp_path / "held.mcap")
    try:
        served.run_until(0.1)
        served.command("nc0", sent=0.1, latency=0.0)
        held = []

        def nc0_silent_for_a_wall_second():
            if served.wall.sleeps[-1] == MIN_SLEEP_S:  # the gate's wait
                held.append(served.t)
                if len(held) * MIN_SLEEP_S >= 1.0:
                    served.command("nc0", sent=served.t, latency=0.0)

        before = len(served.bus.sent("/clock"))
        served.wall.on_sleep = nc0_silent_for_a_wall_second
        served.run_until(0.1 + MAX_ROBOT_LAG_S + 0.05)
        told = [m["sim_s"] for _, m in served.bus.sent("/clock")[before:] if m["sim_s"] == held[0]]
        assert len(set(held)) == 1
        # The held time once as it was reached, then again every CLOCK_REPEAT_S of the wall second.
        assert round(1.0 / CLOCK_REPEAT_S) <= len(told) <= round(1.0 / CLOCK_REPEAT_S) + 2
    finally:
        served.close()
