"""Distributed mode's two kinds of process: the physics server and a robot's agent process.

They share nothing but Zenoh messages (testbed/transport/bus.py), as the paper's robots shared only ROS topics:
- the physics server owns the one PyBullet client (through PhysicsRound, as centralized mode does),
  paces simulated time at `speed` times wall time (and never more than MAX_ROBOT_LAG_S ahead of the
  slowest robot), publishes `/clock` with the speed it achieves, each robot's UWB fix (with a
  noisy compass heading) stamped on that robot's own clock, and applies the latest velocity command
  it has from each robot. Truth goes only to the log.
- an agent process runs the same agent object as centralized mode (testbed/config/roster.py), stepped by a
  timer on its own drifting, jittery clock; it sees its position only through a Kalman filter over its
  UWB fixes, its heading from the compass carried forward by its own yaw-rate commands, and other
  robots only through the estimates they publish, heard from those within its reach
  (testbed/runners/regions.py).

Every message between processes is delayed by the scenario's one-way latency (in simulated time, on
top of the transport's own) and dropped with its drop probability, except round events and control,
which a testbed would send reliably.
"""

from __future__ import annotations

import heapq
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import zenoh

from agents.estimator import UwbFilter, largest_sigma
from agents.interface import AgentEvent, Command, Neighbour, Observation
from testbed.config.roster import WET_ID, make_agent, orca_params
from testbed.config.scenario import Scenario, loads
from testbed.log.report import record_to_json
from testbed.runners.regions import NearEstimates, cell_of, cell_topic
from testbed.sim.clocks import LocalClock, Timer, clock_seed
from testbed.sim.sensors import Compass, Network, UwbSensor
from testbed.transport.bus import Bus
from testbed.transport.processes import exit_with_parent

PHYSICS = "physics"
CLOCK_HZ = 20  # /clock messages per simulated second (robots extrapolate between them)
# The server waits while a robot's latest command was sent more than this long ago (simulated
# seconds; a robot commands every control tick): a machine that cannot keep up slows the world
# instead of starving robots into ticking late, which no real robot does.
MAX_ROBOT_LAG_S = 0.5
# /clock carries the speed the server achieves, smoothed over about this many messages, so robots
# extrapolate simulated time at the rate it really goes.
SPEED_SMOOTHING = 10
# Robots share their estimates at this fraction of their control rate: at 10 times real time the
# router forwards each to every robot within reach (testbed/runners/regions.py) 50 times a wall second.
ESTIMATE_EVERY_TICKS = 2
CONFIG_TIMEOUT_S = 30.0
# A robot extrapolates simulated time from the last /clock it heard for at most this long (wall),
CLOCK_STALE_S = 0.5
# and at most this far (simulated seconds, five /clock periods): further, a robot of a world slower
# than it was asked to be ticks ahead of the world it acts in, and forty of them flood two cores
# with ticks the world never sees.
CLOCK_AHEAD_S = 5.0 / CLOCK_HZ
UNCERTAINTY_SIGMAS = 1.0
REACH_MARGIN_M = 0.5
# An estimate this old (local seconds since it arrived) is dropped: its robot went out of reach.
NEIGHBOUR_STALE_S = 1.0
# A robot sleeps to its next tick, but wakes at least this often (wall) to follow simulated time.
MAX_SLEEP_S = 0.05
MIN_SLEEP_S = 0.001


def rng_for(seed: int, name: str) -> np.random.Generator:
    """The random stream of one named source in one process, the same wherever it is drawn."""
    return np.random.default_rng(clock_seed(seed, name))


def robot_clock(scenario: Scenario, seed: int, robot_id: str) -> LocalClock:
    """A robot's local clock: drawn from the seed, so the physics server can stamp its fixes."""
    return LocalClock.draw(scenario.clocks, rng_for(seed, f"clock/{robot_id}"))


