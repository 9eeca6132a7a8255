"""The loops of distributed mode, one step at a time: PhysicsServer (real PyBullet, real MCAP log) and
RobotProcess against an in-memory bus, on a wall clock the test moves."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable

import pytest
from conftest import small_scenario

from planner.plan import plan_to_json
from planner.schemes import plan_scheme
from testbed.config.scenario import scenario_from_dict
from testbed.log.messages import AgentEventMessage, CmdVel, Envelope, Estimate, UwbFix
from testbed.log.reader import read_log
from testbed.runners.distributed import (
    CLOCK_AHEAD_S,
    CLOCK_HZ,
    CLOCK_STALE_S,
    ESTIMATE_EVERY_TICKS,
    MAX_ROBOT_LAG_S,
    MAX_SLEEP_S,
    MIN_SLEEP_S,
    robot_clock,
)
from testbed.runners.regions import cell_of, cell_topic
from testbed.runners.robot_process import RobotProcess, SimClock
from testbed.transport import wire
from testbed.transport.bus import decode, encode

SMALL = small_scenario("small-loops", seed=4)


# --- an in-memory bus and a wall clock the test moves ------------------------------------------------


def matches(pattern: str, topic: str) -> bool:
    """Whether a Zenoh-style pattern (`*` one chunk, `**` any number) matches a topic."""
    def match(p: list[str], t: list[str]) -> bool:
        if not p:
            return not t
        if p[0] == "**":
            return any(match(p[1:], t[k:]) for k in range(len(t) + 1))
        return bool(t) and (p[0] == "*" or p[0] == t[0]) and match(p[1:], t[1:])

    return match(pattern.strip("/").split("/"), topic.strip("/").split("/"))


class MemoryMailbox:
    """A mailbox of the in-memory bus."""

    def __init__(self, pattern: str) -> None:
        self.pattern = pattern
        self.queue: list[tuple[str, dict]] = []

    def drain(self, limit: int = 100_000) -> list[tuple[str, dict]]:
        out, self.queue = self.queue[:limit], self.queue[limit:]
        return out


class MemoryBus:
    """Bus's methods in one process: a publish reaches every matching subscriber and mailbox at once,
    each its own copy through the wire's JSON codec; every message published is kept, in order."""

    def __init__(self, on_alive: Callable[[str], None] | None = None) -> None:
        self.subscribers: list[tuple[str, Callable[[str, dict], None]]] = []
        self.boxes: list[MemoryMailbox] = []
        self.alive: list[str] = []
        self.queryables: dict[str, Callable[[str, dict | None], dict | None]] = {}
        self.published: list[tuple[str, dict]] = []
        self.on_alive = on_alive

    def publish(self, topic: str, msg: dict) -> None:
        data = encode(msg)
        self.published.append((topic, decode(data)))
        for box in self.boxes:
            if matches(box.pattern, topic):
                box.queue.append((topic, decode(data)))
        for pattern, callback in list(self.subscribers):
            if matches(pattern, topic):
                callback(topic, decode(data))

    def subscribe(self, topic: str, callback: Callable[[str, dict], None]) -> object:
        self.subscribers.append((topic, callback))
        return callback

    def mailbox(self, topic: str) -> MemoryMailbox:
        box = MemoryMailbox(topic)
        self.boxes.append(box)
        return box

    def close_mailbox(self, box: MemoryMailbox) -> None:
        self.boxes.remove(box)

    def declare_alive(self, name: str) -> object:
        self.alive.append(name)
        if self.on_alive is not None:
            self.on_alive(name)
        return name

    def queryable(self, path: str, handler: Callable[[str, dict | None], dict | None]) -> object:
        self.queryables[path] = handler
        return handler

    def sent(self, pattern: str) -> list[tuple[str, dict]]:
        """Every message published on topics matching `pattern`, in order."""
        return [(t, m) for t, m in self.published if matches(pattern, t)]


