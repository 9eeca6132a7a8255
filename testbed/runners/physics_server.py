"""The physics server of a distributed round: its loop as an object, one method per step.

The only process of a round with PyBullet (through PhysicsRound, as centralized mode has it): it
paces simulated time, applies each robot's commands at their emulated arrival, publishes /clock and
every robot's UWB fix, and writes the log. testbed/runners/distributed.py describes the protocol and
runs `PhysicsServer` on the real bus; tests run it on an in-memory one, with their own clock.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping

from agents.interface import AgentEvent, Command
from testbed.config.roster import WET_ID
from testbed.config.scenario import Scenario
from testbed.log.messages import (
    AgentEventMessage,
    CmdVel,
    Envelope,
    Estimate,
    HarvesterReport,
    Proximity,
    UwbFix,
)
from testbed.log.report import RoundRecord
from testbed.runners.distributed import (
    CLOCK_HZ,
    MAX_ROBOT_LAG_S,
    MIN_SLEEP_S,
    PHYSICS,
    REPLANNED,
    SPEED_SMOOTHING,
    Inbox,
    rng_for,
    robot_clock,
)
from testbed.sim.physics_round import PhysicsRound
from testbed.sim.sensors import PROXIMITY_RANGE_M, Compass, Network, ProximitySensor, UwbSensor
from testbed.transport.bus import BusLike, MailboxLike
from testbed.transport.wire import parsed
from testbed.viz.live import open_live

# Pacing sleeps only when the world is at least this far (wall seconds) ahead of its schedule.
PACE_SLACK_S = 0.002
# While the world waits for a robot, /clock goes again this often (wall): a robot whose link was lost
# and re-opened (a starved process's lease) lost the last ones, and ticks only on a fresh /clock.
CLOCK_REPEAT_S = 0.25


def open_round(scenario: Scenario, config: Mapping) -> PhysicsRound:
    """The round's world and log as the orchestrator's configuration has them."""
    # The log is written here, not by a recorder process: every core is already busy with a
    # robot process, so the offload gains little, and with one more process competing two
    # rounds of a demo's ten lost a lease.
    view = open_live(config.get("live"), scenario.name)
    try:
        return PhysicsRound(scenario, scenario.round_plan_from_json(config["plan"]), seed=config["seed"],
                            round_no=config["round"], log_path=config["log"], run_meta=config["run_meta"],
                            recorder_process=False, live=view)
    except BaseException:
        if view is not None:
            view.close()
        raise


class PhysicsServer:
    """The server's loop over one round: `run()` is `_initialize`, `_wait_for_start`, then `step()`
    until the round ends. `bus` is anything with the Bus methods used here; `monotonic` and `sleep`
    are the wall clock and the sleep that pace the world."""

    def __init__(self, bus: BusLike, scenario: Scenario, physics: PhysicsRound, config: Mapping, *,
                 monotonic: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.bus = bus
        self.physics = physics
        self.world = physics.world
        self.ids = physics.ids
        self.speed = float(config["speed"])
        self._monotonic = monotonic
        self._sleep = sleep
        seed = config["seed"]
        self.net = Network(scenario.network, rng_for(seed, "net/physics"))
        self.clocks = {i: robot_clock(scenario, seed, i) for i in self.ids}
        self.sensors = {i: UwbSensor(scenario.uwb, rng_for(seed, f"uwb/{i}")) for i in self.ids}
        self.compasses = {i: Compass(rng_for(seed, f"compass/{i}")) for i in self.ids}
        self.uwb_every = max(1, round(self.world.physics_hz / scenario.uwb.rate_hz))
        # The proximity ring is read once per control tick; only WET robots carry one.
        self.proximity = {i: ProximitySensor(rng_for(seed, f"proximity/{i}")) for i in physics.wet_ids}
        self.home: set[str] = set()  # the WET robots back at their starts
        self.proximity_every = max(1, self.world.physics_hz // scenario.testbed.control_hz)
        self.clock_every = max(1, self.world.physics_hz // CLOCK_HZ)
        self.limit_s = scenario.testbed.max_round_s
        # What arrived, held back until its emulated arrival (simulated time).
        self.commands: Inbox[tuple[str, CmdVel]] = Inbox()  # (robot, its command)
        self.estimates: Inbox[tuple[str, Estimate]] = Inbox()  # (robot, its estimate)
        self.events: Inbox[tuple[str, AgentEventMessage]] = Inbox()  # (WET robot, its event)
        self.last_sent: dict[str, float] = {}  # robot -> simulated time its latest command was sent
        self.started = threading.Event()
        self.stop: str | None = None  # why the orchestrator stopped the round, once it has
        self.sim_s = 0.0
        self._wall0 = monotonic()
        self._achieved = self.speed  # the speed /clock tells, smoothed
        self._last_clock = (0.0, self._wall0)  # (simulated, wall) time of the latest /clock
        # The robots' topics, subscribed to by _initialize.
        self._command_box: MailboxLike
        self._estimate_box: MailboxLike
        self._event_box: MailboxLike
        self._replanned_box: MailboxLike
        self.scenario = scenario

    def run(self) -> RoundRecord:
        """Serve the round from the start message to its end; its record."""
        self._initialize()
        self._wait_for_start()
        while (record := self.step()) is None:
            pass
        return record

    def step(self) -> RoundRecord | None:
        """One physics step with everything due before it; the round's record once it is over."""
        t = self.world.time_s
        self.sim_s = t
        self._collect()
        self._apply_commands(t)
        self._wait_for_robots(t)
        if self.stop is not None:
            return self.physics.finish(False, self.stop)
        self._record_estimates(t)
        if self._take_events(t):
            return self.physics.finish(True)
        if t >= self.limit_s:
            late = [i for i in self.physics.wet_ids if i not in self.home]
            what = "the WET robot was" if len(self.physics.wet_ids) == 1 else f"{', '.join(late)} were"
            return self.physics.finish(False, f"{what} not back at the start after "
                                              f"testbed.max_round_s = {self.limit_s:g} s")
        if self.world.steps % self.proximity_every == 0 and (stall := self.physics.stalled()) is not None:
            return self.physics.finish(False, stall)
        self._publish_clock(t)
        self._publish_uwb(t)
        self._publish_proximity(t)
        self._publish_reports()
        self._step()
        return None

    # --- the steps -------------------------------------------------------------------------------

    def _initialize(self) -> None:
        """Subscribe to the robots' topics and to round control, and declare this process alive."""
        bus = self.bus
        self._command_box = bus.mailbox("/robots/*/cmd_vel")
        self._estimate_box = bus.mailbox("/robots/*/estimate")
        self._event_box = bus.mailbox(AgentEventMessage.topic("*"))  # the WET robots' (others send none)
        self._replanned_box = bus.mailbox(REPLANNED)
        bus.subscribe("/ctl/stop", self._on_stop)
        bus.subscribe("/ctl/start", self._on_start)
        bus.queryable("time", self._on_time)
        bus.declare_alive(PHYSICS)

    def _on_time(self, path: str, request: dict | None) -> dict:
        """`wetbed doctor`'s probe: this host's wall clock, the round's simulated time and speed."""
        started = self.started.is_set()
        return {"wall_s": time.time(), "sim_s": self._last_clock[0],
                "speed": self._achieved if started else self.speed, "started": started}

    def _on_stop(self, topic: str, msg: dict) -> None:
        self.stop = msg.get("fault") or "stopped by the orchestrator"
        self.started.set()

    def _on_start(self, topic: str, msg: dict) -> None:
        self.physics.processes = tuple((p["name"], int(p["pid"])) for p in msg.get("processes", ()))
        self.started.set()

    def _wait_for_start(self) -> None:
        """Wait for the orchestrator's start (or stop) and count wall time from then."""
        self.started.wait()
        self.physics.start_clock()  # the real-time factor is the round's, not the processes' start-up's
        self._wall0 = self._monotonic()
        self._achieved, self._last_clock = self.speed, (0.0, self._wall0)

    def _collect(self) -> None:
        """Queue what arrived for delivery at its emulated arrival time."""
        last_sent = self.last_sent
        for topic, command in parsed(self._command_box.drain(), Envelope.reader(CmdVel)):
            robot_id = topic.split("/")[2]
            sent = command.sent_sim_s
            last_sent[robot_id] = max(last_sent.get(robot_id, sent), sent)
            if not command.lost:
                self.commands.put(command.arrive_s, (robot_id, command.msg))
        for topic, estimate in parsed(self._estimate_box.drain(), Envelope.reader(Estimate)):
            self.estimates.put(estimate.arrive_s, (topic.split("/")[2], estimate.msg))
        for topic, event in parsed(self._event_box.drain(), AgentEventMessage.from_json):
            self.events.put(self.sim_s, (topic.split("/")[2], event))
        for _, data in self._replanned_box.drain():
            self.physics.replanned(self.scenario.plan_from_json(data["plan"]), data.get("robot", WET_ID),
                                   float(data.get("yield_ratio", 1.0)))

    def _wait_for_robots(self, t: float) -> None:
        """Hold the world while a robot's latest command is more than MAX_ROBOT_LAG_S old, applying what
        arrives meanwhile."""
        # Only robots that have commanded at all gate the world: each starts once it hears /clock.
        repeated = self._monotonic()
        while self.last_sent and t - min(self.last_sent.values()) > MAX_ROBOT_LAG_S and self.stop is None:
            self._sleep(MIN_SLEEP_S)
            self._collect()
            # What arrives while the world holds is applied (and logged) at once: a round stopped
            # during the hold then keeps every command it received.
            self._apply_commands(t)
            if self._monotonic() - repeated >= CLOCK_REPEAT_S:
                repeated = self._monotonic()
                self.bus.publish("/clock", {"sim_s": t, "speed": self._achieved})

    def _apply_commands(self, t: float) -> None:
        """Apply (and log) every command that has arrived by `t`."""
        for _, (robot_id, cmd) in self.commands.due(t):
            self.physics.command(robot_id, Command(float(cmd.v_mps), float(cmd.omega_rps)),
                                 stamp_local_s=float(cmd.stamp_local_s))

    def _record_estimates(self, t: float) -> None:
        """Log every estimate that has arrived by `t`."""
        recorder = self.physics.recorder
        for _, (robot_id, estimate) in self.estimates.due(t):
            if recorder is not None:
                recorder.record(t, Estimate.topic(robot_id), estimate)

    def _take_events(self, t: float) -> bool:
        """Record the WET robots' events arrived by `t`; whether every one is back home."""
        for _, (robot, event) in self.events.due(t):
            if robot not in self.physics.stalls:
                continue  # not a WET robot of this round
            self.physics.agent_events([AgentEvent(event.kind, event.stop, event.detail)], robot=robot)
            if event.kind == "arrive" and event.stop is None:
                self.home.add(robot)
        return self.home >= set(self.physics.wet_ids)

    def _publish_clock(self, t: float) -> None:
        """/clock at CLOCK_HZ (simulated), with the speed the world achieves."""
        if self.world.steps % self.clock_every:
            return
        wall = self._monotonic()
        last_t, last_wall = self._last_clock
        if t > last_t:
            rate = (t - last_t) / max(wall - last_wall, 1e-6)
            self._achieved = min(self.speed, self._achieved + (rate - self._achieved) / SPEED_SMOOTHING)
        self._last_clock = (t, wall)
        self.bus.publish("/clock", {"sim_s": t, "speed": self._achieved})

    def _publish_uwb(self, t: float) -> None:
        """At the UWB rate, each robot's fix (logged) and, unless the network drops it, sent with
        a compass heading, stamped on the robot's own clock."""
        if self.world.steps % self.uwb_every:
            return
        world, recorder, net = self.world, self.physics.recorder, self.net
        for i in self.ids:
            x, y, yaw = world.pose(i)
            fix = self.sensors[i].fix(x, y)
            if fix is None:
                continue
            stamp = self.clocks[i].local(t)
            if recorder is not None:
                recorder.uwb(t, i, stamp, fix.x_m, fix.y_m, fix.outlier)
            if net.deliver():
                heard = UwbFix(stamp, fix.x_m, fix.y_m, fix.outlier, self.compasses[i].yaw(yaw))
                self.bus.publish(UwbFix.topic(i), Envelope(heard, t, net.latency_s()).to_json())

    def _publish_proximity(self, t: float) -> None:
        """Once per control tick, what each proximity ring sees, noisy, stamped on its robot's clock,
        unless the network drops it."""
        if self.world.steps % self.proximity_every:
            return
        for i, sensor in self.proximity.items():
            if not self.net.deliver():
                continue
            points = sensor.read(self.world.proximity(i, PROXIMITY_RANGE_M))
            reading = Proximity(self.clocks[i].local(t), tuple(points))
            self.bus.publish(Proximity.topic(i), Envelope(reading, t, self.net.latency_s()).to_json())

    def _publish_reports(self) -> None:
        """The harvesters' reports that have arrived by now (latency and loss are the reporter's), on the
        bus for the WET robot."""
        for r in self.physics.arrived_reports():
            self.bus.publish(HarvesterReport.TOPIC, HarvesterReport(r.harvester, r.energy_j, r.stamp_s).to_json())

    def _step(self) -> None:
        """One physics step, then sleep as far as the world is ahead of `speed` times wall time."""
        self.physics.step()
        # Pace simulated time at `speed` times wall time; behind, run as fast as the machine can.
        ahead = self.world.time_s / self.speed - (self._monotonic() - self._wall0)
        if ahead > PACE_SLACK_S:
            self._sleep(ahead)
