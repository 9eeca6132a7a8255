"""Scenario files: defaults, strict validation with one-line errors, and the planner's input."""

from __future__ import annotations

import copy
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from planner.models import Channel, Codebook, HarvesterCurve
from planner.problem import Problem, SearchBudget
from testbed.config.scenario import (
    REQUIRED,
    UNITLESS,
    SameAs,
    ScenarioError,
    free_space_pathloss_1m_db,
    load,
    loads,
    scenario_from_dict,
    scenario_keys,
    to_toml,
)

MINIMAL = """\
name = "mini"

[area]
size_m = [10.0, 8.0]

[wet_robot]
start = [0.5, 0.5]

[harvesters]
positions = [[1.0, 2.0], [1.3, 2.4], [5, 5], [9.0, 7.5]]
"""

BASE: dict[str, Any] = {
    "name": "mini",
    "area": {"size_m": [10.0, 8.0]},
    "wet_robot": {"start": [0.5, 0.5]},
    "harvesters": {"positions": [[1.0, 2.0], [1.3, 2.4], [5, 5], [9.0, 7.5]]},
}

DELETE = object()


def write(tmp_path: Path, text: str, name: str = "scen.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def changed(changes: dict[str, Any]) -> dict[str, Any]:
    """BASE with dotted keys set (or removed with DELETE)."""
    data = copy.deepcopy(BASE)
    for dotted, value in changes.items():
        *tables, key = dotted.split(".")
        table = data
        for t in tables:
            table = table.setdefault(t, {})
        if value is DELETE:
            del table[key]
        else:
            table[key] = value
    return data


def test_minimal_file_has_every_default(tmp_path: Path) -> None:
    path = write(tmp_path, MINIMAL)
    s = load(path)
    assert s.name == "mini" and s.seed == 1
    assert s.path == str(path) and s.text == MINIMAL
    assert s.area.size_m == (10.0, 8.0)
    assert s.wet_robot.start == (0.5, 0.5)
    assert (s.wet_robot.max_speed_mps, s.wet_robot.motion_power_w) == (0.2, 9.3)
    assert (s.transmitter.power_w, s.transmitter.frequency_hz) == (3.0, 915e6)
    assert s.transmitter.codebook == Codebook(((-65.0, 65.0), (55.0, 185.0), (175.0, 305.0)))
    assert s.channel.pathloss_1m_db == pytest.approx(31.6284, abs=1e-3)
    assert (s.channel.exponent, s.channel.rx_gain_dbi) == (1.73, 6.0)
    assert s.harvesters.requirement_j == 0.02
    assert s.harvesters.positions == ((1.0, 2.0), (1.3, 2.4), (5.0, 5.0), (9.0, 7.5))
    assert s.harvesters.model == HarvesterCurve(4.927e-3, 6.4e-5, 274.0, 0.29)
    n = s.noncooperative
    assert (n.count, n.max_speed_mps, n.behaviour) == (5, 0.2, "reciprocal")
    p = s.planner
    assert (p.beam_margin_deg, p.min_anchor_clearance_m, p.wall_clearance_m) == (5.0, 0.35, 0.3)
    assert p.dbscan_eps_m == (0.6, 1.0, 1.5, 2.2, 3.0) and p.grid_spacing_m == Problem.grid_spacing_m
    assert (p.search_kicks, p.search_moves_per_pass, p.time_limit_s) == (SearchBudget.kicks, SearchBudget.moves_per_pass, None)
    t = s.testbed
    assert (t.physics_hz, t.control_hz, t.arrival_tolerance_m, t.max_round_s, t.stall_s) == (240, 10, 0.1, 1800, 120)
    assert isinstance(t.physics_hz, int) and isinstance(t.max_round_s, float)
    u = s.uwb
    assert (u.rate_hz, u.sigma_m, u.outlier_probability, u.outlier_bias_m, u.dropout_probability) == (
        10, 0.10, 0.02, 0.5, 0.02)
    assert (s.clocks.offset_ms_max, s.clocks.drift_ppm_max, s.clocks.jitter_ms) == (50.0, 100.0, 2.0)
    assert (s.network.latency_ms, s.network.drop_probability) == (10.0, 0.01)
    assert s.world.channel is None and s.world.harvester_model is None
    assert (s.uav.speed_mps, s.uav.power_w) == (5.0, 100.0)
    hash(s)  # frozen all the way down


def test_pathloss_default_follows_frequency_unless_given() -> None:
    s = scenario_from_dict(changed({"transmitter.frequency_hz": 2.4e9}))
    assert s.channel.pathloss_1m_db == pytest.approx(32.4 + 20 * math.log10(2.4))
    assert free_space_pathloss_1m_db(1e9) == pytest.approx(32.4)
    s = scenario_from_dict(changed({"transmitter.frequency_hz": 2.4e9, "channel.pathloss_1m_db": 40}))
    assert s.channel.pathloss_1m_db == 40.0


def test_every_table_is_read() -> None:
    s = scenario_from_dict(changed({
        "seed": 7,
        "transmitter.beams_deg": [[0, 360]],
        "harvesters.model.tau": 300,
        "noncooperative.behaviour": "oblivious",
        "noncooperative.count": 0,
        "planner.time_limit_s": 2.5,
        "planner.dbscan_eps_m": [1, 2],
        "testbed.physics_hz": 120,
        "uwb.sigma_m": 0,
        "clocks.jitter_ms": 0.5,
        "network.drop_probability": 0.5,
        "uav.speed_mps": 8,
        "world.channel": {"exponent": 2.0},
        "world.harvester_model": {"p_max_w": 0.01},
    }))
    assert s.seed == 7 and s.transmitter.codebook.sectors_deg == ((0.0, 360.0),)
    assert s.harvesters.model.tau == 300.0 and s.noncooperative.behaviour == "oblivious"
    assert s.planner.time_limit_s == 2.5 and s.planner.dbscan_eps_m == (1.0, 2.0)
    assert s.testbed.physics_hz == 120 and s.uwb.sigma_m == 0.0 and s.clocks.jitter_ms == 0.5
    assert s.network.drop_probability == 0.5 and s.uav.speed_mps == 8.0
    # Partial [world] tables take the rest from the planner's models.
    assert s.world.channel == Channel(s.channel.pathloss_1m_db, 2.0, 6.0)
    assert s.world.harvester_model == HarvesterCurve(0.01, 6.4e-5, 300.0, 0.29)
    world = s.world_energy()
    assert world.channel.exponent == 2.0 and world.curve.p_max_w == 0.01
    assert s.problem().energy.channel.exponent == 1.73


def test_world_energy_defaults_to_the_planners_models() -> None:
    s = scenario_from_dict(BASE)
    assert s.world_energy() == s.problem().energy


def test_bodies_may_touch_the_walls() -> None:
    s = scenario_from_dict(changed({
        "wet_robot.start": [0.18, 0.18], "harvesters.positions": [[9.95, 7.95], [0.05, 7.95], [9.95, 0.05]]}))
    assert s.harvester_array().shape == (3, 2)


def test_problem_is_consistent() -> None:
    s = scenario_from_dict(changed({"planner.search_kicks": 3, "planner.time_limit_s": 4}))
    p = s.problem()
    assert p.name == "mini" and p.seed == 1
    assert p.harvesters.shape == (4, 2) and p.harvesters.dtype == float
    np.testing.assert_array_equal(p.harvesters, s.harvester_array())
    np.testing.assert_array_equal(p.requirement_j, np.full(4, 0.02))
    np.testing.assert_array_equal(p.start, [0.5, 0.5])
    assert p.area_m == (10.0, 8.0)
    assert p.energy.power_w == 3.0 and p.energy.codebook == s.transmitter.codebook
    assert p.energy.channel == s.channel and p.energy.curve == s.harvesters.model
    assert p.motion.velocity_mps == 0.2
    assert (p.beam_margin_deg, p.min_anchor_clearance_m, p.wall_clearance_m) == (5.0, 0.35, 0.3)
    assert p.dbscan_eps_m == (0.6, 1.0, 1.5, 2.2, 3.0) and p.grid_spacing_m == Problem.grid_spacing_m
    assert (p.budget.kicks, p.budget.moves_per_pass, p.budget.time_limit_s) == (3, SearchBudget.moves_per_pass, 4.0)
    assert (p.motion_power_w, p.uav_speed_mps, p.uav_power_w) == (9.3, 5.0, 100.0)
    assert p.energy.power_table(p.harvesters, p.start).shape == (4, 1, 3)


def test_to_toml_round_trips(tmp_path: Path) -> None:
    data = changed({"world.channel": {"exponent": 2.0}, "planner.dbscan_eps_m": (0.5, 1e-05)})
    s = scenario_from_dict(data)
    assert load(write(tmp_path, s.text)) == s


BAD = [
    # unknown keys, in every kind of table
    ({"wet_robot.max_sped_mps": 0.2}, "wet_robot.max_sped_mps"),
    ({"colour": "red"}, "colour"),
    ({"robots.count": 3}, "robots"),
    ({"harvesters.model.q": 1}, "harvesters.model.q"),
    ({"world.channel": {"exponent": 2, "gain": 1}}, "world.channel.gain"),
    ({"world.weather": "rain"}, "world.weather"),
    ({"uav.altitude_m": 3}, "uav.altitude_m"),
    # required keys and tables
    ({"name": DELETE}, "name"),
    ({"area": DELETE}, "area"),
    ({"wet_robot.start": DELETE}, "wet_robot.start"),
    ({"harvesters.positions": DELETE}, "harvesters.positions"),
    # wrong types
    ({"name": 3}, "name"),
    ({"name": ""}, "name"),
    ({"area": 5}, "area"),
    ({"world.channel": 2.0}, "world.channel"),
    ({"wet_robot.max_speed_mps": True}, "wet_robot.max_speed_mps"),
    ({"wet_robot.max_speed_mps": "fast"}, "wet_robot.max_speed_mps"),
    ({"testbed.physics_hz": 240.0}, "testbed.physics_hz"),
    ({"noncooperative.count": 2.5}, "noncooperative.count"),
    ({"seed": 1.5}, "seed"),
    ({"seed": True}, "seed"),
    ({"channel.exponent": float("nan")}, "channel.exponent"),
    ({"channel.rx_gain_dbi": float("inf")}, "channel.rx_gain_dbi"),
    # non-positive where positive is needed
    ({"wet_robot.max_speed_mps": 0}, "wet_robot.max_speed_mps"),
    ({"wet_robot.motion_power_w": -1}, "wet_robot.motion_power_w"),
    ({"transmitter.power_w": 0}, "transmitter.power_w"),
    ({"transmitter.frequency_hz": -915e6}, "transmitter.frequency_hz"),
    ({"harvesters.requirement_j": 0}, "harvesters.requirement_j"),
    ({"harvesters.model.p_max_w": 0}, "harvesters.model.p_max_w"),
    ({"noncooperative.max_speed_mps": 0}, "noncooperative.max_speed_mps"),
    ({"testbed.physics_hz": 0}, "testbed.physics_hz"),
    ({"testbed.max_round_s": -5}, "testbed.max_round_s"),
    ({"uwb.rate_hz": 0}, "uwb.rate_hz"),
    ({"area.size_m": [10, 0]}, "area.size_m"),
    ({"planner.grid_spacing_m": 0}, "planner.grid_spacing_m"),
    ({"planner.dbscan_eps_m": []}, "planner.dbscan_eps_m"),
    ({"planner.dbscan_eps_m": [0.5, -1]}, "planner.dbscan_eps_m[1]"),
    ({"planner.search_kicks": -1}, "planner.search_kicks"),
    ({"planner.search_moves_per_pass": 0}, "planner.search_moves_per_pass"),
    ({"planner.time_limit_s": 0}, "planner.time_limit_s"),
    ({"uav.speed_mps": 0}, "uav.speed_mps"),
    ({"uav.power_w": -100}, "uav.power_w"),
    # negative where >= 0 is needed, probabilities outside [0, 1]
    ({"planner.beam_margin_deg": -1}, "planner.beam_margin_deg"),
    ({"planner.min_anchor_clearance_m": -0.1}, "planner.min_anchor_clearance_m"),
    ({"planner.wall_clearance_m": -0.1}, "planner.wall_clearance_m"),
    ({"planner.wall_clearance_m": 4}, "planner.wall_clearance_m"),
    ({"uwb.sigma_m": -0.1}, "uwb.sigma_m"),
    ({"uwb.outlier_probability": 1.5}, "uwb.outlier_probability"),
    ({"uwb.dropout_probability": -0.01}, "uwb.dropout_probability"),
    ({"clocks.drift_ppm_max": -1}, "clocks.drift_ppm_max"),
    ({"network.latency_ms": -1}, "network.latency_ms"),
    ({"network.drop_probability": 2}, "network.drop_probability"),
    ({"noncooperative.count": -1}, "noncooperative.count"),
    # points
    ({"wet_robot.start": [1, 2, 3]}, "wet_robot.start"),
    ({"wet_robot.start": [1]}, "wet_robot.start"),
    ({"wet_robot.start": [1, "2"]}, "wet_robot.start"),
    ({"wet_robot.start": 1}, "wet_robot.start"),
    ({"wet_robot.start": [11, 1]}, "wet_robot.start"),
    ({"harvesters.positions": [[1, 1], [2, 2], [3, 3], [10.5, 2]]}, "harvesters.positions[3]"),
    ({"harvesters.positions": [[1, 1], [2, -0.1]]}, "harvesters.positions[1]"),
    ({"harvesters.positions": [[1, 1], [2, 2, 2]]}, "harvesters.positions[1]"),
    ({"harvesters.positions": []}, "harvesters.positions"),
    # beams
    ({"transmitter.beams_deg": [[0, 90], [90, 90]]}, "transmitter.beams_deg[1]"),
    ({"transmitter.beams_deg": [[10, -10]]}, "transmitter.beams_deg[0]"),
    ({"transmitter.beams_deg": [[0, 361]]}, "transmitter.beams_deg[0]"),
    ({"transmitter.beams_deg": []}, "transmitter.beams_deg"),
    ({"planner.beam_margin_deg": 65}, "planner.beam_margin_deg"),
    ({"transmitter.beams_deg": [[0, 20]], "planner.beam_margin_deg": 10}, "planner.beam_margin_deg"),
    # defaults are checked against the keys given before them
    ({"transmitter.beams_deg": [[0, 9]]}, "planner.beam_margin_deg"),
    ({"area.size_m": [0.6, 20], "wet_robot.start": [0.3, 0.5], "harvesters.positions": [[0.3, 10]],
      "noncooperative.count": 0}, "planner.wall_clearance_m"),
    ({"area.size_m": [2, 2], "wet_robot.start": [0.5, 0.5], "harvesters.positions": [[1.5, 1.5]]},
     "noncooperative.count"),
    # choices
    ({"noncooperative.behaviour": "chaotic"}, "noncooperative.behaviour"),
    # plug-in agents: the form only
    ({"wet_robot.agent": "agents.mine"}, "wet_robot.agent"),
    ({"wet_robot.agent": "agents/mine.py:"}, "wet_robot.agent"),
    ({"wet_robot.agent": ""}, "wet_robot.agent"),
    ({"wet_robot.agent": 7}, "wet_robot.agent"),
    ({"noncooperative.agent": ":Wanderer"}, "noncooperative.agent"),
    ({"noncooperative.agent": "agents.mine:not-a-name"}, "noncooperative.agent"),
    ({"noncooperative.agent": ["agents.mine:Wanderer"]}, "noncooperative.agent"),
]


@pytest.mark.parametrize(("changes", "key"), BAD, ids=[key for _, key in BAD])
def test_invalid_scenarios_name_file_and_key(tmp_path: Path, changes: dict, key: str) -> None:
    data = changed(changes)
    with pytest.raises(ScenarioError) as dict_error:
        scenario_from_dict(data, file="gen.toml")
    assert dict_error.value.key == key and dict_error.value.file == "gen.toml"

    path = write(tmp_path, to_toml(data), name="broken_scenario.toml")
    with pytest.raises(ScenarioError) as info:
        load(path)
    err = info.value
    message = str(err)
    assert err.key == key and err.file == str(path) and err.expected
    assert message.startswith(f"{path}: {key}: expected ")
    assert "broken_scenario.toml" in message and ", got " in message
    assert "\n" not in message and len(message) < 400


def test_error_message_shape() -> None:
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(changed({"wet_robot.max_speed_mps": -0.5}), file="s.toml")
    assert str(info.value) == "s.toml: wet_robot.max_speed_mps: expected a number > 0, got -0.5"
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(changed({"wet_robot.start": DELETE}), file="s.toml")
    assert str(info.value).endswith("got nothing")
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(changed({"area.size_m": [10, 0]}), file="s.toml")
    assert str(info.value) == "s.toml: area.size_m: expected a list of 2 positive numbers, got [10, 0]"


def test_unknown_key_error_lists_the_known_keys() -> None:
    with pytest.raises(ScenarioError, match=r"start, starts, max_speed_mps, motion_power_w"):
        scenario_from_dict(changed({"wet_robot.speed": 1}))


def test_malformed_toml(tmp_path: Path) -> None:
    path = write(tmp_path, MINIMAL + "\n[uwb\nrate_hz = 10\n", name="bad_syntax.toml")
    with pytest.raises(ScenarioError) as info:
        load(path)
    message = str(info.value)
    assert message.startswith(f"{path}: not valid TOML: ") and "\n" not in message


def test_duplicate_key_is_malformed(tmp_path: Path) -> None:
    path = write(tmp_path, MINIMAL + "\n[area]\nsize_m = [1, 1]\n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load(path)


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nowhere.toml"
    with pytest.raises(ScenarioError) as info:
        load(path)
    message = str(info.value)
    assert message.startswith(f"{path}: cannot read: ") and "\n" not in message
    assert info.value.file == str(path) and info.value.key is None


def test_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(ScenarioError, match="cannot read"):
        load(path)


def test_long_values_are_shortened_in_messages() -> None:
    many = [[1.0, 1.0]] * 200 + [[20.0, 1.0]]
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(changed({"harvesters.positions": many, "oops": many}))
    assert info.value.key == "harvesters.positions[200]"
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(changed({"oops": many}))
    assert info.value.key == "oops" and len(str(info.value)) < 400


@pytest.mark.parametrize("ref", [
    "agents.mine:Charger", "mine:Charger", "agents/mine.py:Charger", "../plugins/my_agent.py:_Agent2",
])
def test_agent_plugins_are_kept_as_written(ref: str) -> None:
    s = scenario_from_dict(changed({"wet_robot.agent": ref, "noncooperative.agent": ref}))
    assert s.wet_robot.agent == ref and s.noncooperative.agent == ref
    assert scenario_from_dict(BASE).wet_robot.agent is None
    assert scenario_from_dict(BASE).noncooperative.agent is None


def test_bad_agent_plugin_message() -> None:
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(changed({"wet_robot.agent": "agents.mine"}), file="s.toml")
    assert str(info.value) == ("s.toml: wet_robot.agent: expected a plug-in class as 'package.module:Class' "
                               "or 'path/to/file.py:Class', got 'agents.mine'")


def test_path_kept_for_relative_plugin_files(tmp_path: Path) -> None:
    text = MINIMAL.replace("start = [0.5, 0.5]", 'start = [0.5, 0.5]\nagent = "robots/charger.py:Charger"')
    path = write(tmp_path, text)
    s = load(path)
    assert s.wet_robot.agent == "robots/charger.py:Charger"
    assert s.path == str(path) and s.base_dir() == tmp_path
    assert loads(text, str(path)).path == str(path)
    assert loads(text, str(path)).base_dir() == tmp_path
    assert loads(text, "shown.toml", path=str(path)).path == str(path)
    assert loads(text).path is None and loads(text, "<log>").path is None
    assert loads(text).base_dir() == Path(".")
    assert scenario_from_dict(BASE).path is None


def test_missing_harvesters_table_is_named() -> None:
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(changed({"harvesters": DELETE}), file="s.toml")
    assert str(info.value) == "s.toml: harvesters: expected a table (the key is required), got nothing"


def test_unknown_key_lists_the_agent_key() -> None:
    with pytest.raises(ScenarioError, match=r"count, max_speed_mps, behaviour, agent\)"):
        scenario_from_dict(changed({"noncooperative.agnet": "x:Y"}))


KEYS = list(scenario_keys())
# Keys of one table of an array of tables ([[obstacles]]): tests/test_obstacles.py reads them.
TABLE_KEYS = [k for k in KEYS if k.key.startswith("obstacles[].")]
KEYS = [k for k in KEYS if k not in TABLE_KEYS]


def test_every_key_has_a_unit_and_a_meaning() -> None:
    names = [k.key for k in KEYS]
    assert len(names) == len(set(names))
    for k in KEYS:
        assert isinstance(k.unit, str) and k.unit.strip(), k.key
        assert isinstance(k.doc, str) and k.doc.strip() and "\n" not in k.doc, k.key
        assert k.expected, k.key
    units = {k.key: k.unit for k in KEYS}
    assert units["wet_robot.max_speed_mps"] == "m/s" and units["noncooperative.count"] == UNITLESS
    assert {"wet_robot.agent", "noncooperative.agent", "transmitter.beams_deg"} <= set(names)


def test_listed_defaults_are_the_loaders() -> None:
    listed = {k.key: k.default for k in KEYS}
    assert [k for k, d in listed.items() if d is REQUIRED] == [
        "name", "area.size_m", "wet_robot.start", "harvesters.positions"]
    assert listed["wet_robot.agent"] is None and listed["planner.time_limit_s"] is None
    assert listed["transmitter.beams_deg"] == Codebook().sectors_deg
    assert listed["world.channel.exponent"] == SameAs("channel.exponent")
    assert str(listed["world.harvester_model.tau"]) == "same as harvesters.model.tau"
    base = scenario_from_dict(BASE)
    for k in KEYS:
        if k.default is REQUIRED or k.default is None or isinstance(k.default, SameAs):
            continue
        s = scenario_from_dict(changed({k.key: k.default}))
        if k.key == "channel.pathloss_1m_db":  # the loader's default follows the frequency
            assert s.channel.pathloss_1m_db == pytest.approx(base.channel.pathloss_1m_db, abs=1e-4)
        else:
            assert s == base, k.key


@pytest.mark.parametrize("name", [k.key for k in KEYS])
def test_every_listed_key_is_read_under_its_name(name: str) -> None:
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(changed({name: {"not": "a value"}}))
    assert info.value.key == name


def test_the_walker_reads_any_declared_dataclass() -> None:
    from dataclasses import dataclass, field

    from testbed.config import scenario as sc

    @dataclass(frozen=True)
    class Extra:
        size: tuple[float, float, float] = field(metadata=sc.spec("m", "box", gt=0.0))
        lights: bool = field(default=False, metadata=sc.spec(UNITLESS, "lights on"))
        floors: tuple[int, ...] = field(default=(1,), metadata=sc.spec(UNITLESS, "floors", ge=1))
        mode: str | None = field(default=None, metadata=sc.spec(UNITLESS, "mode", choices=("a", "b")))

    def read(data: dict) -> Extra:
        return sc._read_table(Extra, data, sc._At("x.toml", "extra", {}))

    assert read({"size": [1, 2, 3]}) == Extra((1.0, 2.0, 3.0))
    assert read({"size": [1, 2, 3], "lights": True, "floors": [2, 3], "mode": "b"}) == Extra(
        (1.0, 2.0, 3.0), True, (2, 3), "b")
    bad = [({}, "extra.size", "a list of 3 positive numbers (the key is required)"),
           ({"size": [1, 2]}, "extra.size", "a list of 3 positive numbers"),
           ({"size": [1, 2, 3], "lights": 1}, "extra.lights", "true or false"),
           ({"size": [1, 2, 3], "floors": [1, 0]}, "extra.floors[1]", "an integer >= 1"),
           ({"size": [1, 2, 3], "mode": "c"}, "extra.mode", 'one of "a", "b"'),
           ({"size": [1, 2, 3], "colour": "red"}, "extra.colour", "a known key (size, lights, floors, mode)")]
    for data, key, expected in bad:
        with pytest.raises(ScenarioError) as info:
            read(data)
        assert (info.value.key, info.value.expected) == (key, expected)


# --- keys fine one by one, impossible together -------------------------------------------------

CONFLICTS = [
    # bodies inside each other or inside the walls
    ({"wet_robot.start": [0.1, 4]}, "wet_robot.start", ["area.size_m", "0.18 m"]),
    ({"wet_robot.start": [9.9, 4]}, "wet_robot.start", ["area.size_m"]),
    ({"harvesters.positions": [[1, 1], [0.03, 5]]}, "harvesters.positions[1]", ["area.size_m", "0.05 m"]),
    ({"harvesters.positions": [[1, 1], [5, 7.99]]}, "harvesters.positions[1]", ["area.size_m"]),
    ({"harvesters.positions": [[1, 1], [0.5, 0.5]]}, "harvesters.positions[1]", ["wet_robot.start", "0.23 m"]),
    ({"harvesters.positions": [[1, 1], [0.6, 0.65]]}, "harvesters.positions[1]", ["wet_robot.start"]),
    ({"harvesters.positions": [[1, 1], [2, 2], [1, 1]]}, "harvesters.positions[2]",
     ["harvesters.positions[0]", "0.1 m"]),
    ({"harvesters.positions": [[1, 1], [2, 2], [3, 3], [2.06, 2.05]]}, "harvesters.positions[3]",
     ["harvesters.positions[1]"]),
    ({"planner.min_anchor_clearance_m": 0.2}, "planner.min_anchor_clearance_m", ["0.23 m"]),
    ({"planner.wall_clearance_m": 0.1}, "planner.wall_clearance_m", ["0.18 m"]),
    # more robots than the floor holds
    ({"noncooperative.count": 60}, "noncooperative.count", ["area.size_m", "harvesters.positions",
                                                           "wet_robot.start", "seed 1", "no room"]),
    ({"area.size_m": [2, 2], "harvesters.positions": [[1.5, 1.5]]}, "noncooperative.count",
     ["area.size_m", "(the default)"]),
    ({"noncooperative.count": 1001, "area.size_m": [500, 500]}, "noncooperative.count", ["[0, 1000]"]),
    # rates
    ({"testbed.control_hz": 500}, "testbed.control_hz", ["testbed.physics_hz (240)"]),
    ({"testbed.physics_hz": 100, "testbed.control_hz": 30}, "testbed.control_hz", ["testbed.physics_hz (100)"]),
    ({"uwb.rate_hz": 241}, "uwb.rate_hz", ["testbed.physics_hz (240)"]),
    ({"testbed.physics_hz": 20, "testbed.control_hz": 20, "uwb.rate_hz": 25}, "uwb.rate_hz",
     ["testbed.physics_hz (20)"]),
    ({"testbed.stall_s": 0.1}, "testbed.stall_s", ["testbed.control_hz", "0.1 s"]),
    # probabilities that leave nothing of a round
    ({"network.drop_probability": 1}, "network.drop_probability", ["[0, 1)"]),
    ({"uwb.dropout_probability": 1.0}, "uwb.dropout_probability", ["[0, 1)"]),
    ({"uwb.outlier_probability": 1}, "uwb.outlier_probability", ["[0, 1)"]),
    ({"clocks.drift_ppm_max": 1e6}, "clocks.drift_ppm_max", ["[0, 1000000)"]),
]


@pytest.mark.parametrize(("changes", "key", "named"), CONFLICTS, ids=[key for _, key, _ in CONFLICTS])
def test_impossible_combinations_are_one_line_naming_the_keys(tmp_path: Path, changes: dict, key: str,
                                                               named: list[str]) -> None:
    path = write(tmp_path, to_toml(changed(changes)), name="together.toml")
    with pytest.raises(ScenarioError) as info:
        load(path)
    message = str(info.value)
    assert info.value.key == key and message.startswith(f"{path}: {key}: expected ")
    assert all(word in message for word in named), message
    assert "\n" not in message and len(message) < 400


def test_conflict_messages() -> None:
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(changed({"harvesters.positions": [[1, 1], [2, 2], [1.05, 1.02]]}), file="s.toml")
    assert str(info.value) == ("s.toml: harvesters.positions[2]: expected a point at least 0.1 m from "
                               "harvesters.positions[0] [1.0, 1.0] (two harvesters' 0.05 m radii), got [1.05, 1.02]")
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(changed({"testbed.control_hz": 500}), file="s.toml")
    assert str(info.value) == ("s.toml: testbed.control_hz: expected a divisor of testbed.physics_hz (240), so "
                               "that every control tick is a whole number of physics steps, got 500")
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(changed({"harvesters.positions": [[0.6, 0.6]]}), file="s.toml")
    assert str(info.value) == ("s.toml: harvesters.positions[0]: expected a point at least 0.23 m from "
                               "wet_robot.start [0.5, 0.5] (the WET robot's 0.18 m radius plus the harvester's "
                               "0.05 m), got [0.6, 0.6]")


def test_the_radii_are_the_bodies() -> None:
    from testbed.config.bodies import HARVESTER_RADIUS_M, ROBOT_RADIUS_M

    r, h = ROBOT_RADIUS_M, HARVESTER_RADIUS_M
    apart = scenario_from_dict(changed({"wet_robot.start": [r, r], "harvesters.positions": [
        [2 * r + h + 0.001, r], [9.0, 2.0], [9.0, 2.0 + 2 * h + 0.001], [10 - h, 8 - h]]}))
    assert len(apart.harvesters.positions) == 4
    for point in ([r - 0.001, 1.0], [1.0, 8 - r + 0.001]):
        with pytest.raises(ScenarioError, match="wet_robot.start"):
            scenario_from_dict(changed({"wet_robot.start": point}))


def test_what_fits_on_the_floor_is_what_the_roster_places() -> None:
    from testbed.config.roster import robot_starts

    crowded = changed({"noncooperative.count": 60})
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(crowded)
    most = int(str(info.value).split("expected at most ")[1].split(":")[0])
    crowded["noncooperative"]["count"] = most
    s = scenario_from_dict(crowded)
    assert len(robot_starts(s, s.seed)) == most + 1


def test_many_robots_on_a_big_floor_and_a_short_round_are_fine() -> None:
    s = scenario_from_dict(changed({"area.size_m": [45, 45], "noncooperative.count": 100,
                                    "testbed.max_round_s": 1.0, "testbed.stall_s": 0.5}))
    assert s.noncooperative.count == 100 and s.testbed.stall_s == 0.5
    assert scenario_from_dict(BASE).testbed.stall_s == 120.0


@pytest.mark.parametrize(("changes", "key"), [
    ({"seed": 2**64}, "seed"), ({"testbed.max_round_s": 10**30}, "testbed.max_round_s"),
    ({"name": "\ud800"}, "name"),
])
def test_values_toml_cannot_carry(changes: dict, key: str) -> None:
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(changed(changes))
    assert info.value.key == key


def test_an_unknown_key_is_named_as_toml_writes_it() -> None:
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(changed({"testbed.bad key\u2028x": 1}))
    assert info.value.key == 'testbed."bad key\\u2028x"' and "\u2028" not in str(info.value)


def test_every_key_is_documented_in_its_table() -> None:
    doc = (Path(__file__).resolve().parents[1] / "docs" / "scenario.md").read_text()
    tables: dict[str, str] = {}
    for section in re.split(r"(?m)^#{3,4} ", doc.split("## Keys by table", 1)[1].split("\n## ", 1)[0]):
        header = section.split("\n", 1)[0]
        named = re.search(r"`\[([\w.]+)\]`", header)
        tables[named.group(1) if named else "" if header.startswith("Top level") else header] = section
    for k in KEYS:
        if isinstance(k.default, SameAs):  # [world]'s tables, documented as "the keys of [channel]"
            continue
        table, _, leaf = k.key.rpartition(".")
        assert f"| `{leaf}` |" in tables[table], k.key
    obstacles = doc.split("### `[[obstacles]]`", 1)[1].split("\n## ", 1)[0]
    for k in TABLE_KEYS:
        assert f"| `{k.key.rpartition('.')[2]}` |" in obstacles, k.key


def test_a_scenario_changed_in_python_is_written_out_as_it_is_for_other_processes() -> None:
    import dataclasses

    from testbed.config.scenario import RfConfig, scenario_text, scenario_to_dict

    for path in sorted((Path(__file__).resolve().parents[1] / "scenarios").glob("*.toml")):
        scenario = load(path)
        assert scenario_from_dict(scenario_to_dict(scenario)) == scenario, path.name
        assert scenario_text(scenario) == scenario.text  # unchanged: the file's own text, comments and all
    changed = dataclasses.replace(scenario, world=dataclasses.replace(scenario.world, rf=RfConfig(model="3gpp-inh")),
                                  wet_robot=dataclasses.replace(scenario.wet_robot, charging="closed-loop"))
    text = scenario_text(changed)
    assert text != scenario.text and loads(text) == changed


def test_a_fleet_gives_starts_instead_of_start() -> None:
    fleet = {"wet_robot.start": DELETE, "wet_robot.starts": [[0.5, 0.5], [9.5, 7.5]]}
    s = scenario_from_dict(changed(fleet))
    assert s.wet_robot.homes == ((0.5, 0.5), (9.5, 7.5)) and s.wet_robot.home == (0.5, 0.5)
    np.testing.assert_allclose(s.problem().start, [0.5, 0.5])
    assert scenario_from_dict(BASE).wet_robot.homes == ((0.5, 0.5),)


@pytest.mark.parametrize("changes, key, words", [
    ({"wet_robot.starts": [[0.5, 0.5], [9.5, 7.5]]}, "wet_robot.starts", ["not both"]),
    ({"wet_robot.start": DELETE}, "wet_robot.start", ["required, or wet_robot.starts"]),
    ({"wet_robot.start": DELETE, "wet_robot.starts": [[0.5, 0.5], [1.0, 0.5]]}, "wet_robot.starts[1]",
     ["1.2 m from wet_robot.starts[0]"]),
    ({"wet_robot.start": DELETE, "wet_robot.starts": [[0.5, 0.5], [9.9, 7.5]]}, "wet_robot.starts[1]", ["walls"]),
    ({"wet_robot.start": DELETE, "wet_robot.starts": []}, "wet_robot.starts", ["list"]),
    ({"wet_robot.start": DELETE, "wet_robot.starts": [[0.5, 0.5], [9.0, 7.4]]}, "harvesters.positions[3]",
     ["wet_robot.starts[1]"]),
])
def test_a_bad_fleet_is_named(changes: dict[str, Any], key: str, words: list[str]) -> None:
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(changed(changes))
    assert info.value.key == key, str(info.value)
    for word in words:
        assert word in str(info.value), str(info.value)
