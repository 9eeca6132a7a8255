"""`parallel_env`: wetbed's centralized loop as a PettingZoo ParallelEnv, one step one control tick.

The robots in `learners` are driven by the actions (a body twist within the robot's limits); every
other robot runs its built-in agent. The episode ends (`terminations`) when the round is over: with a
WET robot learning, once every harvester holds its requirement and every learning WET robot is back at
its start; with none, when the built-in WET agents are done. It is cut short (`truncations`) at
`testbed.max_round_s`. A round that stalls ends the episode too, its fault in the infos.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from agents.drive import DriveLimits
from agents.interface import Command
from planner.errors import BadInputError
from planner.fleet import plan_fleet
from planner.fleet_plan import FleetPlan
from planner.plan import Plan
from planner.schemes import plan_scheme
from testbed.config.roster import home_of, is_wet, robot_ids, wet_ids
from testbed.config.scenario import Scenario, load
from testbed.env.observe import Layout, observation
from testbed.log.report import RoundRecord
from testbed.runners.centralized import CentralizedRound


@dataclass(frozen=True)
class RewardConfig:
    """The reward of one step: minus `time_per_s` per simulated second, plus `energy` times the share of
    the floor's total requirement delivered in the step (toward each harvester's requirement, not beyond;
    WET robots only), minus `collision` per new contact the robot is in."""

    time_per_s: float = 1.0
    energy: float = 100.0
    collision: float = 10.0


class WetbedParallelEnv(ParallelEnv):
    """A round of centralized mode in which the `learners` act (see the module docstring)."""

    metadata = {"name": "wetbed_v0", "render_modes": []}

    def __init__(self, scenario: Scenario | str | Path, *, learners: Sequence[str] = ("wet0",),
                 seed: int | None = None, reward: RewardConfig = RewardConfig(), plan: Plan | FleetPlan | None = None,
                 log_path: str | None = None) -> None:
        self.scenario = scenario if isinstance(scenario, Scenario) else load(scenario)
        ids = robot_ids(self.scenario)
        unknown = [robot for robot in learners if robot not in ids]
        if unknown or not learners:
            raise BadInputError(f"learners must name robots of {self.scenario.name} ({', '.join(ids)}), "
                                f"got {', '.join(unknown) or 'none'}")
        self.possible_agents = list(dict.fromkeys(learners))
        self.agents: list[str] = []
        self.reward_config = reward
        self.log_path = log_path
        self.seed = self.scenario.seed if seed is None else int(seed)
        self.plan = plan if plan is not None else _plan(self.scenario, self.seed)
        self.limits = DriveLimits()
        s = self.scenario
        w, h = s.area.size_m
        self.layout = Layout((float(w), float(h)), s.harvester_array()[:, :2].copy(), self.limits.max_speed_mps,
                             s.testbed.max_round_s)
        self.requirement_j = float(s.harvesters.requirement_j)
        self.round: CentralizedRound | None = None
        self.record: RoundRecord | None = None
        self._last: tuple[dict, dict] = ({}, {})
        self._log_at = 0  # the entries of the world's collision log already rewarded
        # One space object per agent, the same every call, as PettingZoo asks.
        v, w = self.limits.max_speed_mps, self.limits.max_omega_rps
        self._observation_spaces = {a: spaces.Box(-2.0, 2.0, shape=(self.layout.length,), dtype=np.float32)
                                    for a in self.possible_agents}
        self._action_spaces = {a: spaces.Box(np.array([-v, -w], np.float32), np.array([v, w], np.float32),
                                             dtype=np.float32) for a in self.possible_agents}

    def observation_space(self, agent: str) -> spaces.Box:
        """The observation of `agent`: see testbed.env.observe.Layout for its fields."""
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        """A body twist: forward speed (m/s) and yaw rate (rad/s), within the robot's limits."""
        return self._action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """A new round (the same seed, the same round); the learners' first observations."""
        self.close()
        if seed is not None:
            self.seed = int(seed)
        self.round = CentralizedRound(self.scenario, self.plan, seed=self.seed, log_path=self.log_path)
        self.record = None
        self.agents = list(self.possible_agents)
        self._delivered = self._delivered_share(self._world().energy_j)
        self._log_at = 0
        self._last = self._observations(), {a: self._info(a) for a in self.agents}
        return self._last

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """One control tick with the learners' actions; observations, rewards, terminations, truncations, infos."""
        round_ = self._running()
        commands = {a: self._command(a, actions.get(a)) for a in self.agents}
        dt = 1.0 / self.scenario.testbed.control_hz
        record = round_.tick(commands)
        truncated = False
        if record is None:  # the world is still open: see it, then end the round if the mission is over
            delivered = self._delivered_share(self._world().energy_j)
            contacts = self._new_contacts()
            rewards = {a: self._reward(a, dt, delivered - self._delivered, contacts[a]) for a in self.agents}
            self._delivered = delivered
            self._last = self._observations(), {a: self._info(a) for a in self.agents}
            done = self._mission_done()
            truncated = not done and round_.time_s >= self.scenario.testbed.max_round_s
            if done or truncated:
                limit = self.scenario.testbed.max_round_s
                record = round_.physics.finish(done, None if done else f"testbed.max_round_s = {limit:g} s reached")
        else:  # the round ended itself (its agents done, or a stall) and closed its world
            delivered = self._delivered_share(record.energy_j)
            rewards = {a: self._reward(a, dt, delivered - self._delivered, 0) for a in self.agents}
            self._delivered = delivered
        self.record = record
        observations, infos = self._last
        if record is not None:
            infos = {a: dict(infos[a], completed=record.completed, fault=record.fault) for a in infos}
        terminations = dict.fromkeys(self.agents, record is not None and not truncated)
        truncations = dict.fromkeys(self.agents, truncated)
        if record is not None:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def close(self) -> None:
        """End the current round (its log closed); idempotent."""
        if self.round is not None:
            self.round.close()
            self.round = None

    # --- the pieces ------------------------------------------------------------------------------

    def _running(self) -> CentralizedRound:
        if self.round is None or not self.agents:
            raise RuntimeError("step() before reset(), or after the episode ended: call reset()")
        return self.round

    def _command(self, agent: str, action: Any) -> Command:
        if action is None:
            return Command(0.0, 0.0)
        space = self.action_space(agent)
        v, w = np.clip(np.asarray(action, np.float64).reshape(2), space.low, space.high)
        return Command(float(v), float(w))

    def _observations(self) -> dict[str, np.ndarray]:
        world = self._world()
        fraction = world.energy_j / self.requirement_j
        poses = {i: world.pose(i) for i in world.robot_ids}
        out = {}
        for a in self.agents:
            pose = poses[a]
            others = [p[:2] for o, p in poses.items() if o != a]
            home = home_of(self.scenario, a) if is_wet(a) else pose[:2]
            speed = math.hypot(*world.velocity(a))
            out[a] = observation(self.layout, pose, speed, world.time_s, home, others, fraction)
        return out

    def _new_contacts(self) -> Counter[str]:
        """How many contacts each body began since the last step (from the world's collision log)."""
        log = self._world().collision_log
        new, self._log_at = log[self._log_at:], len(log)
        return Counter(name for _, one, other in new for name in (one, other))

    def _delivered_share(self, energy: np.ndarray) -> float:
        return float(np.minimum(energy, self.requirement_j).sum() / (self.requirement_j * len(energy)))

    def _mission_done(self) -> bool:
        """With a WET robot learning: every harvester satisfied and every learning WET robot home."""
        wets = [a for a in self.possible_agents if is_wet(a)]
        if not wets or self._delivered < 1.0 - 1e-9:
            return False
        tolerance = self.scenario.testbed.arrival_tolerance_m
        world = self._world()
        return all(math.dist(world.pose(a)[:2], home_of(self.scenario, a)) <= tolerance for a in wets)

    def _reward(self, agent: str, dt: float, gained: float, contacts: int) -> float:
        c = self.reward_config
        energy = c.energy * gained if is_wet(agent) else 0.0
        return float(-c.time_per_s * dt + energy - c.collision * contacts)

    def _info(self, agent: str) -> dict:
        world = self._world()
        return {"time_s": world.time_s, "energy_j": world.energy_j.tolist(), "collisions": dict(world.collisions),
                "clearance_m": world.min_clearance_m}

    def _world(self) -> Any:
        if self.round is None:
            raise RuntimeError("no round: call reset()")
        return self.round.physics.world


def _plan(scenario: Scenario, seed: int) -> Plan | FleetPlan:
    """The joint plan the built-in WET agents drive (a fleet's joint fleet plan)."""
    if len(wet_ids(scenario)) > 1:
        return plan_fleet(scenario.problem(), np.array(scenario.wet_robot.homes, float), "joint")
    return plan_scheme("joint", scenario.problem(), seed=seed)


def parallel_env(scenario: Scenario | str | Path, *, learners: Sequence[str] = ("wet0",), seed: int | None = None,
                 **options: Any) -> WetbedParallelEnv:
    """The PettingZoo ParallelEnv over centralized mode in which `learners` act (options: reward, plan,
    log_path)."""
    return WetbedParallelEnv(scenario, learners=learners, seed=seed, **options)