def process_config(scenario: Scenario, plan: Mapping, *, seed: int, round_no: int, speed: float,
                   log_path: str | None, run_meta: Mapping) -> dict:
    """What the orchestrator hands every process of a round (over `ctl/config/<name>`)."""
    return {"scenario": scenario.text, "scenario_file": scenario.path or f"{scenario.name}.toml",
            "plan": dict(plan), "seed": seed, "round": round_no, "speed": speed, "log": log_path,
            "run_meta": dict(run_meta)}


def fetch_config(bus: Bus, name: str, timeout_s: float = CONFIG_TIMEOUT_S) -> dict:
    """Ask the orchestrator for this process's configuration, retrying until it answers."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        config = bus.get(f"config/{name}", timeout_s=1.0)
        if config is not None:
            return config
        time.sleep(0.1)
    raise TimeoutError(f"no configuration for {name} from the orchestrator within {timeout_s:g} s")


class Inbox:
    """Messages held back until their emulated arrival (simulated seconds); thread-safe."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, object]] = []
        self._count = 0
        self._lock = threading.Lock()

    def put(self, arrive_s: float, item: object) -> None:
        """Queue an item that arrives at simulated time `arrive_s`."""
        with self._lock:
            heapq.heappush(self._heap, (arrive_s, self._count, item))
            self._count += 1

    def due(self, now_s: float) -> list[tuple[float, object]]:
        """Every item arrived by `now_s`, oldest first, with its arrival time."""
        out = []
        with self._lock:
            while self._heap and self._heap[0][0] <= now_s:
                arrive, _, item = heapq.heappop(self._heap)
                out.append((arrive, item))
        return out


# --- the physics server --------------------------------------------------------------------------


@dataclass
class _ServerState:
    """What the server's Zenoh callbacks hand to its main loop."""

    commands: Inbox = field(default_factory=Inbox)
    estimates: Inbox = field(default_factory=Inbox)
    events: Inbox = field(default_factory=Inbox)
    start: threading.Event = field(default_factory=threading.Event)
    stop: str | None = None
    sim_s: float = 0.0


def physics_main(connect: str, run: str) -> int:
    """The physics server of one distributed round; returns the exit status."""
    with Bus.client(run, connect) as bus:
        holder: dict[str, object] = {}
        exit_with_parent(bus, on_exit=lambda: holder["physics"].close() if "physics" in holder else None)
        from testbed.sim.physics_round import PhysicsRound  # only this process needs PyBullet

        config = fetch_config(bus, PHYSICS)
        scenario = loads(config["scenario"], config["scenario_file"])
        # The log is written here, not by a recorder process: every core is already busy with a
        # robot process, so the offload gains little, and with one more process competing two
        # rounds of a demo's ten lost a lease.
        physics = PhysicsRound(scenario, config["plan"], seed=config["seed"], round_no=config["round"],
                               log_path=config["log"], run_meta=config["run_meta"], recorder_process=False)
        holder["physics"] = physics
        try:
            record = _serve(bus, scenario, physics, config)
        except zenoh.ZError:
            if not bus.closed:
                raise
            return 1  # the orchestrator is gone; the log is closed by exit_with_parent
        finally:
            physics.close()
        reply = bus.get("result", timeout_s=5.0, request=record_to_json(record))
        return 0 if reply is not None else 1


