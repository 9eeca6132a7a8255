"""The orchestrator of a distributed round: the Zenoh router, the processes, their supervision."""

from __future__ import annotations

import contextlib
import logging
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from planner.errors import BadInputError, FaultError
from planner.fleet_plan import FleetPlan, fleet_to_json
from planner.plan import Plan, plan_to_json
from testbed.config.roster import is_wet, robot_ids
from testbed.config.scenario import Scenario
from testbed.log.messages import clock_tick
from testbed.log.report import RoundRecord, record_from_json
from testbed.runners.distributed import PHYSICS, REPLAN, REPLANNED, process_config
from testbed.runners.replanner import Replanner
from testbed.transport.bus import ORCHESTRATOR, RECONNECT_GRACE_S, AliveSet, Bus
from testbed.transport.processes import Child, Supervisor
from testbed.transport.wire import parsed

# For processes this orchestrator spawns: each imports numpy, scipy and Zenoh (about a CPU second),
# all at once on however few cores there are.
START_TIMEOUT_S = 30.0
START_TIMEOUT_PER_PROCESS_S = 2.0
EXTERNAL_TIMEOUT_S = 120.0  # for robots started by hand
# The zygote forks robots from itself: no thread may exist in it, so no BLAS thread team either (a robot
# process's matrices are 4 x 4: one thread is what it wants anyway).
ONE_THREAD = dict.fromkeys(("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"), "1")
RESULT_TIMEOUT_S = 10.0
STOP_GRACE_S = 2.0
# ctl/start goes again this often until the first /clock: a start published while the physics server's
# link was down (a starved process's lease, reconnecting) never reached it.
START_REPEAT_S = 1.0
# The world's clock standing still this long (wall) with every process alive is a fault: a process hangs
# in its own code (its Zenoh runtime keeping its token), or the messages the world waits for are lost.
STALL_S = 60.0

_log = logging.getLogger(__name__)


class RoundSetupError(FaultError):
    """A round that could not start: a process did not come up in time."""


def run_name(scenario: Scenario, seed: int, round_no: int) -> str:
    """A run name fit for Zenoh keys, unique on this host (two sweep jobs' rounds never share keys)."""
    base = re.sub(r"[^A-Za-z0-9_-]+", "-", scenario.name).strip("-") or "run"
    return f"{base}-s{seed}-r{round_no}-{os.getpid()}-{time.time_ns() % 10**9}"


def agent_command(robot_id: str, connect: str, run: str) -> list[str]:
    """The command line of a robot's process (also what a user types for an external robot)."""
    role = "wet" if is_wet(robot_id) else "noncooperative"
    return [sys.executable, "-m", "testbed", "agent", "--role", role, "--id", robot_id,
            "--connect", connect, "--run", run]


