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


def test_random_search_trains_a_few_steps_and_draws_its_curve(tmp_path):
    out = run(str(EXAMPLES / "train_random_search.py"), "--iterations", "2", "--directions", "1",
              "--max-round-s", "3", "--out", str(tmp_path))
    rows = (tmp_path / "curve.csv").read_text().splitlines()
    assert rows[0] == "iteration,return" and len(rows) == 1 + 3  # the untrained policy and two iterations
    returns = [float(r.split(",")[1]) for r in rows[1:]]
    assert all(-3.5 <= r <= 100.0 for r in returns)  # minus 3 s at most, plus the share delivered
    assert (tmp_path / "curve.png").stat().st_size > 0 and "iteration 2/2" in out


COVERED = ["plan_and_plot.py", "custom_scheme.py", "custom_agent.py", "read_log.py", "train_random_search.py"]
