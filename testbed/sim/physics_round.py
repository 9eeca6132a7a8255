"""One round's physics side: the world stepped, measured and recorded, whatever runs the robots."""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from agents.interface import AgentEvent, Command, Neighbour, Observation, Report
from planner.fleet_plan import FleetPlan, fleet_to_json
from planner.plan import Plan, plan_to_json
from testbed.config.roster import WET_ID, is_wet, orca_params, robot_ids, robot_starts, wet_ids
from testbed.config.scenario import Scenario
from testbed.log.recorder import Recorder
from testbed.log.recorder_process import PipedRecorder
from testbed.log.report import Event, RoundRecord, tours
from testbed.sim.feedback import Reporter
from testbed.sim.sensors import PROXIMITY_RANGE_M
from testbed.sim.stall import StallWatch
from testbed.sim.world import World

POSE_HZ = 30
POWER_HZ = 10
ENERGY_HZ = 1


def _every(physics_hz: int, rate_hz: int) -> int:
    """Physics steps between two samples at rate_hz (at least that rate)."""
    return max(1, physics_hz // rate_hz)


class PhysicsRound:
    """Steps the world for one round and writes everything the contract logs, in simulated time."""

    def __init__(self, scenario: Scenario, plan: Plan | FleetPlan, *, seed: int, round_no: int = 1,
                 log_path: str | None = None, run_meta: Mapping | None = None,
                 physics_hz: int | None = None, solver_iterations: int | None = None, gui: bool = False,
                 recorder_process: bool = True, live: Any = None):
        # recorder_process: write the log from a process of its own (PipedRecorder), or here.
        # live: a sink that gets every logged message too (testbed.viz.live.LiveView), closed with the round.
        self.scenario = scenario
        # As the log and the round's record carry it: plan/1, or a fleet's plan/2.
        self.plan = fleet_to_json(plan, scenario.name) if isinstance(plan, FleetPlan) else plan_to_json(plan, scenario.name)
        self.fleet = isinstance(plan, FleetPlan)
        self.tours = dict(tours(self.plan))  # each WET robot's tour: start, stops, predicted legs
        self.seed = seed
        self.round_no = round_no
        self.ids = robot_ids(scenario)
        self.wet_ids = wet_ids(scenario)
        self.radius = {i: orca_params(scenario, i).radius_m for i in self.ids}
        self.events: list[Event] = []
        self.log_path = log_path
        self.world = World(scenario, robot_starts(scenario, seed), physics_hz=physics_hz,
                           solver_iterations=solver_iterations, gui=gui, seed=seed)
        try:
            writer = PipedRecorder if recorder_process else Recorder
            self.recorder = (writer(log_path, scenario_text=scenario.text, run=dict(run_meta or {}))
                             if log_path else None)
        except BaseException:
            self.world.close()
            raise
        self.live = live
        if live is not None and self.recorder is not None:
            self.recorder.live = live
        hz = self.world.physics_hz
        # The slower rates are whole multiples of the pose period, and never below their own rate.
        self._pose_every = _every(hz, POSE_HZ)
        self._power_every = self._pose_every * max(1, _every(hz, POWER_HZ) // self._pose_every)
        self._energy_every = self._pose_every * max(1, _every(hz, ENERGY_HZ) // self._pose_every)
        self._collisions_logged = 0
        self.stalls = {robot: StallWatch([s["anchor"] for s in tour["stops"]], tour["start"], scenario.testbed.stall_s)
                       for robot, tour in self.tours.items()}
        # Harvesters report their energy only where someone listens: under closed-loop charging.
        self.reporter = Reporter(scenario.harvesters.feedback, scenario.harvesters.requirement_j,
                                 len(scenario.harvesters.positions), seed) \
            if scenario.wet_robot.charging == "closed-loop" else None
        self.replans = 0
        self.processes: tuple[tuple[str, int], ...] = ()
        self._wall0 = time.monotonic()
        self._closed = False
        self._record_start()

    def start_clock(self) -> None:
        """Count wall time from now: a distributed round starts once every process is up."""
        self._wall0 = time.monotonic()

    # --- recording -----------------------------------------------------------------------------

    def _record_start(self) -> None:
        r = self.recorder
        self.events.append(Event(0.0, "start"))
        if r is None:
            return
        r.plan(0.0, self.plan)
        drawn = [_route_of(tour) for tour in self.tours.values()]
        anchors = [a for _, _, stops in drawn for a in stops]
        (route, start, _), others = drawn[0], [(route, start) for route, start, _ in drawn[1:]]
        r.scene(0.0, self.scenario.area.size_m, self.scenario.harvesters.positions, anchors, route, start,
                self.scenario.obstacle_bodies(), others)
        r.round_event(0.0, self.round_no, "start", None, f"scenario {self.scenario.name}, seed {self.seed}")
        expected = self.plan["predicted"]["makespan_s" if self.fleet else "total_s"]
        fleet = f" by {len(self.tours)} WET robots" if self.fleet else ""
        r.event(0.0, "INFO", f"round {self.round_no} starts: {len(anchors)} stops planned{fleet}, "
                             f"{expected:.1f} s expected")
        self._sample(force=True)

    def _sample(self, force: bool = False) -> None:
        r, w = self.recorder, self.world
        steps = w.steps
        if r is None or not (force or steps % self._pose_every == 0):
            return  # every other rate is a multiple of the pose period
        t = w.time_s
        for i in self.ids:
            r.pose(t, i, *w.pose(i))
        if force or steps % self._power_every == 0:
            p_in, p_dc, los = w.links()
            r.harvester_power(t, p_in, p_dc, los)
            if w.radio is not None:
                r.links(t, w.pose(WET_ID)[:2], self.scenario.harvesters.positions, p_in, los)  # wet0's links
        if force or steps % self._energy_every == 0:
            r.harvester_energy(t, w.energy_j)
            self._summary(t, completed=False, fault=None)

    def _summary(self, t: float, completed: bool, fault: str | None) -> None:
        """/round/summary: what the physics measured so far that no other topic carries."""
        if self.recorder is None:
            return
        w = self.world
        clearance = w.min_clearance_m
        self.recorder.message(t, "/round/summary", "wetbed.RoundSummary", {
            "round": self.round_no, "completed": completed, "fault": fault, "collisions": w.collisions,
            "min_clearance_m": float(clearance) if math.isfinite(clearance) else 0.0,
            "requirement_j": [self.scenario.harvesters.requirement_j] * len(self.scenario.harvesters.positions),
            "sim_s": t, "wall_s": time.monotonic() - self._wall0,
            "processes": [{"name": n, "pid": int(pid)} for n, pid in self.processes]}
            | ({} if self.reporter is None else {"replans": self.replans}))

    def agent_events(self, events: list[AgentEvent], t_s: float | None = None, robot: str = WET_ID) -> None:
        """Record a WET robot's events at the current (or given) simulated time."""
        t = self.world.time_s if t_s is None else t_s
        named = robot if self.fleet else None  # one WET robot's events name none, as before fleets
        for e in events:
            self.events.append(Event(t, e.kind, e.stop, e.detail, named))
            self.stalls[robot].event(e.kind, e.stop, e.detail, t)
            if self.recorder is not None:
                self.recorder.round_event(t, self.round_no, e.kind, e.stop, e.detail, named)
                where = "the start" if e.stop is None else f"stop {e.stop + 1}"
                text = {"arrive": f"{robot} arrives at {where}",
                        "dwell_start": f"{robot} starts dwelling at {where} ({e.detail})",
                        "dwell_end": f"{robot} ends dwelling at {where} ({e.detail})"}.get(e.kind, e.kind)
                self.recorder.event(t, "INFO", text)

    # --- stepping ------------------------------------------------------------------------------

    def command(self, robot_id: str, command: Command, stamp_local_s: float | None = None) -> None:
        """Apply (and record) a robot's velocity command."""
        self.world.set_command(robot_id, command)
        if self.recorder is not None:
            t = self.world.time_s
            self.recorder.cmd_vel(t, robot_id, t if stamp_local_s is None else stamp_local_s,
                                  command.v_mps, command.omega_rps)

    def step(self) -> None:
        """One physics step, sampled into the log at the contract's rates."""
        w = self.world
        w.step()
        if self.reporter is not None:
            self.reporter.read(w.time_s, w.energy_j)
        if self.recorder is None:
            return
        self._sample()
        if w.steps % w.contact_every == 0 and len(w.collision_log) > self._collisions_logged:
            for t, a, b in w.collision_log[self._collisions_logged:]:
                self.recorder.event(t, "WARNING", f"collision: {a} and {b}")
            self._collisions_logged = len(w.collision_log)

    def arrived_reports(self) -> list[Report]:
        """The harvesters' reports that have reached the WET robot by now, each once, logged."""
        if self.reporter is None:
            return []
        reports = self.reporter.arrived(self.world.time_s)
        if self.recorder is not None:
            for r in reports:
                self.recorder.harvester_report(self.world.time_s, r.harvester, r.energy_j, r.stamp_s)
        return reports

    def replanned(self, plan: Plan, robot: str = WET_ID, yield_ratio: float = 1.0) -> None:
        """A new plan a WET robot drives next (closed-loop charging): logged, counted, watched;
        `yield_ratio`: the harvesters' yield over the planner's that it was made for."""
        self.replans += 1
        data = plan_to_json(plan, self.scenario.name)
        t = self.world.time_s
        self.stalls[robot].anchors += [(float(s["anchor"][0]), float(s["anchor"][1])) for s in data["stops"]]
        if self.recorder is not None:
            self.recorder.plan(t, data)
            self.recorder.event(t, "INFO", f"re-plan {self.replans} for {robot}: {len(data['stops'])} stops for what "
                                           f"the harvesters still miss over their yield shown ({yield_ratio:.2f} of "
                                           f"the planner's), {data['predicted']['total_s']:.1f} s expected")

    def observe_all(self) -> dict[str, Observation]:
        """Perfect state for every robot: its true pose and velocity, and every other robot's."""
        w = self.world
        poses = {i: w.pose(i) for i in self.ids}
        velocities = {i: w.velocity(i) for i in self.ids}
        seen = {i: Neighbour(i, poses[i][:2], velocities[i], self.radius[i]) for i in self.ids}
        return {i: Observation(poses[i][:2], poses[i][2], velocities[i],
                               tuple(n for j, n in seen.items() if j != i), self.proximity(i)) for i in self.ids}

    def proximity(self, robot_id: str) -> tuple[tuple[float, float], ...]:
        """What a robot's proximity ring sees (only WET robots carry one), exact."""
        return tuple(self.world.proximity(robot_id, PROXIMITY_RANGE_M)) if is_wet(robot_id) else ()

    def stalled(self) -> str | None:
        """The fault to end the round with if a WET robot has made no progress for stall_s."""
        for robot in self.wet_ids:
            fault = self._stalled(robot)
            if fault is not None:
                return fault
        return None

    def _stalled(self, robot: str) -> str | None:
        w, stall = self.world, self.stalls[robot]
        x, y, _ = w.pose(robot)
        if not stall.stalled((x, y), w.time_s):
            return None
        gx, gy = stall.goal
        goal = "the start" if stall.goal_stop >= len(self.tours[robot]["stops"]) else f"stop {stall.goal_stop + 1}"
        others = [(math.dist((x, y), w.pose(i)[:2]), i) for i in self.ids if i != robot]
        near = f"; nearest robot {min(others)[1]} at {min(others)[0]:.2f} m" if others else ""
        return (f"the round stalled: {robot} made no progress for testbed.stall_s = {stall.stall_s:g} s, "
                f"stuck at ({x:.2f}, {y:.2f}) on its way to {goal} ({gx:.2f}, {gy:.2f}){near}")

    # --- ending --------------------------------------------------------------------------------

    def finish(self, completed: bool, fault: str | None = None, uwb_rmse_m: Mapping | None = None) -> RoundRecord:
        """End the round: final samples, the end (or fault) event, the log closed; its record."""
        w = self.world
        processes = self.processes
        t = w.time_s
        kind = "end" if completed else "fault"
        self.events.append(Event(t, kind, None, fault or ""))
        record = RoundRecord(
            round=self.round_no, plan=self.plan, events=tuple(self.events), energy_j=w.energy_j.copy(),
            requirement_j=np.full(len(w.energy_j), self.scenario.harvesters.requirement_j),
            collisions=dict(w.collisions), min_clearance_m=float(w.min_clearance_m)
            if math.isfinite(w.min_clearance_m) else 0.0,
            sim_s=t, wall_s=time.monotonic() - self._wall0, completed=completed, fault=fault,
            processes=processes, log=self.log_path, uwb_rmse_m=uwb_rmse_m,
            replans=None if self.reporter is None else self.replans)
        if self.recorder is not None:
            self._sample(force=True)
            self.recorder.round_event(t, self.round_no, kind, None, fault or "")
            self._summary(t, completed=completed, fault=fault)
            self.recorder.event(t, "INFO" if completed else "ERROR",
                                f"round {self.round_no} ends" if completed else f"round {self.round_no} fault: {fault}")
        self.close()
        return record

    def close(self) -> None:
        """Close the log and the physics client (safe to call twice)."""
        if self._closed:
            return
        self._closed = True
        try:
            if self.recorder is not None:
                self.recorder.close()
        finally:
            try:
                live = getattr(self, "live", None)  # None too where __init__ failed before it
                if live is not None:
                    live.close()
            finally:
                self.world.close()


def _route_of(tour: Mapping) -> tuple[list, list[float], list]:
    """A tour's route polyline (its paths, or straight legs), its start and its anchors."""
    anchors = [s["anchor"] for s in tour["stops"]]
    start = list(tour["start"])
    legs = tour.get("paths")
    route = [start, *anchors, start] if not legs else [legs[0][0]] + [p for leg in legs for p in leg[1:]]
    return route, start, anchors
