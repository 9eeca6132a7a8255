"""Obstacles everywhere they matter: scenario, planner, agents' floor, physics, log and figures."""

from __future__ import annotations

import functools
import json
import math

import numpy as np
import pytest
from conftest import small_scenario

from planner.plan import plan_from_json, plan_to_json
from planner.schemes import plan_scheme
from testbed.config.roster import floor_of, robot_starts
from testbed.config.scenario import ScenarioError, loads, scenario_from_dict, scenario_keys, to_toml

BOX = {"kind": "box", "center": [2.6, 2.9], "size_m": [2.0, 0.3], "yaw_deg": 0.0, "height_m": 0.8}
CYLINDER = {"kind": "cylinder", "center": [4.2, 1.2], "radius_m": 0.3}
TRIANGLE = {"kind": "polygon", "points": [[1.0, 3.8], [1.8, 4.6], [1.0, 4.6]]}


def walled(**tables) -> dict:
    """The small scenario with a wall between the start's corner and the far pair of harvesters."""
    data = small_scenario("walled", seed=1, noncooperative=2, **tables)
    data["obstacles"] = [dict(BOX), dict(CYLINDER), dict(TRIANGLE)]
    return data


def test_obstacles_load_as_bodies_and_write_back_as_tables():
    scenario = scenario_from_dict(walled())
    kinds = [b.kind for b in scenario.obstacle_bodies()]
    assert kinds == ["box", "cylinder", "polygon"]
    assert scenario.obstacles[0].height_m == 0.8 and scenario.obstacles[1].height_m == 1.0
    text = to_toml(walled())
    assert text.count("[[obstacles]]") == 3
    assert loads(text, "again.toml") == scenario


@pytest.mark.parametrize("change, key, expected", [
    ({"radius_m": 0.2}, "obstacles[0].radius_m", "no radius_m in a box"),
    ({"size_m": None}, "obstacles[0].size_m", "(a box needs it)"),
    ({"kind": "cone"}, "obstacles[0].kind", 'one of "box", "cylinder", "polygon"'),
    ({"center": [4.4, 2.9]}, "obstacles[0].center", "an obstacle inside the area"),
    ({"size_m": [2.0, -0.3]}, "obstacles[0].size_m", "positive numbers"),
    ({"colour": "red"}, "obstacles[0].colour", "a known key"),
])
def test_a_bad_obstacle_is_one_line_naming_its_key(change, key, expected):
    data = walled()
    data["obstacles"][0] = {k: v for k, v in {**BOX, **change}.items() if v is not None}
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(data, file="w.toml")
    assert info.value.key == key and expected in str(info.value)
    assert str(info.value).startswith(f"w.toml: {key}: expected") and "\n" not in str(info.value)


def test_a_concave_polygon_and_bodies_inside_obstacles_are_refused():
    data = walled()
    data["obstacles"][2] = {"kind": "polygon", "points": [[1, 3.8], [2, 3.8], [1.5, 4.0], [1.5, 4.6]]}
    with pytest.raises(ScenarioError, match=r"obstacles\[2\].points: expected a convex polygon"):
        scenario_from_dict(data)
    data = walled()
    data["obstacles"].append({"kind": "cylinder", "center": [0.6, 0.6], "radius_m": 0.2})
    with pytest.raises(ScenarioError, match=r"wet_robot.start: expected .* from obstacles\[3\]"):
        scenario_from_dict(data)
    data = walled()
    data["obstacles"].append({"kind": "box", "center": [1.6, 2.1], "size_m": [0.3, 0.3]})
    with pytest.raises(ScenarioError, match=r"harvesters.positions\[0\]: expected .* from obstacles\[3\]"):
        scenario_from_dict(data)
    data = walled()
    data["obstacles"] = {"kind": "box"}
    with pytest.raises(ScenarioError, match=r"obstacles: expected an array of tables"):
        scenario_from_dict(data)


def test_obstacle_keys_are_listed_for_the_documentation():
    keys = {k.key: k for k in scenario_keys()}
    assert {"obstacles[].kind", "obstacles[].center", "obstacles[].points", "obstacles[].height_m"} <= set(keys)
    assert keys["obstacles[].height_m"].default == 1.0 and keys["obstacles[].kind"].unit == "-"


