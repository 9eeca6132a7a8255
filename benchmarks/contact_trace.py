"""The seconds before a contact, from a round's log: the WET robot's true pose, how far its estimate
was off and its command, beside the other robot's pose, distance and command.

Run from the repository root:
    .venv/bin/python -m benchmarks.contact_trace ROUND.mcap T OTHER [--before 4] [--step 0.2]
T is the contact's simulated time (benchmarks.safety prints it), OTHER a robot id (nc0, ...).
"""

from __future__ import annotations

import argparse
import bisect
import math

import numpy as np

from testbed.log.reader import read_log


def latest(messages: list[tuple[float, dict]], stamps: list[float], t: float) -> dict | None:
    """The last message at or before t."""
    i = bisect.bisect_right(stamps, t) - 1
    return messages[i][1] if i >= 0 else None


def main() -> None:
    """Print one line per instant from T - before to T + 0.6 s."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("log")
    parser.add_argument("t", type=float, help="the contact's simulated time, s")
    parser.add_argument("other", help="the other robot's id")
    parser.add_argument("--before", type=float, default=4.0, help="seconds before T (default 4)")
    parser.add_argument("--step", type=float, default=0.2, help="seconds between lines (default 0.2)")
    args = parser.parse_args()
    log = read_log(args.log)
    wet, other = log.poses("wet0"), log.poses(args.other)
    topics = {name: log.topic(name) for name in ("/robots/wet0/estimate", "/robots/wet0/cmd_vel",
                                                 f"/robots/{args.other}/cmd_vel")}
    stamps = {name: [t for t, _ in msgs] for name, msgs in topics.items()}
    for t in np.arange(args.t - args.before, args.t + 0.6, args.step):
        w = wet[min(int(np.searchsorted(wet[:, 0], t)), len(wet) - 1)]
        o = other[min(int(np.searchsorted(other[:, 0], t)), len(other) - 1)]
        line = f"t {t:6.1f} wet0 ({w[1]:.2f}, {w[2]:.2f}, {math.degrees(w[3]):5.0f} deg)"
        if (e := latest(topics["/robots/wet0/estimate"], stamps["/robots/wet0/estimate"], t)) is not None:
            line += f" estimate {math.dist(w[1:3], (e['x_m'], e['y_m'])):.3f} m off"
        if (c := latest(topics["/robots/wet0/cmd_vel"], stamps["/robots/wet0/cmd_vel"], t)) is not None:
            line += f" cmd ({c['v_mps']:5.2f}, {c['omega_rps']:5.2f})"
        line += f" | {args.other} ({o[1]:.2f}, {o[2]:.2f}, {math.degrees(o[3]):5.0f} deg) at {math.dist(w[1:3], o[1:3]):.3f} m"
        name = f"/robots/{args.other}/cmd_vel"
        if (c := latest(topics[name], stamps[name], t)) is not None:
            line += f" cmd ({c['v_mps']:5.2f}, {c['omega_rps']:5.2f})"
        print(line)


if __name__ == "__main__":
    main()
