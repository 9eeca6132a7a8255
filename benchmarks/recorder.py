"""The recorder's cost: paper20 in centralized mode without a log, with the log written in
process (testbed.log.recorder.Recorder) and by a process of its own (the testbed's choice,
testbed.log.recorder_process.PipedRecorder). Prints the real-time factor of each and the cost.

Run from the repository root: .venv/bin/python -m benchmarks.recorder [--repeats 2] [--seed 1]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import tempfile
import time
from pathlib import Path

from planner.schemes import plan_scheme
from testbed.config.scenario import load
from testbed.log.recorder import Recorder
from testbed.log.recorder_process import PipedRecorder
from testbed.runners.centralized import run_centralized
from testbed.sim import physics_round

ROOT = Path(__file__).resolve().parents[1]
WRITERS = {"no log": None, "in process": Recorder, "own process": PipedRecorder}


def main() -> None:
    """Print one row per run, then the mean factor of each way of logging."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    scenario = load(ROOT / "scenarios" / "paper20.toml")
    plan = plan_scheme("joint", scenario.problem())
    print(f"machine: {platform.machine()}, python {platform.python_version()}")
    factors: dict[str, list[float]] = {name: [] for name in WRITERS}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeats):
            for name, writer in WRITERS.items():
                if writer is not None:
                    # PhysicsRound writes with the class its module names: swapped for the experiment.
                    physics_round.PipedRecorder = writer
                log = None if writer is None else str(Path(tmp) / "run.mcap")
                t0 = time.perf_counter()
                record = run_centralized(scenario, plan, seed=args.seed, log_path=log)
                wall = time.perf_counter() - t0
                factors[name].append(record.sim_s / wall)
                size = "" if log is None else f", log {Path(log).stat().st_size / record.sim_s / 1e3:.1f} kB/sim-s"
                print(f"{name:>12}: {record.sim_s:.1f} sim-s in {wall:.2f} s, {record.sim_s / wall:.2f}x{size}",
                      flush=True)
    physics_round.PipedRecorder = PipedRecorder
    bare = statistics.mean(factors["no log"])
    for name in ("in process", "own process"):
        f = statistics.mean(factors[name])
        print(f"{name}: {f:.2f}x against {bare:.2f}x without a log: the recorder costs {1 - f / bare:.1%}")


if __name__ == "__main__":
    main()
