"""The centralized runner: physics and every agent in lockstep, perfect state, one clock."""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import replace

from agents.interface import Agent
from agents.wet import home_via
from planner.fleet_plan import FleetPlan
from planner.plan import Plan
from testbed.config.roster import (
    WET_ID,
    home_of,
    make_agent,
    missing_j,
    shared_harvesters,
    wet_ids,
    wet_stops,
)
from testbed.config.scenario import Scenario
from testbed.log.report import RoundRecord
from testbed.runners.replanner import replan
from testbed.sim.physics_round import PhysicsRound
from testbed.viz.live import open_live


def run_centralized(scenario: Scenario, plan: Plan | FleetPlan, *, seed: int, round_no: int = 1,
                    log_path: str | None = None, run_meta: Mapping | None = None,
                    physics_hz: int | None = None, solver_iterations: int | None = None, gui: bool = False,
                    progress: Callable[[float], None] | None = None, live: str | None = None) -> RoundRecord:
    """Execute one round of a plan (a fleet's: every WET robot its tour) and measure it; `live`: serve it
    over Foxglove's WebSocket protocol at HOST:PORT while it runs."""
    view = open_live(live, scenario.name)
    try:
        physics = PhysicsRound(scenario, plan, seed=seed, round_no=round_no, log_path=log_path,
                               run_meta=run_meta, physics_hz=physics_hz, solver_iterations=solver_iterations,
                               gui=gui, live=view)
    except BaseException:
        if view is not None:
            view.close()
        raise
    physics.processes = (("centralized", os.getpid()),)
    own = dict(zip(wet_ids(scenario), plan.tours, strict=True)) if isinstance(plan, FleetPlan) else {WET_ID: plan}
    shared = {i: shared_harvesters(list(own.values()), n) for n, i in enumerate(own)}
    try:
        # A noncooperative robot's agent is built with wet0's plan, which it ignores.
        agents = {i: make_agent(scenario, own.get(i, own[WET_ID]), i, seed, shared.get(i, ())) for i in physics.ids}
        wets = {i: agents[i] for i in own}
        replanning: list[str] = []  # the WET robot that takes the round's re-plans, once one has asked
        every = max(1, physics.world.physics_hz // scenario.testbed.control_hz)
        limit = scenario.testbed.max_round_s
        while True:
            t = physics.world.time_s
            if physics.world.steps % every == 0:
                # One clock: every agent sees the same instant and acts on it before physics moves.
                observations = physics.observe_all()
                # The harvesters' reports reach every WET robot alike (they broadcast on their own radio).
                reports = tuple(physics.arrived_reports())
                for i in wets:
                    observations[i] = replace(observations[i], reports=reports)
                for i, agent in agents.items():
                    physics.command(i, agent.step(observations[i], t))
                for i, wet in wets.items():
                    physics.agent_events(wet.drain_events(), robot=i)
                    _answer_replan(scenario, physics, wet, i, seed, replanning)
                if progress is not None:
                    progress(t)
                if all(wet.done for wet in wets.values()):
                    return physics.finish(True)
                if t >= limit:
                    late = ", ".join(i for i, wet in wets.items() if not wet.done)
                    what = "the WET robot was" if len(wets) == 1 else f"{late} were"
                    return physics.finish(False, f"{what} not back at the start after "
                                                 f"testbed.max_round_s = {limit:g} s")
                if (stall := physics.stalled()) is not None:
                    return physics.finish(False, stall)
            physics.step()
    finally:
        physics.close()


def _answer_replan(scenario: Scenario, physics: PhysicsRound, wet: Agent, robot: str, seed: int,
                   replanning: list[str]) -> None:
    """Closed loop: the round's planner answers a WET robot's request for a new plan at once; simulated
    time waits for it. In a fleet the first WET robot to ask takes every re-plan of the round (each
    covers all that is missing); another that asks is told to go home, as the orchestrator does."""
    if (request := getattr(wet, "replan_request", None)) is None:
        return
    busy = bool(replanning) and replanning != [robot]
    new = None if busy else replan(scenario, request, seed + physics.replans + 1, home=home_of(scenario, robot))
    if new is not None:
        physics.replanned(new, robot)
        replanning[:] = [robot]
    wet.replanned(wet_stops(scenario, new, missing_j(scenario, request.energy_j))  # type: ignore[attr-defined]
                  if new is not None else (), home_via(new) if new is not None else ())
