"""The centralized runner: physics and every agent in lockstep, perfect state, one clock."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import Self

from agents.interface import Agent, Command, Observation
from agents.wet import home_via
from planner.fleet_plan import FleetPlan
from planner.plan import Plan
from testbed.config.roster import (
    WET_ID,
    make_agent,
    shared_harvesters,
    wet_ids,
    wet_stops,
)
from testbed.config.scenario import Scenario
from testbed.log.report import RoundRecord
from testbed.runners.replanner import Replanner
from testbed.sim.physics_round import PhysicsRound
from testbed.viz.live import open_live


def run_centralized(scenario: Scenario, plan: Plan | FleetPlan, *, seed: int, round_no: int = 1,
                    log_path: str | None = None, run_meta: Mapping | None = None,
                    physics_hz: int | None = None, solver_iterations: int | None = None, gui: bool = False,
                    progress: Callable[[float], None] | None = None, live: str | None = None,
                    speed: float | None = None) -> RoundRecord:
    """Execute one round of a plan (a fleet's: every WET robot its tour) and measure it; `live`: serve it
    over Foxglove's WebSocket protocol at HOST:PORT while it runs; `speed`: simulated time at most that
    many times wall time (None: as fast as the machine goes)."""
    with CentralizedRound(scenario, plan, seed=seed, round_no=round_no, log_path=log_path, run_meta=run_meta,
                          physics_hz=physics_hz, solver_iterations=solver_iterations, gui=gui, live=live) as round_:
        wall0 = time.monotonic()
        while (record := round_.tick()) is None:
            if progress is not None:
                progress(round_.time_s)
            if speed is not None and (ahead := round_.time_s / speed - (time.monotonic() - wall0)) > 0:
                time.sleep(ahead)
        return record


class CentralizedRound:
    """A centralized round stepped one control tick at a time: every agent sees the same instant and acts
    on it, then the physics runs to the next tick. A robot given a command in `tick` is driven by it
    instead of its agent (a learning policy's action)."""

    def __init__(self, scenario: Scenario, plan: Plan | FleetPlan, *, seed: int, round_no: int = 1,
                 log_path: str | None = None, run_meta: Mapping | None = None, physics_hz: int | None = None,
                 solver_iterations: int | None = None, gui: bool = False, live: str | None = None) -> None:
        self.scenario, self.seed = scenario, seed
        view = open_live(live, scenario.name)
        try:
            self.physics = PhysicsRound(scenario, plan, seed=seed, round_no=round_no, log_path=log_path,
                                        run_meta=run_meta, physics_hz=physics_hz,
                                        solver_iterations=solver_iterations, gui=gui, live=view)
        except BaseException:
            if view is not None:
                view.close()
            raise
        physics = self.physics
        physics.processes = (("centralized", os.getpid()),)
        own = dict(zip(wet_ids(scenario), plan.tours, strict=True)) if isinstance(plan, FleetPlan) else {WET_ID: plan}
        shared = {i: shared_harvesters(list(own.values()), n) for n, i in enumerate(own)}
        try:
            # A noncooperative robot's agent is built with wet0's plan, which it ignores.
            self.agents = {i: make_agent(scenario, own.get(i, own[WET_ID]), i, seed, shared.get(i, ()))
                           for i in physics.ids}
        except BaseException:
            physics.close()
            raise
        self.wets = {i: self.agents[i] for i in own}
        self.replanner = Replanner(scenario, plan, seed)
        self.every = max(1, physics.world.physics_hz // scenario.testbed.control_hz)
        self._observed: dict[str, Observation] | None = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """End the physics (and its log); idempotent."""
        self.physics.close()

    @property
    def time_s(self) -> float:
        """Simulated seconds since the round's start."""
        return self.physics.world.time_s

    def observe(self) -> dict[str, Observation]:
        """What every robot sees at this tick (the same until the tick is taken)."""
        if self._observed is None:
            # One clock: every agent sees the same instant and acts on it before physics moves.
            observations = self.physics.observe_all()
            # The harvesters' reports reach every WET robot alike (they broadcast on their own radio).
            reports = tuple(self.physics.arrived_reports())
            for i in self.wets:
                observations[i] = replace(observations[i], reports=reports)
            self._observed = observations
        return self._observed

    def tick(self, commands: Mapping[str, Command] | None = None) -> RoundRecord | None:
        """One control tick, then the physics to the next; the round's record once it is over."""
        physics, t = self.physics, self.time_s
        commands = commands or {}
        observations = self.observe()
        self._observed = None
        for i, agent in self.agents.items():
            physics.command(i, commands[i] if i in commands else agent.step(observations[i], t))
        for i, wet in self.wets.items():
            if i not in commands:
                physics.agent_events(wet.drain_events(), robot=i)
                _answer_replan(self.scenario, physics, wet, i, self.replanner)
        if (record := self._over(t, commands)) is not None:
            return record
        for _ in range(self.every):
            physics.step()
        return None

    def _over(self, t: float, commands: Mapping[str, Command]) -> RoundRecord | None:
        """The record if the round ends at this tick: every WET robot's agent done, time up, or a stall."""
        physics, wets = self.physics, self.wets
        # A WET robot a policy drives has no agent to say it is done: whoever drives it ends the round.
        if not commands.keys() & wets.keys() and all(wet.done for wet in wets.values()):
            return physics.finish(True)
        limit = self.scenario.testbed.max_round_s
        if t >= limit:
            late = ", ".join(i for i, wet in wets.items() if not wet.done)
            what = "the WET robot was" if len(wets) == 1 else f"{late} were"
            return physics.finish(False, f"{what} not back at the start after testbed.max_round_s = {limit:g} s")
        stall = physics.stalled()
        return None if stall is None else physics.finish(False, stall)


def _answer_replan(scenario: Scenario, physics: PhysicsRound, wet: Agent, robot: str, replanner: Replanner) -> None:
    """Closed loop: the round's planner answers a WET robot's request for a new plan at once; simulated
    time waits for it (Replanner: in a fleet the first robot to ask takes every re-plan)."""
    if (request := getattr(wet, "replan_request", None)) is None:
        return
    got = replanner.answer(request, robot)
    if got.plan is None:
        wet.replanned((), ())  # type: ignore[attr-defined]
        return
    physics.replanned(got.plan, robot, got.yield_ratio)
    wet.replanned(wet_stops(scenario, got.plan, got.need_j), home_via(got.plan))  # type: ignore[attr-defined]
