"""Read a round's MCAP log into numpy arrays: the WET robot's true path and each harvester's energy.

    .venv/bin/python examples/read_log.py out/paper20-centralized-seed1.mcap
    .venv/bin/python examples/read_log.py          # runs a short centralized round first
"""

import sys
import tempfile
from pathlib import Path

import numpy as np

import testbed

SMALL = Path(__file__).resolve().parents[1] / "tests" / "fixtures" / "v0.1-scenario.toml"


def arrays(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(poses (T, 4) of [t, x, y, yaw] of wet0, energy times (E,), energy (E, harvesters)) from a log."""
    log = testbed.read_log(path)
    energy = log.topic("/harvesters/energy")
    times = np.array([t for t, _ in energy])
    joules = np.array([msg["energy_j"] for _, msg in energy]).reshape(len(energy), -1)
    return log.poses("wet0"), times, joules


def main() -> None:
    if len(sys.argv) > 1:
        path = Path(sys.argv[1])
    else:
        path = Path(tempfile.mkdtemp()) / "round.mcap"
        scenario = testbed.load_scenario(SMALL)
        testbed.run_round(scenario, testbed.make_plan(scenario), mode="centralized", log=path)
    poses, times, joules = arrays(path)
    travelled = float(np.sum(np.linalg.norm(np.diff(poses[:, 1:3], axis=0), axis=1)))
    print(f"{path}: {len(poses)} poses of wet0 over {poses[-1, 0]:.1f} s, {travelled:.2f} m driven")
    print(f"energy at {len(times)} instants; at the end (mJ): " + ", ".join(f"{1e3 * e:.1f}" for e in joules[-1]))
    report = testbed.report_from_log(path)["rounds"][0]
    print(f"report: mission {report['mission_s']:.1f} s, satisfied {sum(report['satisfied'])}/{len(report['satisfied'])}")


if __name__ == "__main__":
    main()
