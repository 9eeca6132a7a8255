"""The layout's rules: dependencies run one way, and light code never loads heavy libraries."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]
# Each unit and the units it may import (besides itself): planner and agents under everything.
ALLOWED = {
    "planner": set(),
    "agents": {"planner"},
    "testbed.config": {"planner", "agents"},
    "testbed.transport": {"planner"},
    "testbed.log": {"planner", "agents", "testbed.config", "testbed.transport"},
    "testbed.sim": {"planner", "agents", "testbed.config", "testbed.log"},
    # viz: the live view, served by the process that owns the physics (a runner)
    "testbed.runners": {"planner", "agents", "testbed.config", "testbed.transport", "testbed.log", "testbed.sim",
                        "testbed.viz"},
    "testbed.viz": {"planner", "agents", "testbed.config", "testbed.log"},
    "testbed.experiments": {"planner", "agents", "testbed.config", "testbed.log", "testbed.sim", "testbed.runners",
                            "testbed.viz"},
    "testbed.env": {"planner", "agents", "testbed.config", "testbed.log", "testbed.runners"},
}
ALLOWED["testbed.checks"] = {"planner", "agents", "testbed.config"}
ALLOWED["testbed.api"] = set(ALLOWED) - {"testbed.api"}
ALLOWED["testbed.__init__"] = {"planner", "testbed.api", "testbed.checks"}
ALLOWED["testbed.cli"] = set(ALLOWED) - {"testbed.__init__"}
ALLOWED["testbed.__main__"] = {"testbed.cli"}


def unit(module: str) -> str:
    """planner.joint -> planner; testbed.sim.world -> testbed.sim; testbed.api -> testbed.api."""
    parts = module.split(".")
    if parts[0] != "testbed":
        return parts[0]
    return "testbed." + (parts[1] if len(parts) > 1 else "__init__")


def imports(path: Path) -> set[str]:
    """Every project module a file imports, at the top or inside a function."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = [node.module] if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 \
            else [a.name for a in node.names] if isinstance(node, ast.Import) else []
        found |= {n for n in names if n.split(".")[0] in ("planner", "agents", "testbed")}
    return found


def test_dependencies_run_one_way():
    wrong = []
    for package in ("planner", "agents", "testbed"):
        for path in sorted((ROOT / package).rglob("*.py")):
            here = unit(".".join(path.relative_to(ROOT).with_suffix("").parts))
            for target in imports(path):
                if unit(target) != here and unit(target) not in ALLOWED[here]:
                    wrong.append(f"{path.relative_to(ROOT)} imports {target}")
    assert wrong == []


def loaded_after(code: str) -> list[str]:
    """Which heavy libraries a fresh interpreter has loaded after running `code`."""
    probe = code + "\nimport json, sys\nprint(json.dumps(sorted(m for m in ('pybullet', 'zenoh', 'highspy', " \
                   "'ortools', 'sklearn', 'matplotlib') if m in sys.modules)))"
    res = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=120,
                         check=False)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_planner_agents_and_the_scenario_loader_load_neither_pybullet_nor_zenoh():
    modules = [".".join(p.relative_to(ROOT).with_suffix("").parts) for package in ("planner", "agents")
               for p in sorted((ROOT / package).glob("*.py")) if p.name != "__init__.py"]
    code = "\n".join(f"import {m}" for m in modules + ["testbed", "testbed.config.scenario",
                                                      "testbed.config.roster"])
    assert not {"pybullet", "zenoh"} & set(loaded_after(code))


def test_import_testbed_and_a_scenario_load_nothing_heavy():
    assert loaded_after("import testbed\ntestbed.load_scenario('scenarios/paper20.toml')") == []


def test_a_robot_process_module_loads_no_physics_and_no_search():
    """What `wetbed agent` imports before it runs a robot (the process itself is checked in
    tests/test_plugins.py, from inside a running robot process)."""
    code = "import testbed.cli, testbed.runners.distributed, testbed.config.roster, agents.wet, agents.noncooperative"
    assert not {"pybullet", "highspy", "ortools", "sklearn"} & set(loaded_after(code))
