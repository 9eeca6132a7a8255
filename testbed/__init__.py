"""wetbed's testbed, and its Python API (docs/api.md).

    import testbed
    scenario = testbed.load_scenario("scenarios/paper20.toml")
    plan = testbed.make_plan(scenario, "joint")
    record = testbed.run_round(scenario, plan, mode="centralized", log="run.mcap")
    print(record.mission_s, record.satisfied, testbed.report_from_log("run.mcap"))

Importing it loads neither PyBullet nor Zenoh: each function imports what it needs.
"""

from planner.errors import BadInputError, FaultError, WetbedError
from planner.plugins import PluginError
from testbed.api import (
    Comparison,
    Sweep,
    load_scenario,
    make_plan,
    plan_from_json,
    plan_to_json,
    read_log,
    report_from_log,
    run_compare,
    run_hil,
    run_round,
    run_sweep,
)
from testbed.checks import AgentCheck, AgentCheckError, check_agent

__all__ = [
    "AgentCheck",
    "AgentCheckError",
    "BadInputError",
    "Comparison",
    "FaultError",
    "PluginError",
    "WetbedError",
    "check_agent",
    "load_scenario",
    "make_plan",
    "plan_from_json",
    "plan_to_json",
    "read_log",
    "report_from_log",
    "run_compare",
    "run_hil",
    "run_round",
    "run_sweep",
    "Sweep",
]
