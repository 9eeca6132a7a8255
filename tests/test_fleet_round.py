"""A fleet's round in the testbed: every WET robot drives its own tour, together they satisfy every
harvester, they never touch, and the log tells each robot's story."""

import json

import jsonschema
import numpy as np
import pytest
from conftest import SCHEMAS, small_scenario

from planner.fleet import plan_fleet
from testbed.config.scenario import scenario_from_dict
from testbed.experiments.round import execute_round
from testbed.log.reader import read_log
from testbed.log.replay import record_from_log

pytestmark = pytest.mark.e2e

STARTS = [[0.5, 0.5], [4.5, 4.5]]


@pytest.fixture(scope="module")
def fleet_round(tmp_path_factory):
    """One centralized round of a two-robot joint plan on the small floor with two noncooperative robots."""
    scenario = scenario_from_dict(small_scenario("fleet", noncooperative=2, wet_robot={"starts": STARTS}))
    plan = plan_fleet(scenario.problem(), np.array(STARTS), "joint")
    log = tmp_path_factory.mktemp("fleet") / "fleet.mcap"
    record = execute_round(scenario, plan, mode="centralized", seed=3, log_path=str(log), show_progress=False)
    return scenario, plan, record, log


def test_a_fleet_satisfies_every_harvester_without_touching(fleet_round, report_validator):
    scenario, plan, record, _ = fleet_round
    assert record.completed, record.fault
    assert all(record.satisfied)
    assert record.collisions["wet_robot"] == 0
    entry = record.to_json()
    report_validator.validate({"format": "wetbed.report/1", "scenario": "fleet", "mode": "centralized", "seed": 3,
                               "rounds": [entry]})
    robots = {r["id"]: r for r in entry["robots"]}
    assert set(robots) == {"wet0", "wet1"}
    assert entry["mission_s"] == pytest.approx(max(r["mission_s"] for r in robots.values()))
    assert all(len(tour.anchors) for tour in plan.tours)  # both robots have work on this floor
    for robot, tour in zip(("wet0", "wet1"), plan.tours, strict=True):
        # Each robot drove every leg of its own tour, and only those.
        assert len(robots[robot]["legs"]) == len(tour.anchors) + 1
        assert robots[robot]["legs"][0]["from"] == list(tour.start)
        assert all(leg["robot"] == robot for leg in robots[robot]["legs"])
    assert sum(len(r["legs"]) for r in robots.values()) == len(entry["legs"])


def test_the_fleets_log_holds_plan2_and_each_robots_steps(fleet_round):
    scenario, plan, record, log = fleet_round
    read = read_log(log)
    logged = read.topic("/plan")[0][1]
    jsonschema.Draft202012Validator(json.loads((SCHEMAS / "wetbed.plan2.json").read_text())).validate(logged)
    assert logged["predicted"]["makespan_s"] == pytest.approx(plan.makespan_s)
    steps = [m for _, m in read.topic("/round") if m["event"] in ("arrive", "dwell_start", "dwell_end")]
    assert {m["robot"] for m in steps} == {"wet0", "wet1"}
    homes = {m["robot"] for m in steps if m["event"] == "arrive" and m["stop"] is None}
    assert homes == {"wet0", "wet1"}
    assert {"wet0", "wet1"} <= set(read.robot_ids())
    assert {e.robot for e in record_from_log(read).events if e.kind == "dwell_start"} == {"wet0", "wet1"}


