"""A robot's process in a distributed round: its drive loop as an object, one method per step.

The agent is the same object centralized mode steps (testbed/config/roster.py), here stepped by a
timer on the robot's own drifting, jittery clock; it sees its position only through a Kalman filter
over its UWB fixes, its heading from the compass carried forward by its own yaw-rate commands, and
other robots only through the estimates they publish, heard from those within its reach
(testbed/runners/regions.py). testbed/runners/distributed.py runs `RobotProcess` on the real bus;
tests run it on an in-memory one, with their own clock.

Forty of these share two cores with the physics server: nothing here may import PyBullet or the
planner's search (a test checks).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Mapping

from agents.estimator import UwbFilter, largest_sigma
from agents.interface import Agent, Command, Neighbour, Observation, Report
from agents.wet import home_via
from planner.fleet_plan import FleetPlan
from planner.plan import Plan
from testbed.config.roster import (
    is_wet,
    make_agent,
    orca_params,
    replan_need_j,
    shared_harvesters,
    wet_ids,
    wet_stops,
)
from testbed.config.scenario import Scenario
from testbed.log.messages import (
    AgentEventMessage,
    CmdVel,
    Envelope,
    Estimate,
    HarvesterReport,
    Proximity,
    UwbFix,
    clock_tick,
)
from testbed.runners.distributed import (
    CLOCK_AHEAD_S,
    CLOCK_HZ,
    CLOCK_STALE_S,
    ESTIMATE_EVERY_TICKS,
    MAX_SLEEP_S,
    MIN_SLEEP_S,
    NEIGHBOUR_STALE_S,
    PROXIMITY_STALE_S,
    REACH_MARGIN_M,
    REPLAN,
    REPLAN_TIMEOUT_S,
    UNCERTAINTY_SIGMAS,
    Inbox,
    rng_for,
    robot_clock,
)
from testbed.runners.regions import NearEstimates, cell_of, cell_topic
from testbed.sim.clocks import Timer
from testbed.sim.sensors import Network
from testbed.transport.bus import BusLike, MailboxLike
from testbed.transport.wire import parsed

NO_CLOCK_WAIT_S = 0.005  # how long a robot that has heard no /clock yet waits before it looks again


class SimClock:
    """A process's view of simulated time: the last /clock message, extrapolated at its speed."""

    def __init__(self, monotonic: Callable[[], float] = time.monotonic) -> None:
        """A clock that has heard nothing yet; `monotonic` is the wall clock it extrapolates by."""
        self._monotonic = monotonic
        self._lock = threading.Lock()
        self._sim: float | None = None
        self._wall = 0.0
        self._speed = 1.0

    def heard(self, sim_s: float, speed: float) -> None:
        """A /clock message arrived."""
        with self._lock:
            self._sim, self._wall, self._speed = sim_s, self._monotonic(), speed

    def wall_until(self, sim_s: float) -> float:
        """Wall seconds until simulated time reaches `sim_s`, as far as this process can tell.

        Beyond what it may extrapolate only the next /clock can tell: then it is the wait for
        that, at least MIN_SLEEP_S, so a process never spins on a world that stalls."""
        with self._lock:
            if self._sim is None:
                return MAX_SLEEP_S
            elapsed = self._monotonic() - self._wall
            wait = (sim_s - self._sim) / self._speed - elapsed
            if sim_s - self._sim > CLOCK_AHEAD_S or elapsed + wait > CLOCK_STALE_S:
                return max(1.0 / (CLOCK_HZ * self._speed) - elapsed, MIN_SLEEP_S)
            return max(wait, 0.0)

    def now(self) -> float | None:
        """Simulated time now as far as this process can tell (None before the first /clock)."""
        with self._lock:
            if self._sim is None:
                return None
            elapsed = min(self._monotonic() - self._wall, CLOCK_STALE_S)
            return self._sim + min(elapsed * self._speed, CLOCK_AHEAD_S)


def _agent(scenario: Scenario, plan: Plan | FleetPlan, robot_id: str, seed: int) -> Agent:
    """The robot's agent: a fleet's WET robot drives its own tour (noncooperative robots ignore plans)."""
    if not isinstance(plan, FleetPlan):
        return make_agent(scenario, plan, robot_id, seed)
    ids = wet_ids(scenario)
    index = ids.index(robot_id) if robot_id in ids else 0
    return make_agent(scenario, plan.tours[index], robot_id, seed,
                      shared_harvesters(plan.tours, index) if robot_id in ids else ())


