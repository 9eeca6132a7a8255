"""`wetbed plan` as a user runs it: a real subprocess, real files, clear errors."""

import json
import subprocess
import sys

import pytest

from testbed.config.scenario import to_toml


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "testbed", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=120, check=False)


SMALL = {
    "name": "small",
    "area": {"size_m": [5.0, 5.0]},
    "wet_robot": {"start": [0.5, 0.5]},
    "harvesters": {"positions": [[1.5, 2.0], [1.8, 2.3], [3.8, 3.9], [4.0, 3.5]]},
    "planner": {"search_kicks": 2},
}


@pytest.fixture
def small(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(to_toml(SMALL))
    return path


def test_plan_prints_table_writes_json_and_figure(small, tmp_path, plan_validator):
    out, png = tmp_path / "plan.json", tmp_path / "route.png"
    res = run("plan", str(small), "--out", str(out), "--plot", str(png))
    assert res.returncode == 0, res.stderr
    assert "motion s" in res.stdout and "total s" in res.stdout and "min margin" in res.stdout
    plan = json.loads(out.read_text())
    plan_validator.validate(plan)
    assert plan["scenario"] == "small" and plan["scheme"] == "joint"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("scheme", ["sequential", "visit-each", "fixed", "uav"])
def test_plan_each_scheme(small, tmp_path, scheme, plan_validator):
    out = tmp_path / "plan.json"
    res = run("plan", str(small), "--scheme", scheme, "--out", str(out))
    assert res.returncode == 0, res.stderr
    plan = json.loads(out.read_text())
    plan_validator.validate(plan)
    assert plan["scheme"] == scheme


@pytest.mark.parametrize("change, key", [
    ("[wet_robot]\nstart = [0.5, 0.5]\nmax_speed_mps = -0.2\n", "wet_robot.max_speed_mps"),
    ("[wet_robot]\nstart = [0.5, 0.5]\nmax_sped_mps = 0.2\n", "wet_robot.max_sped_mps"),
])
def test_bad_scenario_is_one_clear_line_and_exit_2(tmp_path, change, key):
    base = to_toml({k: v for k, v in SMALL.items() if k != "wet_robot"})
    path = tmp_path / "bad.toml"
    path.write_text(base + "\n" + change)
    res = run("plan", str(path))
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.toml" in lines[0] and key in lines[0] and "expected" in lines[0]


def test_missing_and_malformed_files_exit_2(tmp_path):
    res = run("plan", str(tmp_path / "nope.toml"))
    assert res.returncode == 2 and "nope.toml" in res.stderr and "Traceback" not in res.stderr
    broken = tmp_path / "broken.toml"
    broken.write_text("name = 'x'\n[area\n")
    res = run("plan", str(broken))
    assert res.returncode == 2 and "broken.toml" in res.stderr and "Traceback" not in res.stderr


def test_fixed_beyond_reach_is_reported_not_a_traceback(tmp_path):
    far = dict(SMALL, area={"size_m": [40.0, 40.0]},
               harvesters={"positions": [[1.5, 2.0], [39.0, 39.0]]})
    path = tmp_path / "far.toml"
    path.write_text(to_toml(far))
    res = run("plan", str(path), "--scheme", "fixed")
    assert res.returncode == 1
    assert "beyond reach" in res.stderr and "harvesters.positions[1]" in res.stderr
    assert "Traceback" not in res.stderr


def test_help_explains_commands_and_schemes():
    res = run("--help")
    assert res.returncode == 0 and "plan" in res.stdout
    res = run("plan", "--help")
    assert res.returncode == 0
    for word in ("--scheme", "--out", "--plot", "sequential", "visit-each", "exact", "uav"):
        assert word in res.stdout
