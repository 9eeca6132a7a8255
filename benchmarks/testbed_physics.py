"""Testbed physics benchmark: paper20's bodies (6 robots, 20 harvesters, walls) by physics rate and solver
settings: steps per second, real-time factor, and motion deviation from PyBullet's defaults at 240 Hz.

(a) bare: the World's bodies stepped by a plain stepSimulation loop, wheels at constant speeds (the limit);
(b) world: World.step() with wheel ramps, energy integration and contact/clearance checks.
Speed runs drive every robot on a circle; each is repeated and the best kept, since the machine is shared.
Motion: every robot runs the same scripted commands (1 m straight, stop, 90 degree turn, stop, arc, stop)
from its own start; the deviation is the largest final-pose difference against the reference setting.
Push: wet0 drives into a harvester and keeps pushing for 2 s; its least clearance (negative: penetration).

Run from the repository root: .venv/bin/python -m benchmarks.testbed_physics [--sim-s 10] [--rates 240 100]
"""

from __future__ import annotations

import argparse
import math
import platform
import time
from pathlib import Path
from typing import NamedTuple

import pybullet

from agents.drive import wheel_speeds, wrap_angle
from agents.interface import Command
from testbed.config.scenario import Scenario, load
from testbed.sim.world import DEFAULT_SOLVER_ITERATIONS, DEFAULT_SOLVER_RESIDUAL, WHEEL_TORQUE_NM, World

ROOT = Path(__file__).resolve().parents[1]

# Clear of paper20's harvesters and walls for the script and the circles; wet0 near the scenario's start.
STARTS = {"wet0": (0.8, 0.5, 0.0), "nc0": (4.0, 1.0, 0.0), "nc1": (4.0, 3.5, 0.0),
          "nc2": (1.0, 4.0, 0.0), "nc3": (4.5, 7.0, 0.0), "nc4": (8.5, 4.5, 0.0)}
# (seconds, command): drive 1 m, stop, turn 90 degrees in place, stop, an arc of radius 0.5 m, stop. Every
# duration is a whole number of 10 Hz control ticks, so every rate switches commands at the same instants.
SCRIPT = [(5.0, Command(0.2, 0.0)), (1.0, Command()), (1.5, Command(0.0, math.pi / 3)), (1.0, Command()),
          (4.0, Command(0.2, 0.4)), (1.0, Command())]
# A circle of about 0.34 m radius: a long run never reaches a wall or a harvester.
CIRCLE = Command(0.1575, 0.4565)


class Setting(NamedTuple):
    """Physics rate and solver settings."""

    hz: int
    iterations: int
    residual: float
    cone: bool = False

    def label(self) -> str:
        """One table cell per field."""
        return f"{self.hz:>4} {self.iterations:>5} {self.residual:>8.0e} {'cone' if self.cone else 'pyr':>5}"


# PyBullet's own defaults at 240 Hz.
REFERENCE = Setting(240, 50, 1e-7, cone=True)


def make_world(scenario: Scenario, robots: dict, setting: Setting) -> World:
    """A World with the setting's solver parameters."""
    world = World(scenario, robots, physics_hz=setting.hz, solver_iterations=setting.iterations,
                  solver_residual=setting.residual)
    pybullet.setPhysicsEngineParameter(enableConeFriction=int(setting.cone), physicsClientId=world.client_id)
    return world


def scripted_poses(scenario: Scenario, setting: Setting) -> dict[str, tuple[float, float, float]]:
    """Final true poses after the script."""
    with make_world(scenario, STARTS, setting) as world:
        for seconds, command in SCRIPT:
            for robot_id in STARTS:
                world.set_command(robot_id, command)
            for _ in range(round(seconds * setting.hz)):
                world.step()
        return {robot_id: world.pose(robot_id) for robot_id in STARTS}


def deviation(poses: dict, reference: dict) -> tuple[float, float]:
    """Largest position (m) and yaw (deg) difference over the robots."""
    dp = max(math.hypot(poses[r][0] - reference[r][0], poses[r][1] - reference[r][1]) for r in poses)
    dyaw = max(abs(math.degrees(wrap_angle(poses[r][2] - reference[r][2]))) for r in poses)
    return dp, dyaw


