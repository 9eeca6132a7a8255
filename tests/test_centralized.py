"""The centralized testbed end to end: real PyBullet, real MCAP log, the contract's report."""

import json
import math
import time

import numpy as np
import pytest
from conftest import small_scenario, wetbed

from agents.interface import Command
from planner.models import harvested_power_w, received_power_w
from planner.plan import plan_to_json
from planner.schemes import plan_scheme
from testbed.config.scenario import scenario_from_dict, to_toml
from testbed.log.reader import read_log
from testbed.log.report import report
from testbed.runners.centralized import CentralizedRound, run_centralized
from testbed.sim.world import beam_half_width_rad

SMALL = small_scenario("small-testbed", seed=3)


@pytest.fixture(scope="module")
def small():
    return scenario_from_dict(SMALL, file="small-testbed.toml")


@pytest.fixture(scope="module")
def plan(small):
    return plan_scheme("joint", small.problem())


@pytest.fixture(scope="module")
def round_one(small, plan, tmp_path_factory):
    log = tmp_path_factory.mktemp("run") / "round.mcap"
    record = run_centralized(small, plan, seed=small.seed, log_path=str(log))
    return record, log


def test_round_completes_with_every_harvester_charged_and_no_wet_collision(round_one, plan, report_validator):
    record, _ = round_one
    doc = report("small-testbed", "centralized", 3, [record])
    report_validator.validate(doc)
    entry = doc["rounds"][0]
    assert entry["completed"] and entry["fault"] is None
    assert all(entry["satisfied"]), entry["energy_j"]
    assert entry["collisions"]["wet_robot"] == 0
    # Turning, accelerating and avoiding cost time the straight-line plan does not have.
    assert entry["mission_s"] > plan.total_s
    assert entry["motion_s"] > plan.motion_s
    # The robot dwells the planned seconds, give or take a control period per dwell.
    dwells = int((plan.dwell_s > 0).sum())
    assert plan.charging_s <= entry["charging_s"] <= plan.charging_s + 0.11 * dwells
    assert len(entry["legs"]) == len(plan.anchors) + 1
    # Motion is the legs and, at a stop, the turns between beams and any evasion out of a dwell.
    at_stops = sum(b.t_s - a.t_s for a, b in zip(record.events, record.events[1:], strict=False)
                   if a.kind == "dwell_end" and b.kind == "dwell_start")
    assert math.isclose(sum(leg["measured_s"] for leg in entry["legs"]) + at_stops, entry["motion_s"], abs_tol=0.5)


def test_log_has_the_contract_topics_at_their_rates(round_one, plan):
    _, path = round_one
    log = read_log(path)
    assert not log.truncated
    for topic in ("/truth/wet0/pose", "/truth/nc0/pose", "/truth/nc1/pose", "/robots/wet0/cmd_vel",
                  "/harvesters/energy", "/harvesters/power", "/plan", "/round", "/events", "/scene"):
        assert log.topic(topic), topic
    assert log.robot_ids() == ["nc0", "nc1", "wet0"]
    poses = log.poses("wet0")
    assert np.median(np.diff(poses[:, 0])) <= 1 / 30 + 1e-9
    power_t = [t for t, _ in log.topic("/harvesters/power")]
    assert np.max(np.diff(power_t)) <= 0.1 + 1e-9
    energy_t = [t for t, _ in log.topic("/harvesters/energy")]
    assert np.max(np.diff(energy_t)) <= 1.0 + 1e-9
    assert log.topic("/plan")[0][1] == plan_to_json(plan)
    kinds = [m["event"] for _, m in log.topic("/round")]
    assert kinds[0] == "start" and kinds[-1] == "end"
    assert kinds.count("dwell_start") == kinds.count("dwell_end")  # each dwell ends, if cut short as "interrupted"
    finished = [m for _, m in log.topic("/round") if m["event"] == "dwell_end" and m["detail"] != "interrupted"]
    assert len(finished) == int((plan.dwell_s > 0).sum())
    assert "scenario" in log.metadata and "run" in log.metadata


def test_energy_agrees_with_an_integration_of_the_logged_truth_poses(round_one, small):
    record, path = round_one
    poses = read_log(path).poses("wet0")
    energy = small.world_energy()
    h = small.harvester_array()
    d = np.linalg.norm(h[None, :, :] - poses[:, None, 1:3], axis=-1)
    bearing = np.arctan2(h[None, :, 1] - poses[:, None, 2], h[None, :, 0] - poses[:, None, 1])
    off = np.abs((bearing - poses[:, None, 3] + np.pi) % (2 * np.pi) - np.pi)
    p_dc = harvested_power_w(energy.curve, received_power_w(energy.power_w, energy.channel, d))
    p_dc = np.where(off <= beam_half_width_rad(energy), p_dc, 0.0)
    integrated = np.trapezoid(p_dc, poses[:, 0], axis=0)
    assert np.allclose(integrated, record.energy_j, rtol=0.03), (integrated, record.energy_j)