def run_distributed(scenario: Scenario, plan: Plan | FleetPlan, *, seed: int, round_no: int = 1,
                    log_path: str | None = None, run_meta: Mapping | None = None, speed: float = 10.0,
                    external: Sequence[str] = (), listen: str | None = None,
                    progress: Callable[[float], None] | None = None,
                    announce: Callable[[str], None] | None = None,
                    external_timeout_s: float = EXTERNAL_TIMEOUT_S, live: str | None = None) -> RoundRecord:
    """Execute one round with every robot its own process on Zenoh, and measure it; `live`: the physics
    server serves it over Foxglove's WebSocket protocol at HOST:PORT."""
    ids = robot_ids(scenario)
    unknown = sorted(set(external) - set(ids))
    if unknown:
        raise BadInputError(f"--external names robots this scenario does not have: {', '.join(unknown)} "
                         f"(robots: {', '.join(ids)})")
    run = run_name(scenario, seed, round_no)
    config = process_config(scenario, _plan_json(scenario, plan), seed=seed, round_no=round_no, speed=speed, log_path=log_path,
                            run_meta=dict(run_meta or {}, run=run), live=live)
    result: dict[str, dict] = {}
    got_result = threading.Event()
    sim = {"s": 0.0}

    def on_result(path: str, request: dict | None) -> dict:
        result["record"] = request or {}
        got_result.set()
        return {"ok": True}

    with Supervisor() as supervisor, Bus.router(run, [listen] if listen else None) as bus:
        connect = bus.local_endpoint()
        bus.queryable("config/*", lambda path, request: config if path.split("/", 1)[1] in (PHYSICS, *ids)
                      else None)
        bus.queryable("result", on_result)
        replanner, replanning = Replanner(scenario, plan, seed), threading.Lock()

        def on_replan(path: str, request: dict | None) -> dict:
            # Closed loop: the round's planner, here; the physics server logs what the robot will drive.
            # Zenoh may answer two robots' queries on two threads: one re-plan at a time.
            if not request or "position" not in request or "energy_j" not in request:
                return {"plan": None}
            with replanning:
                data, ratio = replanner.answer_json(request)
                if data is not None:
                    bus.publish(REPLANNED, {"plan": data, "robot": replanner.robot, "yield_ratio": ratio})
            return {"plan": data, "yield_ratio": ratio}

        bus.queryable(REPLAN, on_replan)
        clock = bus.mailbox("/clock")
        alive = AliveSet(bus)
        bus.declare_alive(ORCHESTRATOR)
        supervisor.spawn([sys.executable, "-m", "testbed", "physics", "--connect", connect, "--run", run],
                         PHYSICS, arms_deathsig=True)
        # The robots stay in this session and the physics server has its own: where Linux shares
        # the CPU between sessions first (autogroup), the server then gets a fair share against all
        # robots together, not one share in 42. At 40 robots on 2 cores that took the round from
        # 0.86 to about 1.0 times real time (BENCHMARKS.md).
        local = [i for i in ids if i not in external]
        if local:
            # One zygote imports what robots need once and forks them all (BENCHMARKS.md: start-up).
            zygote = supervisor.zygote([sys.executable, "-m", "testbed.runners.zygote"], env={**os.environ, **ONE_THREAD})
            for robot_id in local:
                zygote.fork(robot_id, {"role": "wet" if is_wet(robot_id) else "noncooperative", "id": robot_id,
                                       "connect": connect, "run": run,
                                       "title": " ".join(agent_command(robot_id, connect, run))})
            zygote.done()
        spawned = [PHYSICS, *(i for i in ids if i not in external)]
        _wait_up(alive, supervisor, spawned, START_TIMEOUT_S + START_TIMEOUT_PER_PROCESS_S * len(spawned))
        for robot_id in external:  # once the physics server is up: `wetbed doctor --run` then sees it all
            if announce is not None:
                announce(f"waiting for {robot_id}: start it with\n  wetbed agent --role "
                         f"{'wet' if is_wet(robot_id) else 'noncooperative'} --id {robot_id} "
                         f"--connect {connect} --run {run}")
        if external:
            _wait_up(alive, supervisor, external, external_timeout_s)
        noted = _note_returns(alive, 0)
        pids = {c.name: c.pid for c in supervisor.running()}
        processes = tuple([(ORCHESTRATOR, os.getpid())] + [(n, pids[n]) for n in (PHYSICS, *ids) if n in pids])
        starter = _Starter(bus, {"processes": [{"name": n, "pid": p} for n, p in processes]})
        fault = None
        moved = time.monotonic()
        while not got_result.wait(0.1):
            ticks = parsed(clock.drain(), clock_tick)
            starter.poll(bool(ticks))
            if ticks and ticks[-1][1][0] != sim["s"]:
                sim["s"], moved = ticks[-1][1][0], time.monotonic()
            if progress is not None:
                progress(sim["s"])
            fault = _fault(alive, supervisor, pids) or _stalled(sim["s"], moved)
            noted = _note_returns(alive, noted)
            if fault is not None:
                break
        if fault is not None:
            culprit = fault.split(" ", 1)[0]
            if culprit in pids:
                # A hung process will not end by itself: end it now rather than after the grace period.
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(pids[culprit], signal.SIGKILL)
            bus.publish("/ctl/stop", {"fault": fault})
            if PHYSICS in alive.alive:
                got_result.wait(RESULT_TIMEOUT_S)
        bus.publish("/ctl/stop", {"fault": fault or "round over"})
        if progress is not None:
            progress(sim["s"])
        # Let the processes end by themselves on the stop message before the supervisor ends them.
        deadline = time.monotonic() + STOP_GRACE_S
        while supervisor.running() and time.monotonic() < deadline:
            time.sleep(0.05)
    if "record" in result:
        record = record_from_json(result["record"])
        record = replace(record, processes=processes, fault=fault or record.fault,
                       completed=record.completed and fault is None)
        return record
    return _record_from_log(scenario, plan, round_no, log_path, fault or "the physics server sent no result",
                            processes)


class _Starter:
    """Publishes ctl/start, again every START_REPEAT_S until the world's first /clock shows it was heard."""

    def __init__(self, bus: Bus, message: dict) -> None:
        self.bus, self.message = bus, message
        self.heard = False
        self._last = time.monotonic()
        bus.publish("/ctl/start", message)

    def poll(self, ticked: bool) -> None:
        """Note whether a /clock came, and publish again if none has yet and it is time."""
        self.heard = self.heard or ticked
        if not self.heard and time.monotonic() - self._last >= START_REPEAT_S:
            self._last = time.monotonic()
            self.bus.publish("/ctl/start", self.message)


