"""The learning environments: PettingZoo's and Gymnasium's own checks, a scripted episode that charges
every harvester, the same seed the same episode, and an episode's log read back."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import small_scenario, wetbed
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test, parallel_seed_test

from planner.errors import BadInputError
from testbed.config.scenario import scenario_from_dict, to_toml
from testbed.env import gym_env, parallel_env
from testbed.log.reader import read_log


@pytest.fixture(scope="module")
def small():
    return scenario_from_dict(small_scenario("rl", seed=2, noncooperative=2))


def imitate(env):
    """Actions of the built-in agents for every learner, from the round's own view (the scripted policy)."""
    round_ = env.round
    seen = round_.observe()
    return {a: np.array([(c := round_.agents[a].step(seen[a], round_.time_s)).v_mps, c.omega_rps], np.float32)
            for a in env.agents}


def episode(env, seed):
    """Drive one episode with the imitating policy; (rewards of wet0, the last infos, terminated, truncated)."""
    env.reset(seed=seed)
    rewards = []
    while env.agents:
        _, reward, terminated, truncated, infos = env.step(imitate(env))
        rewards.append(reward["wet0"])
    return rewards, infos["wet0"], terminated["wet0"], truncated["wet0"]


def test_pettingzoo_api_and_seed_tests_pass(small):
    parallel_api_test(parallel_env(small, learners=("wet0", "nc0")), num_cycles=200)
    parallel_seed_test(lambda: parallel_env(small, learners=("wet0", "nc1")), num_cycles=100)


# The action is a twist in m/s and rad/s, as the contract has it, not the [-1, 1] the checker recommends.
@pytest.mark.filterwarnings("ignore:.*symmetric and normalized space")
def test_gymnasium_env_checker_passes(small):
    env = gym_env(small)
    check_env(env, skip_render_check=True)
    assert env.observation_space is env.parallel.observation_space("wet0")


def test_spaces_are_fixed_objects_and_actions_a_twist_within_the_limits(small):
    env = parallel_env(small, learners=("wet0", "nc0"))
    assert env.observation_space("nc0") is env.observation_space("nc0")
    space = env.action_space("wet0")
    assert space.shape == (2,) and space.high[0] == pytest.approx(0.2) and space.high[1] == pytest.approx(1.5)
    observations, _ = env.reset(seed=1)
    assert all(env.observation_space(a).contains(o) for a, o in observations.items())
    with pytest.raises(BadInputError, match="learners must name robots"):
        parallel_env(small, learners=("nc9",))


def test_a_policy_imitating_the_built_in_agent_charges_every_harvester_and_comes_home(small):
    env = parallel_env(small, learners=("wet0",))
    rewards, info, terminated, truncated = episode(env, seed=3)
    assert terminated and not truncated
    assert info["completed"] and info["fault"] is None
    assert min(info["energy_j"]) >= small.harvesters.requirement_j
    # Minus a second per simulated second, plus 100 for the whole requirement delivered, no contact.
    assert sum(rewards) == pytest.approx(100.0 - info["time_s"], abs=1.0)


def test_the_same_seed_gives_the_same_episode(small):
    env = parallel_env(small, learners=("wet0", "nc0"))
    first, info, *_ = episode(env, seed=5)
    again, info_again, *_ = episode(env, seed=5)
    assert first == again and info == info_again


def test_an_idle_learner_is_truncated_at_the_round_limit(small):
    data = small_scenario("rl-limit", seed=2, noncooperative=1, testbed={"max_round_s": 3.0})
    env = parallel_env(scenario_from_dict(data), learners=("wet0",))
    env.reset()
    steps, total = 0, 0.0
    while env.agents:
        _, reward, terminated, truncated, infos = env.step({"wet0": np.zeros(2, np.float32)})
        steps, total = steps + 1, total + reward["wet0"]
    assert truncated["wet0"] and not terminated["wet0"] and steps == 30  # 3 s at 10 ticks a second
    assert "max_round_s" in infos["wet0"]["fault"]
    # Standing at its start, wet0's beam still reaches a harvester or two: the energy counts, the time too.
    requirement = small.harvesters.requirement_j
    share = np.minimum(infos["wet0"]["energy_j"], requirement).sum() / (requirement * len(infos["wet0"]["energy_j"]))
    assert total == pytest.approx(-3.0 + 100.0 * share, abs=1e-6)


@pytest.mark.e2e
def test_an_episode_writes_a_log_that_replay_reads(small, tmp_path):
    log = tmp_path / "episode.mcap"
    env = parallel_env(small, learners=("wet0",), log_path=str(log))
    _, info, terminated, _ = episode(env, seed=3)
    assert terminated
    read = read_log(log)
    poses = read.poses("wet0")
    assert len(poses) > 10 and poses[-1, 0] == pytest.approx(info["time_s"], abs=0.1)
    scenario = tmp_path / "rl.toml"
    scenario.write_text(to_toml(small_scenario("rl", seed=2, noncooperative=2)))
    replayed = wetbed("replay", log, "--report", tmp_path / "r.json", cwd=tmp_path)
    assert replayed.returncode == 0, replayed.stderr
