"""Train the WET robot's policy by random search (a linear policy, numpy only) on a small floor, and draw
the learning curve.

The policy maps the observation vector (docs/learning.md) to a body twist: action = clip(W @ obs). Each
iteration tries `--directions` random changes of W both ways, one episode each, and moves W toward the
better ones (basic random search, Mania et al. 2018). The episode is a round of centralized mode, cut
at `--max-round-s` simulated seconds; its return is minus the time plus 100 times the share of the
harvesters' requirement delivered. Same seed, same curve.

    .venv/bin/python examples/train_random_search.py                  # about 3 minutes on two cores
    .venv/bin/python examples/train_random_search.py --iterations 5 --out out/rs
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from testbed.config.scenario import scenario_from_dict  # noqa: E402
from testbed.env import parallel_env  # noqa: E402

FLOOR = {  # 5 m x 5 m, four harvesters in two pairs, the WET robot far from them, one robot wandering
    "name": "random-search", "seed": 1, "area": {"size_m": [5.0, 5.0]}, "wet_robot": {"start": [0.5, 4.5]},
    "harvesters": {"positions": [[1.5, 2.0], [1.8, 2.3], [3.8, 3.9], [4.0, 3.5]]},
    "noncooperative": {"count": 1},
}


def episode(env, weights: np.ndarray, seed: int) -> float:
    """The return of one episode with the linear policy `weights`."""
    observations, _ = env.reset(seed=seed)
    space = env.action_space("wet0")
    total = 0.0
    while env.agents:
        action = np.clip(weights @ observations["wet0"], space.low, space.high)
        observations, rewards, *_ = env.step({"wet0": action})
        total += rewards["wet0"]
    return total


def train(iterations: int, directions: int, max_round_s: float, seed: int) -> list[float]:
    """Each iteration's return of the current policy, the untrained (zero) policy's first."""
    data = dict(FLOOR, testbed={"max_round_s": max_round_s})
    env = parallel_env(scenario_from_dict(data), learners=("wet0",), seed=seed)
    rng = np.random.default_rng(seed)
    size = env.observation_space("wet0").shape[0]
    weights = np.zeros((2, size))
    step, noise = 0.02, 0.1
    curve = [episode(env, weights, seed)]
    for k in range(iterations):
        deltas = rng.normal(size=(directions, 2, size))
        ups = np.array([episode(env, weights + noise * d, seed) for d in deltas])
        downs = np.array([episode(env, weights - noise * d, seed) for d in deltas])
        spread = np.concatenate([ups, downs]).std() or 1.0
        weights = weights + step / (directions * spread) * np.tensordot(ups - downs, deltas, axes=1)
        curve.append(episode(env, weights, seed))
        print(f"iteration {k + 1}/{iterations}: return {curve[-1]:.2f} (best tried {max(ups.max(), downs.max()):.2f})",
              flush=True)
    env.close()
    return curve


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=12)
    parser.add_argument("--directions", type=int, default=4)
    parser.add_argument("--max-round-s", type=float, default=30.0, help="each episode's simulated seconds")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("out/random-search"))
    args = parser.parse_args()
    curve = train(args.iterations, args.directions, args.max_round_s, args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "curve.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["iteration", "return"])
        writer.writerows(enumerate(curve))
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(range(len(curve)), curve, marker="o")
    ax.set_xlabel("iteration")
    ax.set_ylabel("episode return")
    ax.set_title("random search on the WET robot's twist")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out / "curve.png", dpi=120)
    print(f"return {curve[0]:.2f} -> {curve[-1]:.2f}; wrote {args.out / 'curve.png'} and {args.out / 'curve.csv'}")


if __name__ == "__main__":
    main()
