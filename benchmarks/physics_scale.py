"""Physics against the number of robots: wall ms per physics step of PyBullet alone and of World.step,
and the real-time factor that leaves one core, on the floors benchmarks.distributed grows.

Every robot (the WET robot and N noncooperative ones on a grid, paper20's harvesters spread across the
floor) drives a circle; after a warm-up, `--steps` steps are timed, the best of `--repeats` kept (the
machine may be shared). Each rate in `--rates` is a `[testbed] physics_hz`; "x" is the real-time factor
one core gives that stepping alone (1000 ms / (rate x ms per step)).

Run from the repository root: .venv/bin/python -m benchmarks.physics_scale [--robots 20 60 100 150] [--rates 240 120]
"""

from __future__ import annotations

import argparse
import math
import platform
import time

import pybullet as pb

from agents.interface import Command
from testbed.config.scenario import scenario_from_dict
from testbed.sim.world import World


def world_for(count: int, physics_hz: int) -> World:
    """The WET robot and `count` noncooperative robots on a grid, on the floor grown as in benchmarks.distributed."""
    side = max(10.0, 10.0 * (count / 5) ** 0.5)
    data = {"name": "physics-scale", "area": {"size_m": [side, side]}, "wet_robot": {"start": [0.5, 0.5]},
            "harvesters": {"positions": [[side * (0.1 + 0.04 * k), side * 0.5] for k in range(20)]},
            "testbed": {"physics_hz": physics_hz}}
    grid = math.ceil(math.sqrt(count))
    robots = {"wet0": (0.5, 0.5, 0.0)} | {
        f"nc{i}": (side * (0.1 + 0.8 * (i % grid) / grid), side * (0.1 + 0.8 * (i // grid) / grid) + 0.3, 0.7 * i)
        for i in range(count)}
    world = World(scenario_from_dict(data), robots)
    for robot in robots:
        world.set_command(robot, Command(0.3, 0.2))
    for _ in range(physics_hz // 2):
        world.step()
    return world


def timed(step: object, steps: int) -> float:
    """Wall ms per call of `step`."""
    t0 = time.perf_counter()
    for _ in range(steps):
        step()  # type: ignore[operator]
    return (time.perf_counter() - t0) / steps * 1e3


def measure(count: int, physics_hz: int, steps: int, repeats: int) -> tuple[float, float]:
    """Best ms per step of bare stepSimulation and of World.step."""
    bare, world_ms = math.inf, math.inf
    for _ in range(repeats):
        with world_for(count, physics_hz) as world:
            bare = min(bare, timed(lambda: pb.stepSimulation(physicsClientId=world.client_id), steps))
            world_ms = min(world_ms, timed(world.step, steps))
    return bare, world_ms


def main() -> None:
    """Print one row per robot count and rate."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robots", type=int, nargs="+", default=[20, 60, 100, 150])
    parser.add_argument("--rates", type=int, nargs="+", default=[240, 120])
    parser.add_argument("--steps", type=int, default=1200)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, python {platform.python_version()}")
    print(f"{'robots':>6} {'hz':>4} {'bare ms':>8} {'world ms':>9} {'bare x':>7} {'world x':>8}")
    for count in args.robots:
        for rate in args.rates:
            bare, world_ms = measure(count, rate, args.steps, args.repeats)
            print(f"{count:>6} {rate:>4} {bare:8.2f} {world_ms:9.2f} {1000 / (rate * bare):7.2f} "
                  f"{1000 / (rate * world_ms):8.2f}", flush=True)


if __name__ == "__main__":
    main()
