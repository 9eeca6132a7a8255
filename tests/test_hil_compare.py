"""HIL rounds and the scheme comparison end to end, on a tiny scenario (real testbed, real logs)."""

import json

import pytest
from conftest import wetbed

from testbed.config.scenario import scenario_from_dict, to_toml
from testbed.experiments.hil import run_hil
from testbed.log.report import legs

TINY = {
    "name": "tiny-hil",
    "seed": 1,
    "area": {"size_m": [4.0, 4.0]},
    "wet_robot": {"start": [0.5, 0.5]},
    # Far enough from the start that the plan drives (samples at many distances to refit from).
    "harvesters": {"positions": [[2.6, 2.4], [2.9, 2.7], [3.2, 1.2]]},
    "noncooperative": {"count": 1},
    "planner": {"search_kicks": 1},
}


@pytest.fixture(scope="module")
def hil_centralized(tmp_path_factory):
    # The physics' channel differs from the planner's belief: exponent 2.2 against 1.73.
    data = {**TINY, "world": {"channel": {"exponent": 2.2}}}
    scenario = scenario_from_dict(data, file="tiny-hil.toml")
    out = tmp_path_factory.mktemp("hil")
    return scenario, run_hil(scenario, mode="centralized", rounds=2, seed=1, log_dir=out, show_progress=False), out


def test_hil_rounds_each_write_a_log_and_the_second_plan_uses_the_refitted_models(hil_centralized):
    scenario, result, out = hil_centralized
    assert len(result.rounds) == 2
    assert (out / "round1.mcap").exists() and (out / "round2.mcap").exists()
    first, second = result.rounds
    assert first.record.completed and second.record.completed
    # Round 2 plans with the exponent the physics really has, learnt from round 1's power samples ...
    assert first.problem.energy.channel == scenario.channel
    assert abs(second.problem.energy.channel.exponent - 2.2) < 0.05
    # ... and with measured legs instead of straight lines at top speed.
    assert second.problem.motion.edges
    driven = [sum(leg["measured_s"] for leg in legs(r.record)) for r in result.rounds]
    assert driven[0] > first.plan.motion_s
    # The refitted plan predicts its round's motion time better than round 1's plan predicted round 1's.
    assert abs(second.plan.motion_s - driven[1]) < abs(first.plan.motion_s - driven[0])


def test_hil_in_distributed_mode(tmp_path, no_leftover_processes):
    scenario = scenario_from_dict(TINY, file="tiny-hil.toml")
    result = run_hil(scenario, mode="distributed", rounds=2, seed=1, log_dir=tmp_path, speed=20.0,
                     show_progress=False)
    assert [r.record.completed for r in result.rounds] == [True, True], result.stopped
    assert result.rounds[1].problem.motion.edges


def test_hil_from_a_recorded_log_starts_with_refitted_models(hil_centralized, tmp_path):
    scenario, _, out = hil_centralized
    result = run_hil(scenario, mode="centralized", rounds=1, seed=1, log_dir=tmp_path,
                     from_log=str(out / "round1.mcap"), show_progress=False)
    assert abs(result.rounds[0].problem.energy.channel.exponent - 2.2) < 0.05
    assert result.rounds[0].problem.motion.edges


def test_wetbed_compare_writes_table_json_and_chart(tmp_path, no_leftover_processes):
    scenario = tmp_path / "tiny.toml"
    scenario.write_text(to_toml(TINY))
    res = wetbed("compare", scenario, "--seeds", "1", "--modes", "perfect,centralized", "--hil-rounds", "2",
                 "--out", "cmp", cwd=tmp_path, timeout=600)
    assert res.returncode == 0, res.stderr
    doc = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    schemes = doc["schemes"]
    assert set(schemes) == {"fixed", "visit-each", "sequential", "joint", "joint+hil", "exact", "uav"}
    assert "centralized" not in schemes["uav"]
    joint = schemes["joint"]
    assert joint["perfect"]["mission_s"]["mean"] < schemes["visit-each"]["perfect"]["mission_s"]["mean"]
    assert joint["centralized"]["mission_s"]["mean"] > joint["perfect"]["mission_s"]["mean"]
    assert schemes["uav"]["perfect"]["energy_j"]["mean"] > joint["perfect"]["energy_j"]["mean"]
    assert (tmp_path / "cmp" / "compare.png").read_bytes()[:4] == b"\x89PNG"
    assert "joint+hil" in res.stdout and "energy J" in res.stdout