class FakeWall:
    """A monotonic clock that moves only when someone sleeps on it; `on_sleep` runs after each sleep."""

    def __init__(self) -> None:
        self.now = 100.0
        self.sleeps: list[float] = []
        self.on_sleep: Callable[[], None] | None = None

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        assert seconds >= 0.0
        self.sleeps.append(seconds)
        # A real sleep takes a little time however short it is asked to be (a loop sleeping to a tick
        # a rounding error away moves on), and this clock's floats would not see a shorter one.
        self.now += max(seconds, 1e-6)
        if self.on_sleep is not None:
            self.on_sleep()


def test_the_memory_bus_matches_like_zenoh():
    assert matches("/robots/*/cmd_vel", "/robots/nc0/cmd_vel")
    assert not matches("/robots/*/cmd_vel", "/robots/nc0/uwb")
    assert matches("/near/1_2/*", "/near/1_2/nc3") and not matches("/near/1_2/*", "/near/1_3/nc3")
    assert matches("/**", "/a/b/c") and matches("/clock", "/clock") and not matches("/clock", "/clock/x")


# --- SimClock ------------------------------------------------------------------------------------------


def test_the_sim_clock_extrapolates_at_most_clock_ahead_and_never_asks_to_spin():
    wall = FakeWall()
    clock = SimClock(wall)
    assert clock.now() is None and clock.wall_until(1.0) == MAX_SLEEP_S
    clock.heard(10.0, 2.0)
    assert clock.now() == 10.0
    wall.now += 0.02
    assert clock.now() == pytest.approx(10.04)
    # Within reach of extrapolation: the wall time it takes at the world's speed.
    assert clock.wall_until(10.1) == pytest.approx(0.03)
    assert clock.wall_until(9.0) == 0.0
    # Extrapolation stops CLOCK_AHEAD_S past the last /clock, however long nothing is heard.
    wall.now += 10.0
    assert clock.now() == pytest.approx(10.0 + CLOCK_AHEAD_S)
    wall.now -= 10.0
    # Beyond it (a world that stalls, or a tick far ahead): wait for the next /clock, never 0.
    assert clock.wall_until(10.0 + 2 * CLOCK_AHEAD_S) == pytest.approx(1.0 / (CLOCK_HZ * 2.0) - 0.02)
    wall.now += 1.0
    assert clock.wall_until(10.0 + 2 * CLOCK_AHEAD_S) == MIN_SLEEP_S
    # Heard nothing for longer than CLOCK_STALE_S: simulated time stands where extrapolation stopped.
    assert clock.now() == pytest.approx(10.0 + min(CLOCK_STALE_S * 2.0, CLOCK_AHEAD_S))
    assert clock.wall_until(10.2) == 0.0  # reached, as far as it can tell: tick now
    # A new /clock starts extrapolation again from it.
    clock.heard(12.0, 1.0)
    wall.now += 0.1
    assert clock.now() == pytest.approx(12.1)


# --- the physics server --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small():
    return scenario_from_dict(SMALL, file="small-loops.toml")


@pytest.fixture(scope="module")
def plan(small):
    return plan_to_json(plan_scheme("visit-each", small.problem()), small.name)


def config_of(small, plan, log=None, speed=1.0):
    return {"scenario": small.text, "scenario_file": "small-loops.toml", "plan": plan, "seed": small.seed,
            "round": 1, "speed": speed, "log": log, "run_meta": {"run": "loops"}}


class Served:
    """A PhysicsServer on a memory bus and a fake wall clock, started as the orchestrator would."""

    def __init__(self, small, plan, log_path):
        from testbed.runners.physics_server import PhysicsServer, open_round

        self.config = config_of(small, plan, str(log_path))
        self.physics = open_round(small, self.config)
        self.wall = FakeWall()
        self.bus = MemoryBus()
        self.server = PhysicsServer(self.bus, small, self.physics, self.config, monotonic=self.wall,
                                    sleep=self.wall.sleep)
        self.server._initialize()
        assert self.bus.alive == ["physics"]
        self.bus.publish("/ctl/start", {"processes": [{"name": "orchestrator", "pid": 1}]})
        self.server._wait_for_start()

    @property
    def t(self) -> float:
        return self.physics.world.time_s

    def command(self, robot_id, sent, latency, lost=False, v=0.2, omega=0.0):
        msg = CmdVel(stamp_local_s=sent + 0.5, v_mps=v, omega_rps=omega)
        self.bus.publish(CmdVel.topic(robot_id), Envelope(msg, sent, latency, lost).to_json())

    def run_until(self, t_s):
        while self.t < t_s - 1e-9:
            assert self.server.step() is None

    def close(self):
        self.physics.close()


