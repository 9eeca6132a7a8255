"""`gym_env`: one robot of the parallel environment as a Gymnasium Env (every other robot built in)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from testbed.config.scenario import Scenario
from testbed.env.parallel import WetbedParallelEnv


class WetbedEnv(gymnasium.Env):
    """The round with `robot` driven by the actions: WetbedParallelEnv with one learner."""

    metadata = {"render_modes": []}

    def __init__(self, scenario: Scenario | str | Path, *, robot: str = "wet0", **options: Any) -> None:
        self.parallel = WetbedParallelEnv(scenario, learners=(robot,), **options)
        self.robot = robot
        self.observation_space = self.parallel.observation_space(robot)
        self.action_space = self.parallel.action_space(robot)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """A new round; the robot's first observation."""
        super().reset(seed=seed)
        observations, infos = self.parallel.reset(seed=seed, options=options)
        return observations[self.robot], infos[self.robot]

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        """One control tick with the robot's action."""
        observations, rewards, terminations, truncations, infos = self.parallel.step({self.robot: action})
        r = self.robot
        return observations[r], rewards[r], terminations[r], truncations[r], infos[r]

    def close(self) -> None:
        """End the current round."""
        self.parallel.close()


def gym_env(scenario: Scenario | str | Path, robot: str = "wet0", **options: Any) -> WetbedEnv:
    """The Gymnasium Env over centralized mode in which `robot` acts (options: seed, reward, plan, log_path)."""
    return WetbedEnv(scenario, robot=robot, **options)
