"""`check_agent`: the conformance check an agent plug-in's author runs (as Gymnasium's `check_env`).

The agent is driven in a closed kinematic loop (a unicycle integrated in pure numpy, with one other
robot circling nearby) on a small floor, three times: as it is, with the global random generators
disturbed, and with the wall clock shifted. It passes when it keeps the interface, gives the same
commands for the same seed every time, draws nothing from global random state and reads no wall clock.
"""

from __future__ import annotations

import math
import random
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from agents.interface import AgentEvent, Command, Neighbour, Observation
from planner.errors import WetbedError
from planner.plan import Plan
from planner.plugins import PluginError, load_reference
from testbed.config.roster import WET_ID, agent_class, agent_kwargs
from testbed.config.scenario import Scenario, loads

CHECK_SCENARIO = """
name = "check-agent"
seed = 5
[area]
size_m = [4.0, 4.0]
[wet_robot]
start = [0.5, 0.5]
[harvesters]
positions = [[1.6, 2.2], [2.6, 1.4], [3.2, 3.0]]
[noncooperative]
count = 1
"""
EVENT_KINDS = ("arrive", "dwell_start", "dwell_end", "end")
WALL_CLOCKS = ("time", "monotonic", "perf_counter", "time_ns", "monotonic_ns", "perf_counter_ns")
# Local clock of the checked robot: an offset and a drift, as distributed mode gives every robot.
LOCAL_OFFSET_S, LOCAL_DRIFT = 3.21, 1e-4


class AgentCheckError(WetbedError):
    """An agent that fails the conformance check; the message lists every failure."""


@dataclass(frozen=True)
class AgentCheck:
    """A passed check: what was driven and what the agent did."""

    agent: str
    robot_id: str
    ticks: int
    events: tuple[AgentEvent, ...]
    done: bool


def check_agent(agent: str | type | None = None, *, role: str = "wet", scenario: Scenario | None = None,
                seed: int = 0, ticks: int = 3000) -> AgentCheck:
    """Check an agent class (or a 'module:Class' reference; None: the scenario's own) against the interface.

    Raises AgentCheckError listing every failure; returns what the agent did when it passes."""
    if role not in ("wet", "noncooperative"):
        raise ValueError(f"role must be 'wet' or 'noncooperative', got {role!r}")
    scenario = scenario or loads(CHECK_SCENARIO, "check-agent.toml")
    robot_id = WET_ID if role == "wet" else "nc0"
    cls = _agent_class(scenario, robot_id, agent)
    name = getattr(cls, "__qualname__", repr(cls))
    plan = _plan(scenario)
    failures: list[str] = []
    # Every run reads a scripted wall clock, so that only the third, whose clock differs, can tell a
    # wall-clock reader from an agent that is not deterministic.
    with _scripted_wall_clock(cls, start_s=1000.0, step_s=0.001):
        first = _drive(cls, scenario, plan, robot_id, seed, ticks, failures)
    if failures:
        raise AgentCheckError(f"agent {name}: " + "; ".join(failures))
    random.seed(seed + 1), np.random.seed(seed + 1)  # as PettingZoo's seed test: disturb global state
    with _scripted_wall_clock(cls, start_s=1000.0, step_s=0.001):
        disturbed = _drive(cls, scenario, plan, robot_id, seed, ticks, failures)
    with _scripted_wall_clock(cls, start_s=12345.0, step_s=0.5):
        shifted = _drive(cls, scenario, plan, robot_id, seed, ticks, failures)
    if disturbed.commands != first.commands:
        failures.append("two runs with the same seed gave different commands (is all randomness drawn "
                        "from the seed the agent is given?)")
    elif shifted.commands != first.commands:
        failures.append("its commands change with the wall clock: time an agent by the local_time it is given")
    if failures:
        raise AgentCheckError(f"agent {name}: " + "; ".join(dict.fromkeys(failures)))
    return AgentCheck(name, robot_id, ticks, first.events, first.done)


def _agent_class(scenario: Scenario, robot_id: str, agent: str | type | None) -> type:
    if isinstance(agent, type):
        return agent
    if isinstance(agent, str):
        cls = load_reference(agent)
        if not isinstance(cls, type):
            raise PluginError(f"agent plug-in {agent!r} is not a class")
        return cls
    return agent_class(scenario, robot_id)


def _plan(scenario: Scenario) -> Plan:
    from planner.schemes import plan_scheme

    return plan_scheme("visit-each", scenario.problem())


@dataclass
class _Run:
    commands: list[tuple[float, float]]
    events: tuple[AgentEvent, ...]
    done: bool