def bare_rate(scenario: Scenario, setting: Setting, sim_s: float) -> float:
    """Steps per second of plain stepSimulation on the World's bodies, wheels at constant speeds."""
    with make_world(scenario, STARTS, setting) as world:
        cid = world.client_id
        left, right = wheel_speeds(CIRCLE, world.limits)
        for robot_id in STARTS:
            pybullet.setJointMotorControlArray(world.bodies[robot_id], world.wheels[robot_id],
                                               pybullet.VELOCITY_CONTROL, targetVelocities=[left, right],
                                               forces=[WHEEL_TORQUE_NM] * 2, physicsClientId=cid)
        n = round(sim_s * setting.hz)
        t0 = time.perf_counter()
        for _ in range(n):
            pybullet.stepSimulation(physicsClientId=cid)
        return n / (time.perf_counter() - t0)


def world_rate(scenario: Scenario, setting: Setting, sim_s: float) -> float:
    """Steps per second of World.step() with energy and contacts."""
    with make_world(scenario, STARTS, setting) as world:
        for robot_id in STARTS:
            world.set_command(robot_id, CIRCLE)
        n = round(sim_s * setting.hz)
        t0 = time.perf_counter()
        for _ in range(n):
            world.step()
        return n / (time.perf_counter() - t0)


def push_clearance(scenario: Scenario, setting: Setting) -> float:
    """Least clearance while wet0 drives into a harvester at full speed and keeps pushing for 2 s."""
    x, y = scenario.harvesters.positions[0]
    with make_world(scenario, {"wet0": (x - 0.6, y, 0.0)}, setting) as world:
        world.set_command("wet0", Command(0.2, 0.0))
        for _ in range(round(4.0 * setting.hz)):
            world.step()
        return world.min_clearance_m


def main() -> None:
    """Print one row per setting, the reference first."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper20.toml"))
    parser.add_argument("--sim-s", type=float, default=10.0, help="simulated seconds per speed run")
    parser.add_argument("--repeats", type=int, default=3, help="speed runs per setting; the best is shown")
    parser.add_argument("--rates", type=int, nargs="+", default=[240, 120, 100, 60])
    parser.add_argument("--iterations", type=int, nargs="+", default=[DEFAULT_SOLVER_ITERATIONS, 10])
    parser.add_argument("--residuals", type=float, nargs="+", default=[1e-7, DEFAULT_SOLVER_RESIDUAL])
    args = parser.parse_args()
    scenario = load(args.scenario)
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, python {platform.python_version()}, "
          f"pybullet API {pybullet.getAPIVersion()}")
    print(f"{scenario.name}: {len(STARTS)} robots, {len(scenario.harvesters.positions)} harvesters, walls; "
          f"{args.sim_s:g} s simulated per speed run, best of {args.repeats}")
    reference = scripted_poses(scenario, REFERENCE)
    settings = [REFERENCE] + [Setting(hz, it, res) for hz in args.rates for it in args.iterations
                              for res in args.residuals]
    print(f"{'hz':>4} {'iters':>5} {'residual':>8} {'frict':>5} {'bare steps/s':>12} {'bare RTF':>8} "
          f"{'world steps/s':>13} {'world RTF':>9} {'dev cm':>7} {'dev deg':>7} {'push mm':>7}")
    for setting in settings:
        bare = max(bare_rate(scenario, setting, args.sim_s) for _ in range(args.repeats))
        stepped = max(world_rate(scenario, setting, args.sim_s) for _ in range(args.repeats))
        dp, dyaw = deviation(scripted_poses(scenario, setting), reference)
        push = push_clearance(scenario, setting)
        print(f"{setting.label()} {bare:>12.0f} {bare / setting.hz:>8.1f} {stepped:>13.0f} "
              f"{stepped / setting.hz:>9.1f} {dp * 100:>7.2f} {dyaw:>7.2f} {push * 1000:>7.2f}", flush=True)
    print("frict: cone or pyramid (Bullet's two-direction) friction; RTF: real-time factor (simulated seconds "
          "per wall second); dev: largest final-pose difference over the 6 robots after the scripted motion, "
          "against the first row (PyBullet's defaults); push: wet0's least clearance driving into a harvester "
          "and pushing on (negative: penetration)")


if __name__ == "__main__":
    main()