def _plan_json(scenario: Scenario, plan: Plan | FleetPlan) -> dict:
    """The plan as the round's processes and its record carry it: plan/1, or a fleet's plan/2."""
    return fleet_to_json(plan, scenario.name) if isinstance(plan, FleetPlan) else plan_to_json(plan, scenario.name)


def _record_from_log(scenario: Scenario, plan: Plan | FleetPlan, round_no: int, log_path: str | None, fault: str,
                     processes: tuple) -> RoundRecord:
    """What can be said of a round whose physics server died: its log up to the last flush."""
    from testbed.log.reader import LogError, read_log
    from testbed.log.replay import record_from_log

    try:
        record = record_from_log(read_log(log_path)) if log_path else None
    except (LogError, ValueError):
        record = None
    if record is None:
        k = len(scenario.harvesters.positions)
        record = RoundRecord(round=round_no, plan=_plan_json(scenario, plan), events=(), energy_j=np.zeros(k),
                             requirement_j=np.full(k, scenario.harvesters.requirement_j),
                             collisions={"wet_robot": 0, "total": 0}, min_clearance_m=0.0, sim_s=0.0, wall_s=0.0,
                             completed=False, fault=fault, log=log_path)
    return replace(record, completed=False, fault=fault, processes=processes)


def _wait_up(alive: AliveSet, supervisor: Supervisor, names: Sequence[str], timeout_s: float) -> None:
    """Wait until every named process is alive; a clear error if one exits first or time runs out."""
    deadline = time.monotonic() + timeout_s
    missing = set(names)
    while missing and time.monotonic() < deadline:
        missing = alive.wait_for(names, 0.2)
        for name, code in supervisor.poll():
            raise RoundSetupError(f"{name} exited with status {code} before the round started")
    if missing:
        raise RoundSetupError(f"{', '.join(sorted(missing))} did not come up within {timeout_s:g} s")


def _fault(alive: AliveSet, supervisor: Supervisor, pids: Mapping[str, int],
           grace_s: float = RECONNECT_GRACE_S) -> str | None:
    """A clear message naming a process that died or hung, or None while all is well.

    A process whose token went but which still runs is given `grace_s` to come back: its lease may have
    run out only because it (or this process) was starved of CPU, and its session then reconnects."""
    for name, code in supervisor.poll():
        return f"{name} (pid {pids.get(name, '?')}) died ({exit_status(code)}) during the round"
    children = {c.name: c for c in supervisor.children}
    now = time.monotonic()
    for name, since in alive.gone().items():
        if name == ORCHESTRATOR or now - since < grace_s:
            continue
        if name not in children:
            return (f"{name} (external) stopped answering: its Zenoh liveliness token has been gone for "
                    f"{now - since:.1f} s (it died or hung)")
        return f"{name} (pid {pids.get(name, '?')}) {_unresponsive(children[name], now - since)}"
    return None


def _stalled(sim_s: float, moved: float) -> str | None:
    """A fault if the world's clock has not moved for STALL_S (wall) since `moved`."""
    if time.monotonic() - moved < STALL_S:
        return None
    return (f"the world's clock stood at {sim_s:.2f} s for {STALL_S:g} s with every process alive (one hangs "
            f"in its own code, or the messages the world waits for were lost)")


def _note_returns(alive: AliveSet, noted: int) -> int:
    """Log each process that came back after its token went, from the `noted`-th on; how many there are."""
    returned = list(alive.returned)
    for name, away_s in returned[noted:]:
        _log.info("%s was unresponsive for %.1f s and came back (its Zenoh lease ran out, its session "
                  "reconnected)", name, away_s)
    return len(returned)


def exit_status(code: int) -> str:
    """An exit status as a fault tells it: `exit status 1`, `exit status -9: SIGKILL`."""
    if code >= 0:
        return f"exit status {code}"
    try:
        return f"exit status {code}: {signal.Signals(-code).name}"
    except ValueError:
        return f"exit status {code}"


def _unresponsive(child: Child, gone_s: float) -> str:
    """What a child that runs but whose token stays gone is: stopped, or starved of CPU."""
    how = "stopped" if _process_state(child.pid) in ("T", "t") else "starved"
    return f"was unresponsive for {gone_s:.1f} s ({how}: process alive, lease lost)"


def _process_state(pid: int) -> str:
    """The state letter of a process in /proc (R, S, T, ...), or "" if it cannot be read."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return ""
    return stat[stat.rindex(")") + 2:][:1]
