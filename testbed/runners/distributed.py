"""Distributed mode's two kinds of process: the physics server and a robot's agent process.

They share nothing but Zenoh messages (testbed/transport/bus.py), as the paper's robots shared only ROS topics:
- the physics server owns the one PyBullet client (through PhysicsRound, as centralized mode does),
  paces simulated time at `speed` times wall time (and never more than MAX_ROBOT_LAG_S ahead of the
  slowest robot), publishes `/clock` with the speed it achieves, each robot's UWB fix (with a
  noisy compass heading) stamped on that robot's own clock, and applies the latest velocity command
  it has from each robot. Truth goes only to the log.
- an agent process runs the same agent object as centralized mode (testbed/config/roster.py), stepped by a
  timer on its own drifting, jittery clock; it sees its position only through a Kalman filter over its
  UWB fixes, its heading from the compass carried forward by its own yaw-rate commands, and other
  robots only through the estimates they publish, heard from those within its reach
  (testbed/runners/regions.py).

Every message between processes is delayed by the scenario's one-way latency (in simulated time, on
top of the transport's own) and dropped with its drop probability, except round events and control,
which a testbed would send reliably. The messages and the envelope that carries that bookkeeping
are testbed/log/messages.py's.

The server's loop is `PhysicsServer` (testbed/runners/physics_server.py, the only module that
imports PyBullet), a robot's is `RobotProcess` (testbed/runners/robot_process.py); this module
holds what both share, and opens the real bus for each.
"""

from __future__ import annotations

import heapq
import sys
import threading
import time
from collections.abc import Mapping
from typing import TYPE_CHECKING, Generic, TypeVar

import numpy as np

from testbed.config.scenario import Scenario, loads, scenario_text
from testbed.log.report import record_to_json
from testbed.sim.clocks import LocalClock, clock_seed
from testbed.transport.bus import Bus
from testbed.transport.processes import die_with_parent, exit_with_parent, leaving_quietly

if TYPE_CHECKING:  # imported for its type only: at run time only the physics server imports it (PyBullet)
    from testbed.sim.physics_round import PhysicsRound

PHYSICS = "physics"
# Closed-loop charging: the orchestrator answers the WET robot's query ctl/replan with a new plan, and
# publishes it here for the physics server to log and watch.
REPLAN = "replan"
REPLANNED = "/ctl/replanned"
REPLAN_TIMEOUT_S = 120.0  # wall seconds a robot waits for its new plan
CLOCK_HZ = 20  # /clock messages per simulated second (robots extrapolate between them)
# The server waits while a robot's latest command was sent more than this long ago (simulated
# seconds; a robot commands every control tick): a machine that cannot keep up slows the world
# instead of starving robots into ticking late, which no real robot does.
MAX_ROBOT_LAG_S = 0.5
# /clock carries the speed the server achieves, smoothed over about this many messages, so robots
# extrapolate simulated time at the rate it really goes.
SPEED_SMOOTHING = 10
# Robots share their estimates at this fraction of their control rate: at 10 times real time the
# router forwards each to every robot within reach (testbed/runners/regions.py) 50 times a wall second.
ESTIMATE_EVERY_TICKS = 2
CONFIG_TIMEOUT_S = 30.0
# The physics server sends the round's record once per try: a link lost and reconnected meanwhile (a
# starved process's lease) loses the query, not the record.
RESULT_TRIES = 3
RESULT_TRY_S = 5.0
# A robot extrapolates simulated time from the last /clock it heard for at most this long (wall),
CLOCK_STALE_S = 0.5
# and at most this far (simulated seconds, five /clock periods): further, a robot of a world slower
# than it was asked to be ticks ahead of the world it acts in, and forty of them flood two cores
# with ticks the world never sees.
CLOCK_AHEAD_S = 5.0 / CLOCK_HZ
UNCERTAINTY_SIGMAS = 1.0
REACH_MARGIN_M = 0.5
# An estimate this old (local seconds since it arrived) is dropped: its robot went out of reach.
NEIGHBOUR_STALE_S = 1.0
# A proximity reading this old (local seconds since it was taken) no longer describes the surroundings.
PROXIMITY_STALE_S = 0.3
# A robot sleeps to its next tick, but wakes at least this often (wall) to follow simulated time.
MAX_SLEEP_S = 0.05
MIN_SLEEP_S = 0.001