@pytest.fixture
def served(small, plan, tmp_path):
    s = Served(small, plan, tmp_path / "served.mcap")
    yield s
    s.close()


def test_the_server_applies_a_command_at_its_emulated_arrival_and_not_before(served, tmp_path):
    served.run_until(0.2)
    served.command("nc0", sent=0.2, latency=0.1)
    served.run_until(0.35)
    record = served.physics.finish(True)
    assert record.completed
    applied = read_log(tmp_path / "served.mcap").typed(CmdVel.topic("nc0"), CmdVel)
    assert len(applied) == 1
    t, msg = applied[0]
    # Applied at the first physics step at or after 0.3 s, with the robot's own stamp and command.
    assert 0.3 <= t < 0.3 + 1.5 / served.physics.world.physics_hz
    assert msg == CmdVel(0.7, 0.2, 0.0)


def test_a_lost_command_is_not_applied_but_counts_for_the_lag_gate(served, tmp_path):
    step = 1.0 / served.physics.world.physics_hz
    served.run_until(0.1)
    served.command("nc0", sent=0.1, latency=0.01, lost=True)
    served.run_until(0.3)
    assert served.server.last_sent == {"nc0": 0.1}
    stalled = []

    def heard_again_after_five_waits():
        if served.wall.sleeps[-1] == MIN_SLEEP_S:  # the gate's wait (pacing sleeps are longer)
            stalled.append(served.t)
            if len(stalled) == 5:
                served.command("nc0", sent=served.t, latency=0.01)

    served.wall.on_sleep = heard_again_after_five_waits
    served.run_until(1.0)
    # The world stood still just past MAX_ROBOT_LAG_S after the lost command, until nc0 was heard again.
    assert len(stalled) == 5 and len(set(stalled)) == 1
    assert 0.1 + MAX_ROBOT_LAG_S < stalled[0] <= 0.1 + MAX_ROBOT_LAG_S + 1.5 * step
    served.physics.finish(True)
    applied = read_log(tmp_path / "served.mcap").typed(CmdVel.topic("nc0"), CmdVel)
    assert len(applied) == 1  # the second command only
    assert stalled[0] + 0.01 <= applied[0][0] < stalled[0] + 0.01 + 1.5 * step


def test_a_command_heard_while_the_world_holds_is_applied_and_logged_even_if_the_round_then_stops(served, tmp_path):
    served.run_until(0.1)
    served.command("nc1", sent=0.1, latency=0.01)
    served.run_until(0.2)
    served.command("nc0", sent=0.2, latency=0.01)
    waits = []

    def late_command_then_stop():
        # nc1 is silent past the lag: the world holds. nc0's command sent at 0.55 comes in late (the
        # world is already past its arrival); then the orchestrator stops the round.
        if served.wall.sleeps[-1] == MIN_SLEEP_S:
            waits.append(served.t)
            if len(waits) == 3:
                served.command("nc0", sent=0.55, latency=0.01, v=0.1)
            if len(waits) == 6:
                served.bus.publish("/ctl/stop", {"fault": "nc1 was unresponsive"})

    served.wall.on_sleep = late_command_then_stop
    while (record := served.server.step()) is None:
        assert served.t < 2.0
    assert not record.completed and len(set(waits)) == 1
    applied = read_log(tmp_path / "served.mcap").typed(CmdVel.topic("nc0"), CmdVel)
    assert [round(m.v_mps, 3) for _, m in applied] == [0.2, 0.1]
    assert applied[-1][0] == pytest.approx(waits[0])


