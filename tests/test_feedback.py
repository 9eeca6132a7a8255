"""Harvester feedback and closed-loop charging: reports (quantised, lost, late), the WET agent's use
of them, and a round that closed-loop charging satisfies where open-loop leaves a harvester short."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import small_scenario, wetbed

from agents.interface import Floor, Observation, Report
from agents.wet import Dwell, ReplanRequest, Stop, WetAgent, dwell_roles
from planner.schemes import plan_scheme
from testbed.config.scenario import Feedback, scenario_from_dict, to_toml
from testbed.log.reader import read_log
from testbed.log.replay import record_from_log
from testbed.log.report import round_report
from testbed.runners.centralized import run_centralized
from testbed.runners.replanner import MAX_BOOST, Replanner, yield_ratio
from testbed.sim.feedback import Reporter, quantise_down

REQ = 0.02


def test_reports_are_quantised_down_and_a_full_harvester_never_reads_short():
    step = 2 * REQ / 256
    assert quantise_down(REQ, REQ, 8) == pytest.approx(REQ)
    assert quantise_down(REQ - 1e-6, REQ, 8) == pytest.approx(REQ - step)
    assert quantise_down(5 * REQ, REQ, 8) == pytest.approx(2 * REQ - step)  # the top level
    assert quantise_down(0.75 * REQ, REQ, 1) == 0.0 and quantise_down(1.5 * REQ, REQ, 1) == pytest.approx(REQ)


def run_reporter(config: Feedback, seed: int, seconds: float = 200.0, dt: float = 1 / 240):
    """Every arrival of a reporter over 3 harvesters whose energies rise linearly: (arrival, report)."""
    reporter = Reporter(config, REQ, 3, seed)
    got = []
    for n in range(int(seconds / dt)):
        t = n * dt
        reporter.read(t, np.array([1e-4, 2e-4, 3e-4]) * t)
        got += [(t, r) for r in reporter.arrived(t)]
    return reporter, got


def test_reports_arrive_with_their_period_loss_and_latency():
    config = Feedback(period_s=1.0, bits=12, drop_probability=0.2, latency_ms=50.0)
    reporter, got = run_reporter(config, seed=4)
    # About one reading a second per harvester, a fifth of them lost.
    assert len(got) + reporter.lost == pytest.approx(600, abs=4)
    assert reporter.lost / 600 == pytest.approx(0.2, abs=0.06)
    # Each arrives 50 ms after its reading (to the step), carrying the energy at the reading, quantised.
    lag = np.array([t - r.stamp_s for t, r in got])
    assert lag.min() >= 0.05 - 1e-9 and lag.max() <= 0.05 + 1 / 240 + 1e-9
    for _, r in got:
        truth = (r.harvester + 1) * 1e-4 * r.stamp_s
        assert truth - 2 * REQ / 4096 <= r.energy_j <= truth + 1e-12 or r.energy_j == pytest.approx(2 * REQ - 2 * REQ / 4096)
    stamps = [r.stamp_s for _, r in got if r.harvester == 0]
    assert np.diff(stamps).min() >= 1.0 - 1 / 240 - 1e-9  # never two readings of one harvester within a period
    # The same seed, the same reports; another seed, other phases and losses.
    assert [(t, r) for t, r in run_reporter(config, seed=4)[1]] == got
    assert [r for _, r in run_reporter(config, seed=5)[1]] != [r for _, r in got]


def test_dwell_roles_name_whom_a_dwell_serves_and_finishes():
    # Harvester 0 charged at stops 0 and 1, harvester 1 only at stop 1's second beam, 2 by a trickle.
    c = np.zeros((3, 2, 2))
    c[0, 0, 0], c[0, 1, 0], c[1, 1, 1], c[2, 0, 0] = 0.012, 0.009, 0.02, 0.001
    roles = dwell_roles(c, REQ)
    assert roles == [[((0,), ())], [((0,), (0,)), ((1,), (1,))]]


def agent_at_stop(seconds: float = 5.0) -> WetAgent:
    stop = Stop((1.0, 1.0), (Dwell(0, 0.0, seconds, serves=(0,), finishes=(0,)),))
    return WetAgent([stop], (0.5, 0.5), Floor((5.0, 5.0)), charging="closed-loop", requirement_j=(REQ,))


def tick(agent: WetAgent, t: float, reports: tuple[Report, ...] = ()) -> None:
    agent.step(Observation((1.0, 1.0), 0.0, (0.0, 0.0), reports=reports), t)


def kinds(agent: WetAgent) -> list[tuple[str, str]]:
    return [(e.kind, e.detail) for e in agent.drain_events()]


def test_a_closed_loop_dwell_ends_when_its_harvesters_report_full():
    agent = agent_at_stop()
    tick(agent, 0.0)
    assert kinds(agent) == [("arrive", ""), ("dwell_start", "beam 0")]
    tick(agent, 1.0, (Report(0, REQ * 0.5, 0.9),))
    assert kinds(agent) == []
    tick(agent, 2.0, (Report(0, REQ, 1.9),))
    assert kinds(agent) == [("dwell_end", "interrupted")]


def test_a_closed_loop_dwell_is_held_while_the_harvester_it_finishes_reports_short():
    agent = agent_at_stop(seconds=2.0)
    tick(agent, 0.0, (Report(0, 0.1 * REQ, 0.0),))
    kinds(agent)
    tick(agent, 3.0)  # past its 2 s: still short, held
    assert kinds(agent) == []
    tick(agent, 13.9)  # the cap: 2 s planned, as many again and 10 s more
    assert kinds(agent) == []
    tick(agent, 14.1)
    assert kinds(agent) == [("dwell_end", "beam 0")]


def test_an_open_loop_dwell_ignores_reports():
    stop = Stop((1.0, 1.0), (Dwell(0, 0.0, 2.0, serves=(0,), finishes=(0,)),))
    agent = WetAgent([stop], (0.5, 0.5), Floor((5.0, 5.0)))
    tick(agent, 0.0, (Report(0, REQ, 0.0),))
    tick(agent, 1.0, (Report(0, REQ, 0.9),))
    assert [k for k, _ in kinds(agent)] == ["arrive", "dwell_start"]
    tick(agent, 2.1)
    assert kinds(agent) == [("dwell_end", "beam 0")]


def test_the_yield_shown_is_what_the_short_received_over_what_was_predicted_for_them():
    predicted = np.array([0.02, 0.02, 0.01, 0.0])
    before = np.array([0.0, 0.0, 0.004, 0.0])
    reported = np.array([0.005, 0.03, 0.006, 0.0])  # harvester 1 is full: its yield says nothing
    short = reported < REQ
    assert yield_ratio(predicted, before, reported, short) == pytest.approx((0.005 + 0.002) / 0.03)
    # Bounded: never more than the planner believes, never planning past MAX_BOOST times the need.
    assert yield_ratio(predicted, before, predicted * 3, short) == 1.0
    assert yield_ratio(predicted, before, before, short) == pytest.approx(1 / MAX_BOOST)
    assert yield_ratio(predicted, before, reported, np.array([False, False, False, True])) == 1.0


def test_a_replan_asks_for_the_missing_over_the_yield_shown_and_a_second_robot_is_sent_home(weak_world):
    scenario = scenario_from_dict(dict(weak_world, wet_robot={"starts": [[0.5, 0.5], [4.5, 0.5]]}))
    plan = plan_scheme("joint", scenario.problem(), seed=1)
    replanner = Replanner(scenario, plan, seed=1)
    # A quarter of what the plan predicted reached every harvester.
    reported = tuple(plan.energy_j / 4)
    got = replanner.answer(ReplanRequest((2.5, 2.5), reported), "wet1")
    missing = REQ - np.array(reported)
    assert got.yield_ratio == pytest.approx(0.25, rel=1e-6)
    assert got.need_j == pytest.approx(missing / 0.25)
    assert got.plan is not None and np.all(got.plan.energy_j >= got.need_j - 1e-9)
    assert replanner.robot == "wet1" and replanner.count == 1
    assert replanner.answer(ReplanRequest((1.0, 1.0), reported), "wet0").plan is None
    # The next re-plan judges the yield against the new plan's prediction, from the reports then.
    # Only harvester 0 still short, with half of what it missed received.
    later = np.full(len(reported), REQ)
    later[0] = reported[0] + missing[0] / 2
    again = replanner.answer(ReplanRequest((2.0, 2.0), tuple(later)), "wet1")
    assert again.yield_ratio == pytest.approx(max(missing[0] / 2 / got.plan.energy_j[0], 1 / MAX_BOOST))
    assert again.plan is not None and replanner.count == 2
    assert np.nonzero(again.need_j)[0].tolist() == [0]
    # All full: no plan.
    assert replanner.answer(ReplanRequest((2.0, 2.0), (REQ,) * len(reported)), "wet1").plan is None


@pytest.fixture(scope="module")
def weak_world():
    """The small scenario where the world's harvesters yield a quarter of what the planner believes."""
    data = small_scenario("weak", noncooperative=0, world={"harvester_model": {"p_max_w": 1.2e-3}})
    return data