class RobotProcess:
    """One robot's loop: `run()` is `_initialize`, then `step()` until the orchestrator's stop.

    `bus` is anything with the Bus methods used here; `monotonic` is the wall clock simulated time is
    extrapolated by, and `wait(seconds)` how the loop sleeps (by default: until the stop, at most that
    long, so a stop ends a sleep at once)."""

    def __init__(self, bus: BusLike, scenario: Scenario, config: Mapping, robot_id: str, *,
                 monotonic: Callable[[], float] = time.monotonic,
                 wait: Callable[[float], object] | None = None) -> None:
        seed = config["seed"]
        self.bus = bus
        self.robot_id = robot_id
        self.scenario = scenario
        self.agent = _agent(scenario, scenario.round_plan_from_json(config["plan"]), robot_id, seed)
        # Closed-loop charging (a WET robot): harvesters' reports heard, and the new plan asked for.
        self.closed_loop = is_wet(robot_id) and scenario.wet_robot.charging == "closed-loop"
        self.reports: list[Report] = []
        self._asking: threading.Thread | None = None
        self._answer: list[dict | None] = []
        self.clock = robot_clock(scenario, seed, robot_id)
        self.timer = Timer(self.clock, 1.0 / scenario.testbed.control_hz, rng_for(seed, f"timer/{robot_id}"))
        self.net = Network(scenario.network, rng_for(seed, f"net/{robot_id}"))
        self.estimator = UwbFilter(scenario.uwb.sigma_m)
        orca = orca_params(scenario, robot_id)
        self.radius_m = orca.radius_m
        # Only robots within ORCA's reach matter; the margin covers their motion between estimates.
        self.reach_m = orca.neighbour_dist_m + REACH_MARGIN_M
        self.sim = SimClock(monotonic)
        # Held back until their emulated arrival: own fixes, and (robot, estimate) of the others.
        self.fixes: Inbox[UwbFix] = Inbox()
        self.others: Inbox[tuple[str, Estimate]] = Inbox()
        self.readings: Inbox[Proximity] = Inbox()
        self.proximity: Proximity | None = None  # the latest reading arrived
        self.stopped = threading.Event()
        self._wait = self.stopped.wait if wait is None else wait
        # other robot -> (local arrival time, x, y, vx, vy, largest position sigma)
        self.latest: dict[str, tuple[float, float, float, float, float, float]] = {}
        self.filter_local: float | None = None  # local time the filter's state is at
        self.compass: tuple[float, float] | None = None  # (local time, yaw) of the latest fix
        self.yaw_rate = 0.0  # the latest command's
        self.speed = 0.0  # the latest command's
        # Subscribed to by _initialize: /clock, this robot's fixes and the cells near it.
        self._clock_box: MailboxLike
        self._fix_box: MailboxLike
        self._proximity_box: MailboxLike
        self._report_box: MailboxLike | None = None
        self.near: NearEstimates

    def run(self) -> None:
        """Drive the robot until the orchestrator stops the round."""
        self._initialize()
        while not self.stopped.is_set():
            self.step()

    def step(self) -> None:
        """One pass of the loop: take what arrived, then tick if a tick is due, else sleep towards it."""
        self._collect()
        now = self.sim.now()
        if now is None:
            self._wait(NO_CLOCK_WAIT_S)
            return
        local = self.clock.local(now)
        if not self.timer.due(local):
            # Sleep to the tick: with dozens of robot processes on two cores, polling is what costs.
            self._wait(min(self.sim.wall_until(self.timer.next_sim_s), MAX_SLEEP_S))
            return
        self._tick(now, local)

    # --- the steps -------------------------------------------------------------------------------

    def _initialize(self) -> None:
        """Subscribe to /clock, this robot's fixes, the cells near it and round control; declare it alive."""
        bus = self.bus
        self._clock_box = bus.mailbox("/clock")
        self._fix_box = bus.mailbox(UwbFix.topic(self.robot_id))
        self._proximity_box = bus.mailbox(Proximity.topic(self.robot_id))
        self.near = NearEstimates(bus, self.reach_m)
        if self.closed_loop:
            self._report_box = bus.mailbox(HarvesterReport.TOPIC)
        bus.subscribe("/ctl/stop", lambda topic, msg: self.stopped.set())
        bus.declare_alive(self.robot_id)

    def _collect(self) -> None:
        """Take what arrived: the latest simulated time, own fixes and others' estimates."""
        ticks = parsed(self._clock_box.drain(), clock_tick)
        if ticks:
            self.sim.heard(*ticks[-1][1])
        for _, fix in parsed(self._fix_box.drain(), Envelope.reader(UwbFix)):
            self.fixes.put(fix.arrive_s, fix.msg)
        for _, reading in parsed(self._proximity_box.drain(), Envelope.reader(Proximity)):
            self.readings.put(reading.arrive_s, reading.msg)
        for other, estimate in parsed(self.near.drain(), Envelope.reader(Estimate)):
            if other != self.robot_id:
                self.others.put(estimate.arrive_s, (other, estimate.msg))
        if self._report_box is not None:
            # The physics server sends each report at its arrival: its latency and loss are already had.
            for _, r in parsed(self._report_box.drain(), HarvesterReport.from_json):
                self.reports.append(Report(r.harvester, r.energy_j, r.stamp_s))

    def _tick(self, now: float, local: float) -> None:
        """A control tick at simulated time `now`, local time `local`."""
        self._take_fixes(now)
        self._take_estimates(now, local)
        for _, reading in self.readings.due(now):
            self.proximity = reading
        self.timer.advance()
        filter_local, compass = self.filter_local, self.compass
        if filter_local is None or compass is None:
            return  # no fix yet: nothing to steer by
        yaw = self._predict(local, filter_local, compass)
        self.near.follow(*self.estimator.position)
        if self.closed_loop:
            self._take_plan()
        command = self.agent.step(self._observe(local, yaw), local)
        if self.closed_loop:
            self._ask_plan()
        self.yaw_rate, self.speed = command.omega_rps, command.v_mps
        self._publish_command(command, now, local)
        self._publish_estimate(now, local, yaw)
        self._publish_events(local)

    def _take_fixes(self, now: float) -> None:
        """Filter every fix arrived by `now`, at its own stamp; keep the latest compass heading."""
        for _, fix in self.fixes.due(now):
            stamp = float(fix.stamp_local_s)
            if self.filter_local is not None:
                self.estimator.predict(max(stamp - self.filter_local, 0.0))
            self.estimator.update(fix.x_m, fix.y_m)
            self.filter_local = stamp
            yaw = fix.yaw_rad
            assert yaw is not None, "a fix on the wire carries its compass heading"  # PhysicsServer._publish_uwb
            self.compass = (stamp, float(yaw))

    def _take_estimates(self, now: float, local: float) -> None:
        """Keep the latest estimate of each other robot arrived by `now`; forget those gone stale."""
        latest, clock = self.latest, self.clock
        for arrive, (other, estimate) in self.others.due(now):
            (vxx, vxy), (_, vyy) = estimate.cov_xy
            latest[other] = (clock.local(arrive), estimate.x_m, estimate.y_m, estimate.vx_mps, estimate.vy_mps,
                             largest_sigma(vxx, vxy, vyy))
        for other in [o for o, entry in latest.items() if local - entry[0] > NEIGHBOUR_STALE_S]:
            del latest[other]  # gone out of reach (or silent): no longer extrapolated

    def _predict(self, local: float, filter_local: float, compass: tuple[float, float]) -> float:
        """Bring the filter from local time `filter_local` (its state's) to `local`; the heading then,
        from `compass`, the (local time, yaw) of the latest fix."""
        self.estimator.predict(max(local - filter_local, 0.0))
        self.filter_local = local
        # The compass is read at the fix; since then the robot has turned at the rate it commanded.
        stamp, yaw = compass
        return yaw + self.yaw_rate * (local - stamp)

    def _observe(self, local: float, yaw: float) -> Observation:
        """What the agent sees at local time `local`: its own estimate and the others'."""
        # Neither robot knows where either is better than its filter does: each other robot is
        # made larger by UNCERTAINTY_SIGMAS standard deviation of both position estimates, and moved
        # on at its estimated velocity from the moment its estimate arrived.
        own_sigma = self.estimator.position_sigma_m
        radius = self.radius_m
        neighbours = tuple(
            Neighbour(o, (x + vx * (local - t0), y + vy * (local - t0)), (vx, vy),
                      radius + UNCERTAINTY_SIGMAS * (own_sigma + sigma))
            for o, (t0, x, y, vx, vy, sigma) in sorted(self.latest.items()))
        reports, self.reports = tuple(self.reports), []
        return Observation(self.estimator.position, yaw, self.estimator.velocity_along(yaw), neighbours,
                           self._sensed(local), own_sigma, reports)

    def _ask_plan(self) -> None:
        """Closed loop: when the agent asks for a new plan, ask the orchestrator (ctl/replan) from a
        thread of its own, the loop ticking on (the agent holds still meanwhile)."""
        request = getattr(self.agent, "replan_request", None)
        if request is None or self._asking is not None:
            return
        asked = {"position": list(request.position), "energy_j": list(request.energy_j), "robot": self.robot_id}

        def ask() -> None:
            try:
                reply = self.bus.get(REPLAN, timeout_s=REPLAN_TIMEOUT_S, request=asked)
            except Exception:  # noqa: BLE001 -- no new plan: the robot goes home
                reply = None
            self._answer.append(reply)

        self._asking = threading.Thread(target=ask, name="replan", daemon=True)
        self._asking.start()

    def _take_plan(self) -> None:
        """Closed loop: hand the agent the new plan once the orchestrator's answer has come."""
        if self._asking is None or not self._answer:
            return
        reply = self._answer.pop()
        self._asking = None
        request = getattr(self.agent, "replan_request", None)
        data = (reply or {}).get("plan")
        if data is None or request is None:
            self.agent.replanned((), ())  # type: ignore[attr-defined]
            return
        plan = self.scenario.plan_from_json(data)
        need = replan_need_j(self.scenario, request.energy_j, float((reply or {}).get("yield_ratio", 1.0)))
        self.agent.replanned(wet_stops(self.scenario, plan, need), home_via(plan))  # type: ignore[attr-defined]

    def _sensed(self, local: float) -> tuple[tuple[float, float], ...]:
        """The latest proximity reading, carried to `local` by the robot's own commanded motion since."""
        reading = self.proximity
        if reading is None or not 0.0 <= local - reading.stamp_local_s <= PROXIMITY_STALE_S:
            return ()
        dt = local - reading.stamp_local_s
        turn, ahead = self.yaw_rate * dt, self.speed * dt
        c, s = math.cos(turn), math.sin(turn)
        # In the robot's frame now: back by the distance driven, then turned back by the angle turned.
        return tuple((c * (x - ahead) + s * y, -s * (x - ahead) + c * y) for x, y in reading.points)

    def _publish_command(self, command: Command, now: float, local: float) -> None:
        """Send the tick's command, stamped on the local clock."""
        # A command the emulated network loses still travels, marked lost: the server does not apply
        # it, but learns how far this robot has got (MAX_ROBOT_LAG_S). Its latency is drawn before
        # its loss, as the seed's streams have always had them.
        latency = self.net.latency_s()
        envelope = Envelope(CmdVel(local, command.v_mps, command.omega_rps), now, latency, not self.net.deliver())
        self.bus.publish(CmdVel.topic(self.robot_id), envelope.to_json())

    def _publish_estimate(self, now: float, local: float, yaw: float) -> None:
        """Every ESTIMATE_EVERY_TICKS ticks, unless the network drops it, the filter's estimate."""
        if self.timer.ticks % ESTIMATE_EVERY_TICKS or not self.net.deliver():
            return
        estimate = Estimate.from_json(self.estimator.estimate(yaw, local))
        data = Envelope(estimate, now, self.net.latency_s()).to_json()
        self.bus.publish(Estimate.topic(self.robot_id), data)  # for the log
        self.bus.publish(cell_topic(cell_of(estimate.x_m, estimate.y_m), self.robot_id), data)  # for the robots near

    def _publish_events(self, local: float) -> None:
        """The agent's events of this tick, for the physics server to record."""
        for event in self.agent.drain_events():
            msg = AgentEventMessage(event.kind, event.stop, event.detail, local)
            self.bus.publish(AgentEventMessage.topic(self.robot_id), msg.to_json())