def test_the_server_waits_for_a_lagging_robot_and_not_for_a_silent_one(served):
    hz = served.physics.world.physics_hz
    served.run_until(0.5)
    assert not [s for s in served.wall.sleeps if s == MIN_SLEEP_S]  # no robot commanded yet: no gate
    served.command("nc0", sent=0.5, latency=0.0)
    served.command("nc1", sent=0.5, latency=0.0)
    stalled_at = []

    def nc0_keeps_up():
        # nc0 commands as it goes; nc1 has stopped. While stalled, the world does not move.
        if served.wall.sleeps[-1] == MIN_SLEEP_S:
            stalled_at.append(served.t)
            if len(stalled_at) % 20 == 0:
                served.command("nc1", sent=served.t, latency=0.0)
        elif served.t - served.server.last_sent["nc0"] >= 0.1:
            served.command("nc0", sent=served.t, latency=0.0)

    served.wall.on_sleep = nc0_keeps_up
    served.run_until(1.5)
    assert len(stalled_at) >= 20 and len(set(stalled_at[:20])) == 1
    assert 0.5 + MAX_ROBOT_LAG_S < stalled_at[0] <= 0.5 + MAX_ROBOT_LAG_S + 1.5 / hz


def test_the_server_paces_the_world_and_publishes_clock_and_fixes(served, small):
    served.run_until(1.0)
    # At speed 1 the world is never ahead of the wall clock by more than the pacing slack.
    assert served.wall.now - 100.0 == pytest.approx(1.0, abs=0.01)
    clocks = [m for _, m in served.bus.sent("/clock")]
    assert len(clocks) == pytest.approx(CLOCK_HZ * 1.0, abs=1)
    assert all(m["speed"] == pytest.approx(1.0, abs=0.05) for m in clocks[2:])
    fixes = [Envelope.from_json(m, UwbFix) for _, m in served.bus.sent("/robots/nc1/uwb")]
    assert len(fixes) >= 0.6 * small.uwb.rate_hz
    nc1 = robot_clock(small, small.seed, "nc1")
    for envelope in fixes:
        assert not envelope.lost and envelope.latency_s >= small.network.latency_ms * 1e-3
        # Stamped on the robot's own clock, with a compass heading.
        assert envelope.msg.stamp_local_s == pytest.approx(nc1.local(envelope.sent_sim_s))
        assert envelope.msg.yaw_rad is not None


def test_the_round_ends_when_the_wet_robot_is_home_or_on_stop(served, small, plan, tmp_path):
    served.run_until(0.2)
    served.bus.publish("/robots/wet0/events", AgentEventMessage("arrive", 0, "", 0.2).to_json())
    served.bus.publish("/robots/nc0/estimate", Envelope(Estimate(0.2, 1.0, 1.0, 0.0, 0.0, 0.0,
                                                                 ((0.01, 0.0), (0.0, 0.01))), 0.2, 0.0).to_json())
    assert served.server.step() is None
    served.bus.publish("/robots/wet0/events", AgentEventMessage("arrive", None, "", 0.3).to_json())
    record = served.server.step()
    assert record is not None and record.completed
    assert [e.kind for e in record.events] == ["start", "arrive", "arrive", "end"]
    log = read_log(tmp_path / "served.mcap")
    assert [m for _, m in log.typed(Estimate.topic("nc0"), Estimate)] == [
        Estimate(0.2, 1.0, 1.0, 0.0, 0.0, 0.0, ((0.01, 0.0), (0.0, 0.01)))]

    stopped = Served(small, plan, tmp_path / "stopped.mcap")
    try:
        stopped.run_until(0.1)
        stopped.bus.publish("/ctl/stop", {"fault": "nc1 (pid 7) exited"})
        record = stopped.server.step()
        assert record is not None and not record.completed and record.fault == "nc1 (pid 7) exited"
    finally:
        stopped.close()


# --- a robot's process ---------------------------------------------------------------------------------