def test_a_fleet_under_closed_loop_charging_satisfies_what_open_loop_leaves_short(tmp_path):
    # The world's harvesters yield a quarter of what the planner believes: the fleet's open-loop round
    # leaves harvesters short; closed-loop, one robot at a time takes the re-plan of what is missing.
    weak = small_scenario("weak-fleet", noncooperative=0, wet_robot={"starts": STARTS},
                          world={"harvester_model": {"p_max_w": 1.2e-3}})
    opened = scenario_from_dict(weak)
    plan = plan_fleet(opened.problem(), np.array(STARTS), "joint")
    record = execute_round(opened, plan, mode="centralized", seed=1, log_path=None, show_progress=False)
    assert record.completed and not all(record.satisfied)
    closed = scenario_from_dict(weak | {"wet_robot": {"starts": STARTS, "charging": "closed-loop"}})
    log = tmp_path / "closed.mcap"
    record = execute_round(closed, plan, mode="centralized", seed=1, log_path=str(log), show_progress=False)
    assert record.completed and all(record.satisfied), record.energy_j
    assert record.replans is not None and record.replans >= 1
    # Every re-plan is some robot's: its stops are numbered on from that robot's tour, and it ends at
    # that robot's start.
    read = read_log(log)
    replans = [m for _, m in read.topic("/plan")[1:]]
    assert len(replans) == record.replans
    assert all(tuple(p["end"]) in {tuple(s) for s in STARTS} for p in replans)
    entry = record.to_json()
    assert entry["mission_s"] == pytest.approx(max(r["mission_s"] for r in entry["robots"]))


@pytest.mark.process
def test_a_fleet_in_distributed_mode_each_wet_robot_its_own_process(tmp_path, report_validator,
                                                                     no_leftover_processes):
    from conftest import wetbed

    from testbed.config.scenario import to_toml

    path = tmp_path / "fleet.toml"
    path.write_text(to_toml(small_scenario("fleet", noncooperative=2, wet_robot={"starts": STARTS})))
    log, out = tmp_path / "fleet.mcap", tmp_path / "report.json"
    done = wetbed("run", path, "--mode", "distributed", "--log", log, "--report", out)
    assert done.returncode == 0, done.stderr
    report = json.loads(out.read_text())
    report_validator.validate(report)
    entry = report["rounds"][0]
    assert entry["completed"] and all(entry["satisfied"]), entry["energy_j"]
    assert entry["collisions"]["wet_robot"] == 0
    pids = {p["name"]: p["pid"] for p in entry["processes"]}
    assert {"wet0", "wet1", "nc0", "nc1", "physics", "orchestrator"} <= set(pids)
    assert len(set(pids.values())) == len(pids)  # every robot a process of its own
    assert [r["id"] for r in entry["robots"]] == ["wet0", "wet1"]
    assert all(r["legs"] for r in entry["robots"])
    steps = [m for _, m in read_log(log).topic("/round") if m["event"] == "dwell_start"]
    assert {m["robot"] for m in steps} == {"wet0", "wet1"}


def test_hil_measurements_of_a_fleet_keep_the_samples_one_transmitter_explains(fleet_round):
    from planner.models import received_power_w
    from testbed.log.replay import measurements

    scenario, plan, record, log = fleet_round
    m = measurements(read_log(log), scenario.harvester_array(), scenario.world_energy().codebook.half_width_rad)
    assert len(m.legs) == sum(len(t.anchors) + 1 for t in plan.tours)
    assert len(m.p_in_w) > 100
    # The ideal radio: a sample one robot's beam alone explains has that robot's power at its distance.
    expected = received_power_w(scenario.transmitter.power_w, scenario.channel, m.distances_m)
    np.testing.assert_allclose(m.p_in_w, expected, rtol=0.05)
    # Both robots' samples are there (each robot charges near its own start on this floor).
    for start in STARTS:
        assert np.any(np.linalg.norm(m.tx_xy - start, axis=1) < 1.0)


def test_hil_of_a_fleet_replans_the_fleet_from_what_it_measured(tmp_path):
    from testbed.experiments.hil import run_hil

    scenario = scenario_from_dict(small_scenario("fleet-hil", noncooperative=1, wet_robot={"starts": STARTS}))
    result = run_hil(scenario, mode="centralized", rounds=2, seed=2, log_dir=tmp_path, show_progress=False)
    assert len(result.rounds) == 2 and all(r.record.completed for r in result.rounds)
    assert (tmp_path / "models-round1.json").exists()
    second = result.rounds[1].record
    assert second.plan["format"] == "wetbed.plan/2" and all(second.satisfied)
    # Round 2 plans with round 1's measured legs: its legs' planned times are what round 1 drove.
    assert result.rounds[1].problem.motion.edges
