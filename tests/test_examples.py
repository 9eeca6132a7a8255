"""Every script in examples/ runs as a user would run it, and says what it should."""

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
SMALL = ROOT / "tests" / "fixtures" / "v0.1-scenario.toml"


def run(*args: str, cwd: Path = ROOT) -> str:
    res = subprocess.run([sys.executable, *args], cwd=cwd, capture_output=True, text=True, timeout=300,
                         check=False)
    assert res.returncode == 0, res.stderr
    return res.stdout


def test_every_example_is_covered_here():
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == sorted(COVERED)


def test_plan_and_plot(tmp_path):
    out = run(str(EXAMPLES / "plan_and_plot.py"), str(SMALL), "--out", str(tmp_path / "route.png"))
    assert "stop 1:" in out and (tmp_path / "route.png").stat().st_size > 10_000


def test_custom_scheme_from_python_and_from_the_command_line(tmp_path):
    out = run(str(EXAMPLES / "custom_scheme.py"), str(ROOT / "scenarios" / "paper20.toml"))
    assert "nearest-first" in out and "joint:" in out
    res = subprocess.run([sys.executable, "-m", "testbed", "plan", str(ROOT / "scenarios" / "paper20.toml"),
                          "--scheme", "examples/custom_scheme.py:nearest_first", "--out", str(tmp_path / "p.json")],
                         cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
    assert res.returncode == 0, res.stderr
    assert '"scheme": "examples/custom_scheme.py:nearest_first"' in (tmp_path / "p.json").read_text()


def test_custom_agent_in_distributed_mode():
    out = run(str(EXAMPLES / "custom_agent.py"))
    assert "check_agent: CautiousWetAgent passed" in out
    assert "completed True" in out and "wet0" in out


def test_read_log_runs_a_round_and_reads_it_back():
    out = run(str(EXAMPLES / "read_log.py"))
    assert "poses of wet0" in out and "satisfied 3/3" in out


COVERED = ["plan_and_plot.py", "custom_scheme.py", "custom_agent.py", "read_log.py"]