def test_the_plan_routes_round_obstacles_and_carries_its_paths(plan_validator):
    scenario = scenario_from_dict(walled())
    problem = scenario.problem()
    plan = plan_scheme("joint", problem)
    fm = problem.floor_map()
    assert len(plan.paths) == len(plan.anchors) + 1
    for leg, (a, b) in zip(plan.paths, zip(np.vstack([plan.start, plan.anchors]),
                                           np.vstack([plan.anchors, plan.start]), strict=True), strict=True):
        pts = np.asarray(leg)
        assert np.allclose(pts[0], a) and np.allclose(pts[-1], b)
        assert fm.clear(pts[:-1], pts[1:]).all()
    # Every anchor keeps the robot's radius plus the wall clearance from every obstacle.
    margin = problem.robot_radius_m + problem.wall_clearance_m
    assert min(float(ob.distance(plan.anchors).min()) for ob in problem.obstacles) >= margin - 1e-9
    # Legs are priced by path length, not by the straight line.
    lengths = [sum(math.dist(p, q) for p, q in zip(leg[:-1], leg[1:], strict=True)) for leg in plan.paths]
    np.testing.assert_allclose(plan.legs_s, np.array(lengths) / problem.motion.velocity_mps, rtol=1e-9)
    doc = plan_to_json(plan)
    plan_validator.validate(doc)
    back = plan_from_json(json.loads(json.dumps(doc)), beams=3)
    assert back.paths == plan.paths


@pytest.mark.parametrize("scheme", ["joint", "sequential", "visit-each", "exact", "uav"])
def test_every_scheme_routes_round_the_obstacles_and_prices_its_paths(scheme):
    problem = scenario_from_dict(walled()).problem()
    plan = plan_scheme(scheme, problem)
    fm = problem.floor_map()
    stops = np.vstack([plan.start, plan.anchors, plan.start])
    assert len(plan.paths) == len(stops) - 1
    margin = problem.robot_radius_m + problem.wall_clearance_m
    for leg, a, b in zip(plan.paths, stops[:-1], stops[1:], strict=True):
        pts = np.asarray(leg)
        assert np.allclose(pts[0], a) and np.allclose(pts[-1], b)
        assert fm.clear(pts[:-1], pts[1:]).all()
    if len(plan.anchors):
        assert min(float(ob.distance(plan.anchors).min()) for ob in problem.obstacles) >= margin - 1e-9
    lengths = np.array([sum(math.dist(p, q) for p, q in zip(leg[:-1], leg[1:], strict=True)) for leg in plan.paths])
    # Each leg takes its path's length at the scheme's speed, never the straight line's.
    np.testing.assert_allclose(plan.legs_s, lengths / plan.velocity_mps, rtol=1e-6)
    # A leg whose straight line an obstacle blocks goes round it; visiting every harvester must.
    blocked = ~fm.clear(stops[:-1], stops[1:])
    straight = np.linalg.norm(np.diff(stops, axis=0), axis=1)
    assert np.all(lengths[blocked] > straight[blocked] + 1e-6)
    assert blocked.any() or scheme != "visit-each"


def test_a_wall_across_the_floor_makes_the_planned_mission_longer():
    open_floor = scenario_from_dict(small_scenario("open", seed=1, noncooperative=0))
    walled_floor = scenario_from_dict(walled())
    free, blocked = (plan_scheme("joint", s.problem()) for s in (open_floor, walled_floor))
    # Around the wall, or charging from where it does not stand in the way: either way it costs.
    assert blocked.total_s > free.total_s


def test_agents_know_the_obstacles_and_robots_start_off_them():
    scenario = scenario_from_dict(walled())
    floor = floor_of(scenario)
    assert len(floor.polygons) == 2 and len(floor.obstacles) == 4 + 1  # four harvesters and the cylinder
    starts = robot_starts(scenario, seed=3)
    for _, (x, y, _) in starts.items():
        assert min(float(b.distance(np.array([[x, y]]))[0]) for b in scenario.obstacle_bodies()) > 0.18