class Driven:
    """A RobotProcess on a memory bus and a fake wall clock, fed /clock and fixes as a server would."""

    def __init__(self, small, plan, robot_id, speed=1.0):
        self.small = small
        self.wall = FakeWall()
        self.bus = MemoryBus()
        self.robot = RobotProcess(self.bus, small, config_of(small, plan, speed=speed), robot_id,
                                  monotonic=self.wall, wait=self.wall.sleep)
        self.robot._initialize()
        self.id = robot_id
        self.speed = speed
        self.clock = robot_clock(small, small.seed, robot_id)
        self.start = self.wall.now
        self.next_clock = 0.0
        self.next_fix = 0.0
        self.fixes = True
        self.wall.on_sleep = self.feed

    @property
    def sim(self) -> float:
        return (self.wall.now - self.start) * self.speed

    def feed(self):
        while self.sim >= self.next_clock:
            self.bus.publish("/clock", {"sim_s": self.next_clock, "speed": self.speed})
            self.next_clock += 1.0 / CLOCK_HZ
        while self.fixes and self.sim >= self.next_fix:
            t = self.next_fix
            fix = UwbFix(self.clock.local(t), 2.0 + 0.1 * t, 1.0, False, 0.25)
            self.bus.publish(UwbFix.topic(self.id), Envelope(fix, t, 0.01).to_json())
            self.next_fix += 0.1

    def run_for(self, wall_s):
        end = self.wall.now + wall_s
        while self.wall.now < end:
            self.robot.step()


def test_the_robot_filters_its_fixes_and_commands_every_due_tick_on_its_own_clock(small, plan):
    driven = Driven(small, plan, "nc0")
    driven.feed()
    driven.run_for(3.0)
    commands = [Envelope.from_json(m, CmdVel) for _, m in driven.bus.sent("/robots/nc0/cmd_vel")]
    ticks = driven.robot.timer.ticks
    # A command each tick from the first one after the first fix arrived (at 0.01 s), and no other.
    assert ticks == pytest.approx(3.0 * small.testbed.control_hz, abs=1)
    assert ticks - 1 <= len(commands) <= ticks
    for envelope in commands:
        # Stamped on the robot's own clock at the simulated time it sent the command.
        assert envelope.msg.stamp_local_s == pytest.approx(driven.clock.local(envelope.sent_sim_s))
        assert envelope.latency_s >= small.network.latency_ms * 1e-3
    sent = [e.sent_sim_s for e in commands]
    assert sent == sorted(sent) and sent[-1] > 2.8
    # The filter follows the fixes (x = 2 + 0.1 t, y = 1), the heading is the compass's carried on.
    x, y = driven.robot.estimator.position
    assert x == pytest.approx(2.0 + 0.1 * 2.9, abs=0.1) and y == pytest.approx(1.0, abs=0.05)
    # Its estimate goes to the log topic and to its cell's topic for the robots near it, every
    # ESTIMATE_EVERY_TICKS ticks unless the network drops it.
    logged = [Envelope.from_json(m, Estimate) for _, m in driven.bus.sent("/robots/nc0/estimate")]
    near = [Envelope.from_json(m, Estimate) for _, m in driven.bus.sent(cell_topic(cell_of(2.2, 1.0), "nc0"))]
    assert logged == near
    assert 0.8 * len(commands) / ESTIMATE_EVERY_TICKS <= len(logged) <= len(commands) / ESTIMATE_EVERY_TICKS + 1
    assert not driven.bus.sent("/robots/nc0/events")


def test_the_robot_hears_only_others_near_it_and_forgets_them_when_silent(small, plan):
    driven = Driven(small, plan, "nc0")
    driven.feed()
    driven.run_for(0.5)
    near = cell_topic(cell_of(2.5, 1.5), "nc1")
    estimate = Estimate(0.0, 2.5, 1.5, 0.1, 0.0, 0.0, ((0.04, 0.0), (0.0, 0.01)))
    driven.bus.publish(near, Envelope(estimate, driven.sim, 0.02).to_json())
    driven.bus.publish(cell_topic((40, 40), "nc2"), Envelope(estimate, driven.sim, 0.02).to_json())
    driven.run_for(0.2)
    assert set(driven.robot.latest) == {"nc1"}
    t0, x, y, vx, vy, sigma = driven.robot.latest["nc1"]
    assert (x, y, vx, vy) == (2.5, 1.5, 0.1, 0.0) and sigma == pytest.approx(0.2)
    driven.run_for(1.5)
    assert driven.robot.latest == {}  # silent for NEIGHBOUR_STALE_S: no longer extrapolated