def rng_for(seed: int, name: str) -> np.random.Generator:
    """The random stream of one named source in one process, the same wherever it is drawn."""
    return np.random.default_rng(clock_seed(seed, name))


def robot_clock(scenario: Scenario, seed: int, robot_id: str) -> LocalClock:
    """A robot's local clock: drawn from the seed, so the physics server can stamp its fixes."""
    return LocalClock.draw(scenario.clocks, rng_for(seed, f"clock/{robot_id}"))


def process_config(scenario: Scenario, plan: Mapping, *, seed: int, round_no: int, speed: float,
                   log_path: str | None, run_meta: Mapping, live: str | None = None) -> dict:
    """What the orchestrator hands every process of a round (over `ctl/config/<name>`)."""
    # The scenario as it is: one changed in Python runs as changed in every process.
    return {"scenario": scenario_text(scenario), "scenario_file": scenario.path or f"{scenario.name}.toml",
            "plan": dict(plan), "seed": seed, "round": round_no, "speed": speed, "log": log_path,
            "run_meta": dict(run_meta), "live": live}


def fetch_config(bus: Bus, name: str, timeout_s: float = CONFIG_TIMEOUT_S) -> dict:
    """Ask the orchestrator for this process's configuration, retrying until it answers."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        config = bus.get(f"config/{name}", timeout_s=1.0)
        if config is not None:
            return config
        time.sleep(0.1)
    raise TimeoutError(f"no configuration for {name} from the orchestrator within {timeout_s:g} s")


def send_result(bus: Bus, record: dict) -> bool:
    """Give the orchestrator the round's record, trying again if nobody answers; whether it answered."""
    return any(bus.get("result", timeout_s=RESULT_TRY_S, request=record) is not None for _ in range(RESULT_TRIES))


T = TypeVar("T")


class Inbox(Generic[T]):
    """Messages held back until their emulated arrival (simulated seconds); thread-safe."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, T]] = []
        self._count = 0
        self._lock = threading.Lock()

    def put(self, arrive_s: float, item: T) -> None:
        """Queue an item that arrives at simulated time `arrive_s`."""
        with self._lock:
            heapq.heappush(self._heap, (arrive_s, self._count, item))
            self._count += 1

    def due(self, now_s: float) -> list[tuple[float, T]]:
        """Every item arrived by `now_s`, oldest first, with its arrival time."""
        out: list[tuple[float, T]] = []
        with self._lock:
            while self._heap and self._heap[0][0] <= now_s:
                arrive, _, item = heapq.heappop(self._heap)
                out.append((arrive, item))
        return out


# --- the processes ------------------------------------------------------------------------------


def physics_main(connect: str, run: str) -> int:
    """The physics server of one distributed round; returns the exit status."""
    die_with_parent()
    with Bus.client(run, connect) as bus, leaving_quietly():
        holder: dict[str, PhysicsRound] = {}
        exit_with_parent(bus, on_exit=lambda: holder["physics"].close() if "physics" in holder else None)
        # Only this process needs PyBullet.
        from testbed.runners.physics_server import PhysicsServer, open_round

        config = fetch_config(bus, PHYSICS)
        scenario = loads(config["scenario"], config["scenario_file"])
        physics = open_round(scenario, config)
        holder["physics"] = physics
        try:
            record = PhysicsServer(bus, scenario, physics, config).run()
        finally:
            physics.close()
        return 0 if send_result(bus, record_to_json(record)) else 1
    return 1  # not reached: leaving_quietly ends the process when the orchestrator is gone


def agent_main(role: str, robot_id: str, connect: str, run: str) -> int:
    """One robot's process; returns the exit status."""
    die_with_parent()
    with Bus.client(run, connect) as bus, leaving_quietly():
        exit_with_parent(bus)
        from testbed.runners.robot_process import RobotProcess  # it imports this module

        config = fetch_config(bus, robot_id)
        scenario = loads(config["scenario"], config["scenario_file"])
        from testbed.config.roster import is_wet

        expected = "wet" if is_wet(robot_id) else "noncooperative"
        if role != expected:
            print(f"wetbed agent: {robot_id} is a {expected} robot, not {role}", file=sys.stderr)
            return 2
        RobotProcess(bus, scenario, config, robot_id).run()
    return 0
