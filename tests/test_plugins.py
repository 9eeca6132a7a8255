"""Plug-ins: schemes and agents of the user's own, end to end in both modes, and the agent checker."""

import json
import subprocess
import sys
import textwrap

import pytest

import testbed
from planner.plugins import PluginError
from testbed.checks import check_agent
from testbed.config.scenario import loads, to_toml

SMALL = {
    "name": "plugins",
    "seed": 3,
    "area": {"size_m": [4.0, 4.0]},
    "wet_robot": {"start": [0.5, 0.5]},
    "harvesters": {"positions": [[1.5, 2.0], [2.8, 2.6], [3.2, 1.0]]},
    "noncooperative": {"count": 1},
    "planner": {"search_kicks": 2},
}

SCHEME = '''
import planner

def reversed_visit_each(problem, *, seed):
    """visit-each's stops, driven in reverse."""
    plan = planner.plan_scheme("visit-each", problem, seed=seed)
    return planner.make_plan(problem, "reversed", plan.anchors[::-1], plan.dwell_s[::-1])

not_a_scheme = 42

def wrong_signature(problem):
    return None
'''

PROBE = '''
import json, os, sys
from pathlib import Path

from agents import WetAgent

FORBIDDEN = ("pybullet", "highspy", "ortools", "sklearn")


class ProbeWetAgent(WetAgent):
    """The built-in WET agent that writes, on its first step, which process it runs in."""

    def step(self, observation, local_time_s):
        if not getattr(self, "_probed", False):
            self._probed = True
            loaded = [m for m in FORBIDDEN if m in sys.modules]
            Path(__file__).with_name("probe.json").write_text(json.dumps({"pid": os.getpid(), "loaded": loaded}))
        return super().step(observation, local_time_s)
'''

BROKEN = '''
import random
import time

from agents import Command, WetAgent


class GlobalRandomAgent(WetAgent):
    def step(self, observation, local_time_s):
        command = super().step(observation, local_time_s)
        return Command(command.v_mps * random.uniform(0.9, 1.0), command.omega_rps)


class WallClockAgent(WetAgent):
    """Dwells by the wall clock: every command depends on when it is asked."""

    def step(self, observation, local_time_s):
        command = super().step(observation, local_time_s)
        return Command(command.v_mps, command.omega_rps + 1e-3 * (time.monotonic() % 1.0))


class NoEvents:
    def __init__(self, **kwargs):
        self.id = kwargs["robot_id"]
        self.done = False

    def step(self, observation, local_time_s):
        return Command(0.0, 0.0)


class TupleCommands(WetAgent):
    def step(self, observation, local_time_s):
        command = super().step(observation, local_time_s)
        return (command.v_mps, command.omega_rps)
'''


@pytest.fixture()
def folder(tmp_path):
    (tmp_path / "my_scheme.py").write_text(SCHEME)
    (tmp_path / "probe_agent.py").write_text(PROBE)
    (tmp_path / "broken_agents.py").write_text(BROKEN)
    (tmp_path / "small.toml").write_text(to_toml(SMALL))
    return tmp_path


def test_a_scheme_plug_in_plans_under_its_own_name(folder, monkeypatch):
    monkeypatch.chdir(folder)
    scenario = testbed.load_scenario("small.toml")
    plan = testbed.make_plan(scenario, "my_scheme.py:reversed_visit_each")
    reference = testbed.make_plan(scenario, "visit-each")
    assert plan.scheme == "my_scheme.py:reversed_visit_each"
    assert plan.anchors.tolist() == reference.anchors[::-1].tolist()
    assert testbed.plan_to_json(plan)["scheme"] == "my_scheme.py:reversed_visit_each"


@pytest.mark.parametrize("ref, words", [
    ("no_such_module_anywhere:plan", "no module named 'no_such_module_anywhere'"),
    ("missing.py:plan", "no file"),
    ("my_scheme.py:absent", "has no 'absent'"),
    ("my_scheme.py:not_a_scheme", "not callable"),
    ("my_scheme.py:wrong_signature", "(problem, *, seed)"),
    ("no-colon-here", "unknown scheme"),
])
def test_a_bad_scheme_reference_is_bad_input_naming_it(folder, monkeypatch, ref, words):
    monkeypatch.chdir(folder)
    with pytest.raises(PluginError) as err:
        testbed.make_plan(testbed.load_scenario("small.toml"), ref)
    assert words in str(err.value)
    assert err.value.exit_code == 2


