"""The centralized runner: physics and every agent in lockstep, perfect state, one clock."""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import replace

from agents.wet import home_via
from planner.plan import Plan
from testbed.config.roster import WET_ID, make_agent, missing_j, wet_stops
from testbed.config.scenario import Scenario
from testbed.log.report import RoundRecord
from testbed.runners.replanner import replan
from testbed.sim.physics_round import PhysicsRound


def run_centralized(scenario: Scenario, plan: Plan, *, seed: int, round_no: int = 1,
                    log_path: str | None = None, run_meta: Mapping | None = None,
                    physics_hz: int | None = None, solver_iterations: int | None = None, gui: bool = False,
                    progress: Callable[[float], None] | None = None) -> RoundRecord:
    """Execute one round of a plan and measure it."""
    physics = PhysicsRound(scenario, plan, seed=seed, round_no=round_no, log_path=log_path,
                           run_meta=run_meta, physics_hz=physics_hz, solver_iterations=solver_iterations,
                           gui=gui)
    physics.processes = (("centralized", os.getpid()),)
    try:
        agents = {i: make_agent(scenario, plan, i, seed) for i in physics.ids}
        wet = agents[WET_ID]
        every = max(1, physics.world.physics_hz // scenario.testbed.control_hz)
        limit = scenario.testbed.max_round_s
        while True:
            t = physics.world.time_s
            if physics.world.steps % every == 0:
                # One clock: every agent sees the same instant and acts on it before physics moves.
                observations = physics.observe_all()
                observations[WET_ID] = replace(observations[WET_ID], reports=tuple(physics.arrived_reports()))
                for i, agent in agents.items():
                    physics.command(i, agent.step(observations[i], t))
                physics.agent_events(wet.drain_events())
                if (request := getattr(wet, "replan_request", None)) is not None:
                    # Closed loop: the round's planner answers at once; simulated time waits for it.
                    new = replan(scenario, request, seed + physics.replans + 1)
                    if new is not None:
                        physics.replanned(new)
                    wet.replanned(wet_stops(scenario, new, missing_j(scenario, request.energy_j))  # type: ignore[attr-defined]
                                  if new is not None else (), home_via(new) if new is not None else ())
                if progress is not None:
                    progress(t)
                if wet.done:
                    return physics.finish(True)
                if t >= limit:
                    return physics.finish(False, f"the WET robot was not back at the start after "
                                                 f"testbed.max_round_s = {limit:g} s")
                if (stall := physics.stalled()) is not None:
                    return physics.finish(False, stall)
            physics.step()
    finally:
        physics.close()