def _serve(bus: Bus, scenario: Scenario, physics, config: Mapping):
    state = _ServerState()
    seed = config["seed"]
    speed = float(config["speed"])
    net = Network(scenario.network, rng_for(seed, "net/physics"))

    commands = bus.mailbox("/robots/*/cmd_vel")
    estimates = bus.mailbox("/robots/*/estimate")
    events = bus.mailbox(f"/robots/{WET_ID}/events")

    last_sent: dict[str, float] = {}  # robot -> simulated time its latest command was sent

    def collect() -> None:
        """Queue what arrived for delivery at its emulated arrival time."""
        for inbox, box in ((state.commands, commands), (state.estimates, estimates)):
            for topic, msg in box.drain():
                robot_id = topic.split("/")[2]
                sent = msg.get("_sent_sim_s", state.sim_s)
                if inbox is state.commands:
                    last_sent[robot_id] = max(last_sent.get(robot_id, sent), sent)
                    if msg.get("_lost"):
                        continue
                inbox.put(sent + msg.get("_latency_s", 0.0), (robot_id, msg))
        for _, msg in events.drain():
            state.events.put(state.sim_s, msg)

    def on_stop(topic: str, msg: dict) -> None:
        state.stop = msg.get("fault") or "stopped by the orchestrator"
        state.start.set()

    bus.subscribe("/ctl/stop", on_stop)
    def on_start(topic: str, msg: dict) -> None:
        physics.processes = tuple((p["name"], int(p["pid"])) for p in msg.get("processes", ()))
        state.start.set()

    bus.subscribe("/ctl/start", on_start)
    bus.declare_alive(PHYSICS)
    state.start.wait()
    physics.start_clock()  # the real-time factor is the round's, not the processes' start-up's

    world = physics.world
    ids = physics.ids
    clocks = {i: robot_clock(scenario, seed, i) for i in ids}
    sensors = {i: UwbSensor(scenario.uwb, rng_for(seed, f"uwb/{i}")) for i in ids}
    compasses = {i: Compass(rng_for(seed, f"compass/{i}")) for i in ids}
    uwb_every = max(1, round(world.physics_hz / scenario.uwb.rate_hz))
    clock_every = max(1, world.physics_hz // CLOCK_HZ)
    limit = scenario.testbed.max_round_s
    wall0 = time.monotonic()
    achieved, last_clock = speed, (0.0, wall0)
    while True:
        t = world.time_s
        state.sim_s = t
        collect()
        # Only robots that have commanded at all gate the world: each starts once it hears /clock.
        while last_sent and t - min(last_sent.values()) > MAX_ROBOT_LAG_S and state.stop is None:
            time.sleep(MIN_SLEEP_S)
            collect()
        if state.stop is not None:
            return physics.finish(False, state.stop)
        for _, (robot_id, msg) in state.commands.due(t):
            physics.command(robot_id, Command(float(msg["v_mps"]), float(msg["omega_rps"])),
                            stamp_local_s=float(msg["stamp_local_s"]))
        for _, (robot_id, msg) in state.estimates.due(t):
            if physics.recorder is not None:
                physics.recorder.estimate(t, robot_id, msg["stamp_local_s"], msg["x_m"], msg["y_m"],
                                          msg["vx_mps"], msg["vy_mps"], msg["yaw_rad"], msg["cov_xy"])
        home = False
        for _, msg in state.events.due(t):
            physics.agent_events([AgentEvent(msg["kind"], msg["stop"], msg.get("detail", ""))])
            home = home or (msg["kind"] == "arrive" and msg["stop"] is None)
        if home:
            return physics.finish(True)
        if t >= limit:
            return physics.finish(False, f"the WET robot was not back at the start after testbed.max_round_s = "
                                         f"{limit:g} s")
        steps = world.steps
        if steps % clock_every == 0:
            wall = time.monotonic()
            if t > last_clock[0]:
                rate = (t - last_clock[0]) / max(wall - last_clock[1], 1e-6)
                achieved = min(speed, achieved + (rate - achieved) / SPEED_SMOOTHING)
            last_clock = (t, wall)
            bus.publish("/clock", {"sim_s": t, "speed": achieved})
        if steps % uwb_every == 0:
            for i in ids:
                x, y, yaw = world.pose(i)
                fix = sensors[i].fix(x, y)
                if fix is None:
                    continue
                stamp = clocks[i].local(t)
                if physics.recorder is not None:
                    physics.recorder.uwb(t, i, stamp, fix.x_m, fix.y_m, fix.outlier)
                if net.deliver():
                    bus.publish(f"/robots/{i}/uwb", {
                        "stamp_local_s": stamp, "x_m": fix.x_m, "y_m": fix.y_m, "outlier": fix.outlier,
                        "yaw_rad": compasses[i].yaw(yaw), "_sent_sim_s": t, "_latency_s": net.latency_s()})
        physics.step()
        # Pace simulated time at `speed` times wall time; behind, run as fast as the machine can.
        ahead = world.time_s / speed - (time.monotonic() - wall0)
        if ahead > 0.002:
            time.sleep(ahead)


# --- a robot's process ---------------------------------------------------------------------------


class SimClock:
    """A process's view of simulated time: the last /clock message, extrapolated at its speed."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._sim = None
        self._wall = 0.0
        self._speed = 1.0

    def heard(self, sim_s: float, speed: float) -> None:
        """A /clock message arrived."""
        with self._lock:
            self._sim, self._wall, self._speed = sim_s, time.monotonic(), speed

    def wall_until(self, sim_s: float) -> float:
        """Wall seconds until simulated time reaches `sim_s`, as far as this process can tell.

        Beyond what it may extrapolate only the next /clock can tell: then it is the wait for
        that, at least MIN_SLEEP_S, so a process never spins on a world that stalls."""
        with self._lock:
            if self._sim is None:
                return MAX_SLEEP_S
            elapsed = time.monotonic() - self._wall
            wait = (sim_s - self._sim) / self._speed - elapsed
            if sim_s - self._sim > CLOCK_AHEAD_S or elapsed + wait > CLOCK_STALE_S:
                return max(1.0 / (CLOCK_HZ * self._speed) - elapsed, MIN_SLEEP_S)
            return max(wait, 0.0)

    def now(self) -> float | None:
        """Simulated time now as far as this process can tell (None before the first /clock)."""
        with self._lock:
            if self._sim is None:
                return None
            elapsed = min(time.monotonic() - self._wall, CLOCK_STALE_S)
            return self._sim + min(elapsed * self._speed, CLOCK_AHEAD_S)


def agent_main(role: str, robot_id: str, connect: str, run: str) -> int:
    """One robot's process; returns the exit status."""
    with Bus.client(run, connect) as bus:
        exit_with_parent(bus)
        config = fetch_config(bus, robot_id)
        scenario = loads(config["scenario"], config["scenario_file"])
        expected = "wet" if robot_id == WET_ID else "noncooperative"
        if role != expected:
            print(f"wetbed agent: {robot_id} is a {expected} robot, not {role}", file=sys.stderr)
            return 2
        try:
            _drive(bus, scenario, config, robot_id)
        except zenoh.ZError:
            if not bus.closed:
                raise
            # The session was closed under the loop: the orchestrator is gone and this process ends.
    return 0


def _drive(bus: Bus, scenario: Scenario, config: Mapping, robot_id: str) -> None:
    seed = config["seed"]
    agent = make_agent(scenario, config["plan"], robot_id, seed)
    clock = robot_clock(scenario, seed, robot_id)
    timer = Timer(clock, 1.0 / scenario.testbed.control_hz, rng_for(seed, f"timer/{robot_id}"))
    net = Network(scenario.network, rng_for(seed, f"net/{robot_id}"))
    estimator = UwbFilter(scenario.uwb.sigma_m)
    radius = orca_params(scenario, robot_id).radius_m
    sim = SimClock()
    fixes, others = Inbox(), Inbox()
    stop = threading.Event()
    # other robot -> (local arrival time, x, y, vx, vy, largest position sigma)
    latest: dict[str, tuple[float, float, float, float, float, float]] = {}

    clock_box = bus.mailbox("/clock")
    fix_box = bus.mailbox(f"/robots/{robot_id}/uwb")
    # Only robots within ORCA's reach matter; the margin covers their motion between estimates.
    near = NearEstimates(bus, orca_params(scenario, robot_id).neighbour_dist_m + REACH_MARGIN_M)

    def collect() -> None:
        """Take what arrived: the latest simulated time, own fixes and others' estimates."""
        ticks = clock_box.drain()
        if ticks:
            sim.heard(ticks[-1][1]["sim_s"], ticks[-1][1]["speed"])
        for _, msg in fix_box.drain():
            fixes.put(msg["_sent_sim_s"] + msg["_latency_s"], msg)
        for other, msg in near.drain():
            if other != robot_id:
                others.put(msg["_sent_sim_s"] + msg["_latency_s"], (other, msg))

    bus.subscribe("/ctl/stop", lambda topic, msg: stop.set())
    bus.declare_alive(robot_id)

    filter_local: float | None = None
    compass: tuple[float, float] | None = None  # (local time, yaw)
    yaw_rate = 0.0
    while not stop.is_set():
        collect()
        now = sim.now()
        if now is None:
            stop.wait(0.005)
            continue
        local = clock.local(now)
        if not timer.due(local):
            # Sleep to the tick: with dozens of robot processes on two cores, polling is what costs.
            stop.wait(min(sim.wall_until(timer.next_sim_s), MAX_SLEEP_S))
            continue
        for _, msg in fixes.due(now):
            stamp = float(msg["stamp_local_s"])
            if filter_local is not None:
                estimator.predict(max(stamp - filter_local, 0.0))
            estimator.update(msg["x_m"], msg["y_m"])
            filter_local = stamp
            compass = (stamp, float(msg["yaw_rad"]))
        for arrive, (other, msg) in others.due(now):
            (vxx, vxy), (_, vyy) = msg["cov_xy"]
            latest[other] = (clock.local(arrive), msg["x_m"], msg["y_m"], msg["vx_mps"], msg["vy_mps"],
                             largest_sigma(vxx, vxy, vyy))
        for other in [o for o, entry in latest.items() if local - entry[0] > NEIGHBOUR_STALE_S]:
            del latest[other]  # gone out of reach (or silent): no longer extrapolated
        timer.advance()
        if filter_local is None or compass is None:
            continue  # no fix yet: nothing to steer by
        estimator.predict(max(local - filter_local, 0.0))
        filter_local = local
        # The compass is read at the fix; since then the robot has turned at the rate it commanded.
        yaw = compass[1] + yaw_rate * (local - compass[0])
        # Neither robot knows where either is better than its filter does: each other robot is
        # made larger by UNCERTAINTY_SIGMAS standard deviation of both position estimates, and moved
        # on at its estimated velocity from the moment its estimate arrived.
        own_sigma = estimator.position_sigma_m
        near.follow(*estimator.position)
        neighbours = tuple(
            Neighbour(o, (x + vx * (local - t0), y + vy * (local - t0)), (vx, vy),
                      radius + UNCERTAINTY_SIGMAS * (own_sigma + sigma))
            for o, (t0, x, y, vx, vy, sigma) in sorted(latest.items()))
        command = agent.step(Observation(estimator.position, yaw, estimator.velocity, neighbours), local)
        yaw_rate = command.omega_rps
        # A command the emulated network loses still travels, marked lost: the server does not apply
        # it, but learns how far this robot has got (MAX_ROBOT_LAG_S).
        bus.publish(f"/robots/{robot_id}/cmd_vel", {
            "stamp_local_s": local, "v_mps": command.v_mps, "omega_rps": command.omega_rps,
            "_sent_sim_s": now, "_latency_s": net.latency_s(), "_lost": not net.deliver()})
        if timer.ticks % ESTIMATE_EVERY_TICKS == 0 and net.deliver():
            estimate = {**estimator.estimate(yaw, local), "_sent_sim_s": now, "_latency_s": net.latency_s()}
            bus.publish(f"/robots/{robot_id}/estimate", estimate)  # for the log
            bus.publish(cell_topic(cell_of(*estimator.position), robot_id), estimate)  # for the robots near
        for event in agent.drain_events():
            bus.publish(f"/robots/{robot_id}/events", {"kind": event.kind, "stop": event.stop,
                                                       "detail": event.detail, "stamp_local_s": local})
