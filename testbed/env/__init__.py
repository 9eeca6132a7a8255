"""Learning environments over centralized mode: a PettingZoo ParallelEnv and a Gymnasium Env.

Needs the `rl` extra (`pip install -e '.[rl]'`: gymnasium and pettingzoo)."""

from testbed.env.parallel import RewardConfig, WetbedParallelEnv, parallel_env
from testbed.env.single import WetbedEnv, gym_env

__all__ = ["RewardConfig", "WetbedEnv", "WetbedParallelEnv", "gym_env", "parallel_env"]