def test_same_seed_same_report(small, plan, round_one):
    record, _ = round_one
    again = run_centralized(small, plan, seed=small.seed, log_path=None)

    def strip(r):
        entry = report("s", "centralized", 3, [r])["rounds"][0]
        return {k: v for k, v in entry.items() if k not in ("wall_s", "realtime_factor", "log")}
    assert strip(again) == strip(record)


def test_a_round_ticked_by_hand_with_a_robots_own_commands_is_the_same_round(small, plan, round_one):
    # The tick API a learning environment drives: nc0 commanded from outside, by its own agent on what
    # the round shows it, gives the round run_centralized runs.
    record, _ = round_one
    with CentralizedRound(small, plan, seed=small.seed) as by_hand:
        while True:
            seen = by_hand.observe()
            assert by_hand.observe() is seen  # the same instant until the tick is taken
            command = by_hand.agents["nc0"].step(seen["nc0"], by_hand.time_s)
            if (done := by_hand.tick({"nc0": command})) is not None:
                break

    def strip(r):
        entry = report("s", "centralized", 3, [r])["rounds"][0]
        return {k: v for k, v in entry.items() if k not in ("wall_s", "realtime_factor", "log")}
    assert strip(done) == strip(record)


def test_a_robot_commanded_to_stand_stays_where_it_is(small, plan):
    with CentralizedRound(small, plan, seed=small.seed) as round_:
        start = round_.physics.world.pose("nc1")
        for _ in range(30):
            assert round_.tick({"nc1": Command(0.0, 0.0)}) is None
        x, y, _ = round_.physics.world.pose("nc1")
        assert math.hypot(x - start[0], y - start[1]) < 0.02
        assert round_.time_s == pytest.approx(30 / small.testbed.control_hz)


def test_a_round_past_its_time_limit_is_a_fault_with_a_readable_log(small, plan, tmp_path):
    short = scenario_from_dict({**SMALL, "testbed": {"max_round_s": 5.0}}, file="short.toml")
    log = tmp_path / "short.mcap"
    record = run_centralized(short, plan, seed=3, log_path=str(log))
    assert not record.completed and "max_round_s" in record.fault
    kinds = [m["event"] for _, m in read_log(log).topic("/round")]
    assert kinds[-1] == "fault"


def test_wetbed_run_centralized_writes_report_log_and_figure(tmp_path, report_validator, no_leftover_processes):
    scenario = tmp_path / "small.toml"
    scenario.write_text(to_toml(SMALL))
    res = wetbed("run", str(scenario), "--mode", "centralized", "--report", "report.json", "--log", "run.mcap",
              cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "planned s" in res.stdout and "measured s" in res.stdout and "mission" in res.stdout
    doc = json.loads((tmp_path / "report.json").read_text())
    report_validator.validate(doc)
    assert doc["mode"] == "centralized" and doc["seed"] == 3 and doc["rounds"][0]["log"] == "run.mcap"
    assert (tmp_path / "run.png").read_bytes()[:4] == b"\x89PNG"


def test_wetbed_run_fault_exits_1_and_still_writes_the_report(tmp_path, no_leftover_processes):
    scenario = tmp_path / "short.toml"
    scenario.write_text(to_toml({**SMALL, "testbed": {"max_round_s": 3.0}}))
    res = wetbed("run", str(scenario), "--mode", "centralized", "--report", "r.json", cwd=tmp_path)
    assert res.returncode == 1
    assert "max_round_s" in res.stderr
    assert json.loads((tmp_path / "r.json").read_text())["rounds"][0]["completed"] is False


@pytest.mark.parametrize("hz", [60, 100, 240])
def test_log_sampling_keeps_the_contract_rates_at_any_physics_rate(small, plan, hz):
    from testbed.sim.physics_round import PhysicsRound

    physics = PhysicsRound(small, plan, seed=3, physics_hz=hz)
    try:
        pose, power, energy = physics._pose_every, physics._power_every, physics._energy_every
        assert hz / pose >= 30 and hz / power >= 10 and hz / energy >= 1
        assert power % pose == 0 and energy % pose == 0
    finally:
        physics.close()


def test_wall_time_counts_from_the_rounds_start_not_the_set_up(small, plan):
    from testbed.sim.physics_round import PhysicsRound

    physics = PhysicsRound(small, plan, seed=3)
    try:
        # The set-up time the round's wall time must leave out (a distributed round waits here for
        # every process to come up): this sleep is the behaviour under test, not a wait for something.
        time.sleep(0.5)
        physics.start_clock()
        for _ in range(24):
            physics.step()
        record = physics.finish(False, "stopped by the test")
    finally:
        physics.close()
    assert record.sim_s == pytest.approx(0.1)
    assert record.wall_s < 0.5