@pytest.mark.e2e
def test_closed_loop_satisfies_the_harvesters_open_loop_leaves_short(weak_world, tmp_path):
    open_loop = scenario_from_dict(weak_world)
    plan = plan_scheme("joint", open_loop.problem(), seed=1)
    opened = run_centralized(open_loop, plan, seed=1, log_path=str(tmp_path / "open.mcap"))
    assert opened.completed and not all(opened.satisfied)
    closed_data = dict(weak_world, wet_robot=dict(weak_world["wet_robot"], charging="closed-loop"))
    closed = scenario_from_dict(closed_data)
    log = tmp_path / "closed.mcap"
    record = run_centralized(closed, plan, seed=1, log_path=str(log))
    assert record.completed and all(record.satisfied), record.energy_j
    assert record.replans is not None and record.replans >= 1
    # The log has every plan the round drove, the reports as they arrived, and the same report again.
    read = read_log(log)
    plans = read.topic("/plan")
    assert len(plans) == record.replans + 1
    assert all("end" in data for _, data in plans[1:])
    said = [m["message"] for _, m in read.topic("/events") if "re-plan" in m["message"]]
    assert len(said) == record.replans and "yield shown" in said[0]
    reports = read.topic("/harvesters/report")
    lags = [t - data["stamp_s"] for t, data in reports]
    assert reports and min(lags) >= 0.05 - 1e-6 and max(lags) <= 0.05 + 0.1
    assert round_report(record_from_log(read))["replans"] == record.replans
    # The legs are the first plan's; the way home after a re-plan is none of them.
    assert len(round_report(record)["legs"]) <= len(plan.anchors)
    assert "replans" not in round_report(opened)


@pytest.mark.process
def test_closed_loop_in_distributed_mode_hears_reports_on_zenoh_and_replans_through_the_orchestrator(
        weak_world, tmp_path, report_validator, no_leftover_processes):
    data = dict(weak_world, wet_robot=dict(weak_world["wet_robot"], charging="closed-loop"))
    scenario = tmp_path / "weak.toml"
    scenario.write_text(to_toml(data))
    log, out = tmp_path / "weak.mcap", tmp_path / "report.json"
    done = wetbed("run", scenario, "--mode", "distributed", "--log", log, "--report", out)
    assert done.returncode == 0, done.stderr
    report = json.loads(out.read_text())
    report_validator.validate(report)
    entry = report["rounds"][0]
    assert entry["completed"] and all(entry["satisfied"]), entry["energy_j"]
    assert entry["replans"] >= 1
    read = read_log(log)
    assert len(read.topic("/plan")) == entry["replans"] + 1
    reports = read.topic("/harvesters/report")
    assert {m["harvester"] for _, m in reports} == set(range(4))
    assert all(t - m["stamp_s"] >= 0.05 - 1e-6 for t, m in reports)