def test_an_installed_scheme_is_found_through_its_entry_point(folder):
    """A distribution on the path with a `wetbed.schemes` entry point, as pip would install it."""
    dist = folder / "site" / "wetbed_extra-1.0.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: wetbed-extra\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[wetbed.schemes]\nreversed = my_scheme:reversed_visit_each\n")
    (folder / "site" / "my_scheme.py").write_text(SCHEME)
    code = textwrap.dedent("""
        import json, planner, testbed
        names = {s.name: s.origin for s in planner.list_schemes()}
        scenario = testbed.load_scenario("small.toml")
        plan, reference = testbed.make_plan(scenario, "reversed"), testbed.make_plan(scenario, "visit-each")
        print(json.dumps({"names": names, "scheme": plan.scheme,
                          "reversed": plan.anchors.tolist() == reference.anchors[::-1].tolist()}))
    """)
    env = {"PYTHONPATH": str(folder / "site"), "PATH": "/usr/bin:/bin"}
    res = subprocess.run([sys.executable, "-c", code], cwd=folder, capture_output=True, text=True, env=env,
                         timeout=120, check=False)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["names"]["reversed"] == "wetbed-extra"
    assert out["names"]["joint"] == "built-in"
    assert out["scheme"] == "reversed" and out["reversed"]


def _probe_scenario(folder):
    data = {**SMALL, "wet_robot": {**SMALL["wet_robot"], "agent": "probe_agent.py:ProbeWetAgent"}}
    (folder / "probe.toml").write_text(to_toml(data))
    return testbed.load_scenario(folder / "probe.toml")


def test_an_agent_plug_in_drives_the_wet_robot_in_the_centralized_loop(folder):
    import os

    scenario = _probe_scenario(folder)
    record = testbed.run_round(scenario, testbed.make_plan(scenario), mode="centralized", seed=3)
    assert record.completed and all(record.satisfied)
    assert json.loads((folder / "probe.json").read_text())["pid"] == os.getpid()


@pytest.mark.process
def test_an_agent_plug_in_runs_inside_the_wet_robots_own_process(folder):
    scenario = _probe_scenario(folder)
    plan = testbed.make_plan(scenario)
    record = testbed.run_round(scenario, plan, mode="distributed", seed=3, speed=10.0, log=folder / "d.mcap")
    assert record.completed and all(record.satisfied)
    probe = json.loads((folder / "probe.json").read_text())
    pids = dict(record.processes)
    assert probe["pid"] == pids["wet0"] != pids["physics"]
    assert probe["loaded"] == []  # no PyBullet and none of the planner's search in a robot process


def test_a_bad_agent_reference_stops_the_round_before_it_starts(folder):
    data = {**SMALL, "wet_robot": {**SMALL["wet_robot"], "agent": "probe_agent.py:Nobody"}}
    (folder / "bad.toml").write_text(to_toml(data))
    scenario = testbed.load_scenario(folder / "bad.toml")
    with pytest.raises(PluginError, match="has no 'Nobody'"):
        testbed.run_round(scenario, testbed.make_plan(scenario), mode="centralized", log=folder / "no.mcap")
    assert not (folder / "no.mcap").exists()


@pytest.mark.parametrize("role", ["wet", "noncooperative"])
def test_check_agent_passes_the_built_in_agents(role):
    check = check_agent(role=role)
    assert check.ticks > 0
    if role == "wet":
        assert check.done and check.events[-1].kind == "arrive" and check.events[-1].stop is None


@pytest.mark.parametrize("name, words", [
    ("GlobalRandomAgent", "global random"),
    ("WallClockAgent", "wall clock"),
    ("NoEvents", "drain_events()"),
    ("TupleCommands", "not a finite agents.Command"),
])
def test_check_agent_fails_a_broken_agent_saying_why(folder, monkeypatch, name, words):
    monkeypatch.syspath_prepend(str(folder))
    with pytest.raises(testbed.AgentCheckError, match=words):
        check_agent(f"broken_agents:{name}")


def test_check_agent_uses_the_scenarios_own_plug_in(folder):
    check = check_agent(scenario=_probe_scenario(folder))
    assert check.agent == "ProbeWetAgent" and check.done


def test_scenario_text_round_trips_the_agent_key(folder):
    scenario = _probe_scenario(folder)
    assert loads(scenario.text, str(folder / "probe.toml")).wet_robot.agent == "probe_agent.py:ProbeWetAgent"


@pytest.mark.e2e
def test_on_the_command_line_a_bad_agent_is_bad_input_and_a_failing_plug_in_is_not_wetbeds_bug(folder):
    from conftest import wetbed

    data = {**SMALL, "wet_robot": {**SMALL["wet_robot"], "agent": "probe_agent.py:Nobody"}}
    (folder / "bad.toml").write_text(to_toml(data))
    res = wetbed("run", "bad.toml", "--mode", "distributed", "--log", "bad.mcap", cwd=folder)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "plug-in 'probe_agent.py:Nobody'" in res.stderr and "has no 'Nobody'" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and not (folder / "bad.mcap").exists()
    (folder / "boom.py").write_text("def plan(problem, *, seed):\n    raise ZeroDivisionError('mine')\n")
    res = wetbed("plan", "small.toml", "--scheme", "boom.py:plan", cwd=folder)
    assert res.returncode == 1
    assert "a plug-in raised ZeroDivisionError at" in res.stderr and "boom.py:2" in res.stderr
    assert "bug in wetbed" not in res.stderr