def _drive(cls: type, scenario: Scenario, plan: Plan, robot_id: str, seed: int, ticks: int,
           failures: list[str]) -> _Run:
    """The agent in a closed kinematic loop; interface failures appended to `failures`."""
    try:
        agent = cls(**agent_kwargs(scenario, plan, robot_id, seed))
    except TypeError as err:
        failures.append(f"cannot be constructed with the built-in agent's keyword arguments: {err}")
        return _Run([], (), False)
    if getattr(agent, "id", None) != robot_id:
        failures.append(f"its `id` is {getattr(agent, 'id', None)!r}, expected {robot_id!r}")
    global_state = (random.getstate(), _np_state())
    x, y, yaw = scenario.wet_robot.home[0], scenario.wet_robot.home[1], 0.0
    period = 1.0 / scenario.testbed.control_hz
    run = _Run([], (), False)
    events: list[AgentEvent] = []
    for k in range(ticks):
        t = k * period
        other = (2.0 + 1.2 * math.cos(0.2 * t), 2.0 + 1.2 * math.sin(0.2 * t))
        velocity = (-0.24 * math.sin(0.2 * t), 0.24 * math.cos(0.2 * t))
        obs = Observation((x, y), yaw, (0.0, 0.0), (Neighbour("nc9", other, velocity, 0.18),))
        command = agent.step(obs, LOCAL_OFFSET_S + t * (1 + LOCAL_DRIFT))
        if not _is_command(command):
            failures.append(f"step() returned {command!r}, not a finite agents.Command")
            return run
        run.commands.append((command.v_mps, command.omega_rps))
        events.extend(_events(agent, failures))
        x, y = x + command.v_mps * math.cos(yaw) * period, y + command.v_mps * math.sin(yaw) * period
        yaw = math.remainder(yaw + command.omega_rps * period, math.tau)
        if robot_id == WET_ID and _done(agent, failures):
            run.done = True
            break
    if (random.getstate(), _np_state()) != global_state:
        failures.append("it draws from the global random generators (random / numpy.random): "
                        "use a generator seeded with the seed it is given")
    run.events = tuple(events)
    return run


def _is_command(command: object) -> bool:
    return isinstance(command, Command) and math.isfinite(command.v_mps) and math.isfinite(command.omega_rps)


def _events(agent: object, failures: list[str]) -> list[AgentEvent]:
    drain = getattr(agent, "drain_events", None)
    drained = drain() if callable(drain) else None
    if not isinstance(drained, list) or not all(isinstance(e, AgentEvent) for e in drained):
        failures.append(f"drain_events() returned {drained!r}, not a list of agents.AgentEvent")
        return []
    for e in drained:
        if e.kind not in EVENT_KINDS:
            failures.append(f"event kind {e.kind!r} is not one of {', '.join(EVENT_KINDS)}")
    return drained


def _done(agent: object, failures: list[str]) -> bool:
    done = getattr(agent, "done", None)
    if not isinstance(done, bool):
        failures.append(f"its `done` is {done!r}, not a bool (the WET robot's round ends on it)")
        return False
    return done


def _np_state() -> tuple:
    kind, keys, pos, has_gauss, cached = np.random.get_state(legacy=True)
    return kind, np.asarray(keys).tobytes(), pos, has_gauss, cached


@contextmanager
def _scripted_wall_clock(cls: type, *, start_s: float, step_s: float) -> Iterator[None]:
    """Every wall clock of `time`, also as imported by name into the agent's module, reads a script."""
    originals = {name: getattr(time, name) for name in WALL_CLOCKS}
    shifted = {name: _script(name, start_s, step_s) for name in originals}
    module: ModuleType | None = sys.modules.get(cls.__module__)
    bound = {k: v for k, v in vars(module).items() if any(v is fn for fn in originals.values())} if module else {}
    try:
        for name, fn in shifted.items():
            setattr(time, name, fn)
        for key, fn in bound.items():
            setattr(module, key, shifted[next(n for n, o in originals.items() if o is fn)])
        yield
    finally:
        for name, fn in originals.items():
            setattr(time, name, fn)
        for key, fn in bound.items():
            setattr(module, key, fn)


def _script(name: str, start_s: float, step_s: float) -> Callable[[], float]:
    """A clock that reads `start_s`, then `step_s` later at every reading."""
    scale = 1_000_000_000 if name.endswith("_ns") else 1
    state = {"now": start_s * scale}

    def read() -> float:
        state["now"] += step_s * scale
        return int(state["now"]) if scale > 1 else state["now"]

    return read
