"""`wetbed generate` and the scenario library: deterministic, valid, every harvester reachable."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT

from planner.schemes import plan_scheme
from testbed.config.layouts import LAYOUTS, LayoutError, generate
from testbed.config.scenario import load, loads


@pytest.mark.parametrize("layout", LAYOUTS)
def test_the_same_arguments_give_the_same_bytes_and_another_seed_another_floor(layout):
    one = generate(layout, 12, noncooperative=2, seed=4)
    assert one == generate(layout, 12, noncooperative=2, seed=4)
    assert one != generate(layout, 12, noncooperative=2, seed=5)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_a_generated_floor_loads_with_its_harvesters_apart_off_obstacles_and_reachable(layout):
    scenario = loads(generate(layout, 16, noncooperative=3, seed=2), f"{layout}.toml")
    h = scenario.harvester_array()
    assert len(h) == 16 and scenario.noncooperative.count == 3
    gaps = np.linalg.norm(h[:, None] - h[None], axis=-1) + np.eye(len(h)) * 9
    assert gaps.min() >= 0.3
    problem = scenario.problem()
    assert bool(problem.obstacles) == (layout in ("warehouse", "office"))
    for body in problem.obstacles:
        assert body.distance(h).min() >= 0.05 - 1e-9
    # Every harvester has an anchor the WET robot can reach: the plan satisfies all of them.
    plan = plan_scheme("joint", problem)
    assert np.all(plan.energy_j >= problem.requirement_j * (1 - 1e-6))
    assert np.all(np.isfinite(plan.legs_s))


def test_bad_arguments_are_layout_errors():
    with pytest.raises(LayoutError, match="unknown layout"):
        generate("maze", 10)
    with pytest.raises(LayoutError, match="--harvesters"):
        generate("uniform", 0)
    with pytest.raises(LayoutError, match="no room"):
        generate("uniform", 400, size_m=(4.0, 4.0))


@pytest.mark.e2e
def test_wetbed_generate_writes_a_file_that_loads_and_refuses_bad_input(tmp_path):
    out = tmp_path / "office.toml"
    cmd = [sys.executable, "-m", "testbed", "generate", "office", "--harvesters", "10", "--noncooperative", "2",
           "--seed", "3", "--out", str(out)]
    done = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert load(out).name == "office10" and "# Generated: wetbed generate office" in out.read_text()
    first = out.read_bytes()
    out.unlink()
    again = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0 and out.read_bytes() == first
    bad = subprocess.run([sys.executable, "-m", "testbed", "generate", "uniform", "--harvesters", "500", "--size",
                          "3", "3", "--out", str(tmp_path / "x.toml")], check=False, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "Traceback" not in bad.stderr
    assert not (tmp_path / "x.toml").exists()


@pytest.mark.parametrize("name", ["paper20", "warehouse", "office", "large", "crowded"])
def test_every_library_scenario_loads_and_says_what_it_tests(name):
    path = ROOT / "scenarios" / f"{name}.toml"
    scenario = load(path)
    first = path.read_text().splitlines()[0]
    assert first.startswith("# ") and len(first) > 20
    assert scenario.name == name
