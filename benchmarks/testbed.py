"""Testbed benchmark: paper20 in centralized mode over several seeds, and its speed against bare physics.

For each behaviour of the noncooperative robots (reciprocal, oblivious) and each seed: plan (joint), run
one round, and print mission against plan, harvesters satisfied, collisions and real-time factor. Then
the real-time factor of one round against a bare PyBullet loop stepping the same bodies at the same
physics settings for the same simulated time (the limit), and the recorder's share (the round again
without a log).

Run from the repository root: .venv/bin/python -m benchmarks.testbed [--seeds 5] [--behaviours reciprocal oblivious]
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import statistics
import tempfile
import time
from pathlib import Path

import pybullet

from agents.drive import wheel_speeds
from benchmarks.testbed_physics import CIRCLE
from planner.schemes import plan_scheme
from testbed.config.roster import robot_starts
from testbed.config.scenario import Scenario, load
from testbed.log.report import round_report
from testbed.runners.centralized import run_centralized
from testbed.sim.world import WHEEL_TORQUE_NM, World

ROOT = Path(__file__).resolve().parents[1]


def bare_steps_per_s(scenario: Scenario, seed: int, sim_s: float) -> float:
    """Plain stepSimulation on the round's bodies, every robot driving a small circle (no contacts)."""
    with World(scenario, robot_starts(scenario, seed)) as world:
        wheels = list(wheel_speeds(CIRCLE, world.limits))
        for robot_id in world.robot_ids:
            pybullet.setJointMotorControlArray(world.bodies[robot_id], world.wheels[robot_id],
                                               pybullet.VELOCITY_CONTROL, targetVelocities=wheels,
                                               forces=[WHEEL_TORQUE_NM] * 2, physicsClientId=world.client_id)
        n = round(sim_s * world.physics_hz)
        t0 = time.perf_counter()
        for _ in range(n):
            pybullet.stepSimulation(physicsClientId=world.client_id)
        return n / (time.perf_counter() - t0) / world.physics_hz


def main() -> None:
    """Print one row per (behaviour, seed), a summary per behaviour, then the speed comparison."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper20.toml"))
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--behaviours", nargs="*", default=["reciprocal", "oblivious"],
                        help="none: only the speed comparison")
    args = parser.parse_args()
    base = load(args.scenario)
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, python {platform.python_version()}")
    print(f"{'behaviour':>10} {'seed':>4} {'plan s':>7} {'mission s':>9} {'motion x':>8} {'satisfied':>9} "
          f"{'least mJ':>8} {'wet coll':>8} {'all coll':>8} {'clear m':>7} {'rtf':>5}")
    tmp = Path(tempfile.mkdtemp(prefix="wetbed-bench-"))
    first = None
    for behaviour in args.behaviours:
        scenario = dataclasses.replace(
            base, noncooperative=dataclasses.replace(base.noncooperative, behaviour=behaviour))
        rows = []
        for seed in range(1, args.seeds + 1):
            plan = plan_scheme("joint", scenario.problem(), seed=seed)
            log = tmp / f"{behaviour}-{seed}.mcap"
            entry = round_report(run_centralized(scenario, plan, seed=seed, log_path=str(log)))
            first = first or (scenario, plan, seed, entry)
            motion = entry["motion_s"] / plan.motion_s
            rows.append((entry, motion))
            print(f"{behaviour:>10} {seed:>4} {plan.total_s:7.1f} {entry['mission_s']:9.1f} "
                  f"{motion:8.2f} {sum(entry['satisfied']):>4}/{len(entry['satisfied']):<4} "
                  f"{min(entry['energy_j']) * 1e3:8.1f} {entry['collisions']['wet_robot']:8d} "
                  f"{entry['collisions']['total']:8d} {entry['min_clearance_m']:7.3f} "
                  f"{entry['realtime_factor']:5.1f}", flush=True)
        ratios = [m for _, m in rows]
        print(f"{behaviour:>10} mean motion x {statistics.mean(ratios):.2f} (sd {statistics.pstdev(ratios):.2f}), "
              f"all satisfied in {sum(all(e['satisfied']) for e, _ in rows)}/{len(rows)}, "
              f"WET-robot collisions {sum(e['collisions']['wet_robot'] for e, _ in rows)}, "
              f"all collisions {sum(e['collisions']['total'] for e, _ in rows)}")
    if first is None:
        plan = plan_scheme("joint", base.problem())
        log = tmp / "speed.mcap"
        first = (base, plan, base.seed, round_report(run_centralized(base, plan, seed=base.seed,
                                                                      log_path=str(log))))
    scenario, plan, seed, entry = first
    quiet = round_report(run_centralized(scenario, plan, seed=seed, log_path=None))
    bare = bare_steps_per_s(scenario, seed, entry["sim_s"])
    print(f"\nspeed on {scenario.name}, seed {seed}: testbed with log x{entry['realtime_factor']:.1f}, "
          f"without log x{quiet['realtime_factor']:.1f}, bare PyBullet loop x{bare:.1f} real time; "
          f"testbed keeps {entry['realtime_factor'] / bare:.0%} of the bare loop's speed; "
          f"the recorder costs {1 - entry['realtime_factor'] / quiet['realtime_factor']:.0%}")


if __name__ == "__main__":
    main()