def test_a_robot_driven_into_an_obstacle_collides_with_it_in_physics():
    from agents.interface import Command
    from testbed.sim.world import World

    scenario = scenario_from_dict(walled())
    with World(scenario, {"wet0": (2.6, 2.3, math.pi / 2)}) as world:
        start = world.clearance_m()
        assert start == pytest.approx(2.9 - 0.15 - 2.3 - 0.18, abs=0.01)  # the box's near face
        world.set_command("wet0", Command(0.2, 0.0))
        for _ in range(int(5.0 * world.physics_hz)):
            world.step()
        assert world.collisions["wet_robot"] >= 1
        assert any("obstacle0" in pair for _, *pair in world.collision_log)
        assert world.pose("wet0")[1] < 2.9 - 0.15 - 0.17  # it stopped at the face


@pytest.mark.e2e
def test_a_centralized_round_on_the_walled_floor_completes_clear_of_the_obstacles(tmp_path, report_validator):
    from testbed.log.reader import read_log
    from testbed.viz.figures import plot_replay

    scenario = scenario_from_dict(walled())
    plan = plan_scheme("joint", scenario.problem())
    log = tmp_path / "walled.mcap"
    from testbed.experiments.round import execute_round
    record = execute_round(scenario, plan, mode="centralized", seed=1, log_path=str(log), show_progress=False)
    assert record.completed and all(record.satisfied)
    assert record.collisions["wet_robot"] == 0
    recorded = read_log(log)
    scene = {e["id"]: e for e in recorded.topic("/scene")[0][1]["entities"]}
    assert len(scene["obstacles"]["cubes"]) == 1 and len(scene["obstacles"]["cylinders"]) == 1
    assert len(scene["obstacles"]["triangles"]) == 1
    assert len(scene["obstacles"]["triangles"][0]["points"]) == 3 * (2 + 2 * 3)  # top, bottom, 3 sides
    truth = recorded.poses("wet0")[:, 1:3]
    for body in scenario.obstacle_bodies():
        assert body.distance(truth).min() > 0.18 - 0.01
    out = plot_replay(recorded, {"plan": plan_to_json(plan), "mission_s": record.mission_s, "completed": True},
                      tmp_path / "walled.png", area_m=scenario.area.size_m, harvesters=scenario.harvester_array(),
                      obstacles=scenario.obstacle_bodies())
    assert out.stat().st_size > 10_000


def test_paper20_is_unchanged_by_the_obstacle_machinery(paper20):
    problem = paper20.problem()
    assert problem.obstacles == () and problem.motion.floor is None
    assert plan_scheme("joint", problem).paths == ()


@functools.cache
def small_warehouse():
    """A warehouse of the generator's, small enough for the test suite: two shelf rows, 8 harvesters."""
    from testbed.config.layouts import generate

    return loads(generate("warehouse", 8, noncooperative=2, size_m=(10.0, 8.6), seed=3), "<warehouse>")


@pytest.mark.e2e
@pytest.mark.parametrize("mode", ["centralized", "distributed"])
def test_a_warehouse_round_completes_with_every_harvester_and_no_wet_collision(mode, tmp_path):
    from testbed.experiments.round import execute_round

    scenario = small_warehouse()
    assert len(scenario.obstacles) >= 2
    plan = plan_scheme("joint", scenario.problem())
    assert plan.paths and any(len(leg) > 2 for leg in plan.paths)  # some leg goes round a shelf
    record = execute_round(scenario, plan, mode=mode, seed=2, log_path=str(tmp_path / "w.mcap"), show_progress=False)
    assert record.completed, record.fault
    assert all(record.satisfied)
    assert record.collisions["wet_robot"] == 0


def test_a_plan_file_without_paths_is_refused_on_a_floor_with_obstacles():
    from planner.errors import BadInputError

    scenario = scenario_from_dict(walled())
    doc = plan_to_json(plan_scheme("joint", scenario.problem()))
    del doc["paths"]
    with pytest.raises(BadInputError, match="needs paths"):
        scenario.plan_from_json(doc)


def test_a_plug_in_plan_without_paths_gets_the_floors(tmp_path):
    from planner.plan import make_plan

    scenario = scenario_from_dict(walled())
    scheme = tmp_path / "straight.py"
    scheme.write_text("import dataclasses\nfrom planner import plan_scheme\n\n"
                      "def plan(problem, *, seed):\n"
                      "    return dataclasses.replace(plan_scheme('joint', problem, seed=seed), paths=())\n")
    plan = plan_scheme(f"{scheme}:plan", scenario.problem())
    assert plan.paths == make_plan(scenario.problem(), "x", plan.anchors, plan.dwell_s).paths