def test_a_malformed_message_is_dropped_and_counted_and_the_robot_carries_on(small, plan, capsys):
    wire.dropped.clear()
    driven = Driven(small, plan, "wet0")
    driven.feed()
    driven.run_for(0.5)
    # A bare /clock message where an envelope belongs, and an envelope on /clock (both seen as the
    # transport's mistakes, never as this code's): each is dropped, and the robot goes on commanding.
    driven.bus.publish("/robots/wet0/proximity", {"sim_s": 0.5, "speed": 1.0})
    driven.bus.publish("/clock", Envelope(UwbFix(0.0, 1.0, 1.0, False, 0.0), 0.5, 0.01).to_json())
    driven.bus.publish(UwbFix.topic("wet0"), {"msg": {"x": 1}})
    before = len(driven.bus.sent("/robots/wet0/cmd_vel"))
    driven.run_for(1.0)
    assert dict(wire.dropped) == {"/robots/wet0/proximity": 1, "/clock": 1, "/robots/wet0/uwb": 1}
    assert len(driven.bus.sent("/robots/wet0/cmd_vel")) >= before + 0.9 * small.testbed.control_hz
    said = capsys.readouterr().err.splitlines()
    assert len(said) == 3
    assert any(line.startswith("wetbed: dropped a malformed message on /robots/wet0/proximity (KeyError: 'msg')")
               for line in said), said


def test_without_fixes_the_robot_ticks_but_sends_nothing_and_stops_on_stop(small, plan):
    driven = Driven(small, plan, "wet0")
    driven.fixes = False
    driven.feed()
    driven.run_for(1.0)
    assert driven.robot.timer.ticks >= 9
    assert not driven.bus.sent("/robots/wet0/**")
    driven.wall.on_sleep = None
    driven.bus.publish("/ctl/stop", {"fault": "round over"})
    driven.robot.run()  # returns at once
    assert driven.robot.stopped.is_set()


def test_a_robot_ahead_of_a_stalled_world_waits_without_spinning(small, plan):
    driven = Driven(small, plan, "nc0")
    driven.feed()
    driven.run_for(1.0)
    ticks = driven.robot.timer.ticks
    driven.wall.on_sleep = None  # the world stalls: no more /clock
    driven.run_for(CLOCK_AHEAD_S + 0.1)
    # At most CLOCK_AHEAD_S of ticks past the last /clock,
    assert driven.robot.timer.ticks - ticks <= CLOCK_AHEAD_S * small.testbed.control_hz + 1
    ticks, before = driven.robot.timer.ticks, len(driven.wall.sleeps)
    driven.run_for(2.0)
    # then none, and waits of at least MIN_SLEEP_S: never a spin.
    waits = driven.wall.sleeps[before:]
    assert driven.robot.timer.ticks == ticks
    assert min(waits) >= MIN_SLEEP_S and len(waits) <= 2.0 / MIN_SLEEP_S + 1


def test_the_robot_process_loads_neither_pybullet_nor_the_planners_search():
    probe = ("import sys, json\n"
             "import testbed.runners.robot_process, testbed.runners.distributed\n"
             "print(json.dumps(sorted(sys.modules)))\n")
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=120)
    loaded = set(json.loads(res.stdout))
    heavy = {"pybullet", "highspy", "ortools", "sklearn", "testbed.sim.physics_round", "testbed.sim.world",
             *(f"planner.{m}" for m in ("joint", "anchors", "allocation", "exact", "baselines", "route", "highs"))}
    assert not loaded & heavy
