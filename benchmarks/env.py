"""The learning environment's speed: steps a second with one learner and with every robot learning,
against the centralized loop's own control ticks a second, on the same scenario (paper20 by default).

Every run takes `--steps` steps (control ticks) from a fresh reset with random actions (the learners'
action spaces seeded), the best of `--repeats` kept (the machine may be shared). The centralized loop
is CentralizedRound.tick with every robot's built-in agent: what a step costs without a policy's
observation vectors and rewards.

Run from the repository root: .venv/bin/python -m benchmarks.env [--scenario scenarios/paper20.toml] [--steps 600]
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

from planner.schemes import plan_scheme
from testbed.config.roster import robot_ids
from testbed.config.scenario import load
from testbed.env import parallel_env
from testbed.runners.centralized import CentralizedRound

ROOT = Path(__file__).resolve().parents[1]


def env_rate(scenario_path: str, learners: tuple[str, ...], steps: int, plan: object) -> float:
    """Environment steps a second over `steps` steps of random actions."""
    env = parallel_env(scenario_path, learners=learners, seed=1, plan=plan)
    env.reset(seed=1)
    for k, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(k)
    t0 = time.perf_counter()
    done = 0
    while env.agents and done < steps:
        env.step({a: env.action_space(a).sample() for a in env.agents})
        done += 1
    rate = done / (time.perf_counter() - t0)
    env.close()
    return rate


def loop_rate(scenario_path: str, steps: int, plan: object) -> float:
    """The centralized loop's control ticks a second, every robot its built-in agent."""
    scenario = load(scenario_path)
    with CentralizedRound(scenario, plan, seed=1) as round_:  # type: ignore[arg-type]
        t0 = time.perf_counter()
        done = 0
        while done < steps and round_.tick() is None:
            done += 1
        return done / (time.perf_counter() - t0)


def main() -> None:
    """Print the three rates and their ratios."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper20.toml"))
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    scenario = load(args.scenario)
    plan = plan_scheme("joint", scenario.problem(), seed=1)
    everyone = tuple(robot_ids(scenario))
    print(f"machine: {platform.machine()}, python {platform.python_version()}; {scenario.name}, "
          f"{len(everyone)} robots, {args.steps} steps ({args.steps / scenario.testbed.control_hz:g} simulated s)")
    loop = max(loop_rate(args.scenario, args.steps, plan) for _ in range(args.repeats))
    print(f"{'':28} {'steps/s':>8} {'x real time':>11} {'vs loop':>8}")
    rows = [("centralized loop (built in)", loop),
            ("env, 1 learner (wet0)", max(env_rate(args.scenario, ("wet0",), args.steps, plan) for _ in range(args.repeats))),
            (f"env, all {len(everyone)} learning", max(env_rate(args.scenario, everyone, args.steps, plan)
                                                       for _ in range(args.repeats)))]
    for name, rate in rows:
        print(f"{name:28} {rate:8.1f} {rate / scenario.testbed.control_hz:11.1f} {rate / loop:8.2f}", flush=True)


if __name__ == "__main__":
    main()
