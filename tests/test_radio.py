"""The radio: TR 38.901 InH formulas, blockage in the world (ray tests) and in the planner, fading."""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest
from scipy.ndimage import map_coordinates

from planner.hil import (
    Measurements,
    blocked_samples,
    radio_models,
    refit_energy,
    shadowing_spread_db,
    with_radio_models,
)
from planner.models import harvested_power_w
from planner.radio import los_pathloss_db, material_loss_db, nlos_pathloss_db
from testbed.config.scenario import ScenarioError, loads
from testbed.experiments.hil import run_hil
from testbed.log.reader import read_log
from testbed.log.recorder import schema
from testbed.log.replay import measurements
from testbed.sim.radio import shadow_field, small_scale_gain
from testbed.sim.world import World

F = 915e6
BASE = """
name = "rf"
[area]
size_m = [8.0, 6.0]
[wet_robot]
start = [0.5, 0.5]
[harvesters]
positions = [[4.0, 3.0], [2.0, 5.0]]
[noncooperative]
count = 0
"""
RF = """
[world.rf]
model = "3gpp-inh"
shadowing_sigma_db = [0.0, 0.0]
"""
WOOD = """
[[obstacles]]
kind = "box"
center = [3.0, 3.0]
size_m = [0.3, 1.0]
material = "wood"
"""


def received(pl_db: float) -> float:
    """3 W EIRP and the harvester's 6 dBi through a pathloss."""
    return 3.0 * 10.0 ** ((6.0 - pl_db) / 10.0)


def test_inh_formulas_against_hand_computed_values():
    # LOS at 2 m: 32.4 + 17.3 log10(2) + 20 log10(0.915) = 32.4 + 5.2077 - 0.7716.
    assert los_pathloss_db(2.0, F) == pytest.approx(36.8361, abs=1e-3)
    # NLOS at 10 m: max(48.928, 17.3 + 38.3 - 0.9606) = 54.639 (the NLOS line is above LOS there) ...
    assert nlos_pathloss_db(10.0, F) == pytest.approx(54.6394, abs=1e-3)
    # ... and at 2 m the LOS value (the NLOS line, 27.87 dB, is below it): blockage is the bodies' loss.
    assert nlos_pathloss_db(2.0, F) == pytest.approx(los_pathloss_db(2.0, F))
    # No clamp below 1 m: extrapolated.
    assert los_pathloss_db(0.5, F) == pytest.approx(32.4 - 5.2077 - 0.7716, abs=1e-3)
    # TR 38.901 Table 7.4.3-1 at 915 MHz, as the contract lists them.
    losses = [material_loss_db(m, F) for m in ("concrete", "wood", "glass", "irr-glass")]
    assert losses == pytest.approx([8.66, 4.96, 2.18, 23.27], abs=0.005)


def world_links(text: str, robots: dict) -> tuple[np.ndarray, np.ndarray]:
    with World(loads(text), robots) as world:
        p_in, _, los = world.links()
    return p_in, los


def test_a_box_between_transmitter_and_harvester_drops_it_to_the_nlos_value():
    # The robot at (2, 3) faces +x: harvester 0 at (4, 3) is in its beam, 2 m away, behind a wooden box.
    p_open, los_open = world_links(BASE + RF, {"wet0": (2.0, 3.0, 0.0)})
    p_box, los_box = world_links(BASE + RF + WOOD, {"wet0": (2.0, 3.0, 0.0)})
    assert p_open[0] == pytest.approx(received(los_pathloss_db(2.0, F)), rel=1e-9)
    assert los_open[0] and not los_box[0]
    assert p_box[0] == pytest.approx(received(nlos_pathloss_db(2.0, F) + material_loss_db("wood", F)), rel=1e-9)
    # Harvester 1 (straight up) is outside the beam: no power, whatever the radio.
    assert p_open[1] == p_box[1] == 0.0


def test_a_robot_parked_in_the_beam_blocks_the_link():
    robots = {"wet0": (2.0, 3.0, 0.0), "nc0": (3.0, 3.0, 0.0)}
    p, los = world_links(BASE + RF, robots)
    assert not los[0]
    assert p[0] == pytest.approx(received(nlos_pathloss_db(2.0, F) + 10.0), rel=1e-9)  # robot_loss_db
    # Not a blocker when [world.rf] blockers leaves robots out; the ideal radio has no blockage at all.
    p2, los2 = world_links(BASE + RF + 'blockers = ["obstacles"]\n', robots)
    assert los2[0] and p2[0] == pytest.approx(received(los_pathloss_db(2.0, F)), rel=1e-9)
    p3, los3 = world_links(BASE + WOOD, robots)
    assert los3.all() and p3[0] == pytest.approx(received(los_pathloss_db(2.0, F)), rel=1e-9)


def test_a_robot_beside_the_link_does_not_block_it():
    p, los = world_links(BASE + RF, {"wet0": (2.0, 3.0, 0.0), "nc0": (3.0, 3.5, 0.0)})  # 0.5 m off the line
    assert los[0] and p[0] == pytest.approx(received(los_pathloss_db(2.0, F)), rel=1e-9)


def fades(seed: int, small: str = "rician") -> np.ndarray:
    text = BASE + f"""
[world.rf]
model = "3gpp-inh"
small_scale = "{small}"
"""
    out = []
    with World(loads(text), {"wet0": (2.0, 3.0, 0.0)}, seed=seed) as world:
        for _ in range(3):
            out.append(world.links()[0][0])
            for _ in range(int(0.8 * world.physics_hz)):  # past the 0.7 s coherence time
                world.step()
    return np.array(out)


def test_the_same_seed_gives_the_same_fades_and_another_seed_others():
    a, b, c = fades(1), fades(1), fades(2)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    assert len(set(a.tolist())) == 3  # redrawn every coherence interval
    # Without small-scale fading the power stands (nearly: the robot settles on its wheels) still.
    still = fades(1, "none")
    assert np.ptp(still) < 1e-3 * still[0] < np.ptp(a)


def test_shadowing_is_a_unit_field_correlated_over_its_distance():
    field = shadow_field((40.0, 40.0), 6.0, 400, np.random.default_rng(3))
    here, near, far = field.at(20.0, 20.0), field.at(20.3, 20.0), field.at(38.0, 2.0)
    assert np.std(here) == pytest.approx(1.0, abs=0.15)
    assert np.corrcoef(here, near)[0, 1] > 0.9  # exp(-0.3 / 6) = 0.95
    assert abs(np.corrcoef(here, far)[0, 1]) < 0.2  # 36 m apart on both axes
    # The hand-written bilinear lookup is scipy's order-1 interpolation.
    _, nx, ny = field.values.shape
    gx, gy = 13.37 / field.step_m[0], 7.7 / field.step_m[1]
    coords = np.array([np.arange(400, dtype=float), np.full(400, gx), np.full(400, gy)])
    assert np.allclose(field.at(13.37, 7.7), map_coordinates(field.values, coords, order=1))


def test_small_scale_gains_have_mean_one_rician_on_los_rayleigh_else():
    rng = np.random.default_rng(0)
    los = small_scale_gain(7.0, np.ones(200_000, dtype=bool), rng)
    nlos = small_scale_gain(7.0, np.zeros(200_000, dtype=bool), rng)
    assert los.mean() == pytest.approx(1.0, abs=0.01) and nlos.mean() == pytest.approx(1.0, abs=0.01)
    assert los.var() < nlos.var()  # Rician with K = 7 dB fades less than Rayleigh (variance 1)
    assert nlos.var() == pytest.approx(1.0, abs=0.03)


def test_the_planner_believes_the_obstacle_only_under_the_physical_radio():
    harvester, anchors = np.array([[4.0, 3.0]]), np.array([[2.0, 3.0], [4.0, 1.0]])
    blocked = loads(BASE + RF + WOOD).problem().energy.received_w(harvester, anchors)[0][0]
    assert blocked[0] == pytest.approx(received(los_pathloss_db(2.0, F) + material_loss_db("wood", F)), rel=1e-6)
    assert blocked[1] == pytest.approx(received(los_pathloss_db(2.0, F)), rel=1e-9)  # open: [channel]
    ideal = loads(BASE + WOOD).problem().energy.received_w(harvester, anchors)[0][0]
    assert ideal[0] == pytest.approx(ideal[1])
    margin = loads(BASE + RF + WOOD + "[planner]\nfade_margin_db = 3.0\n").problem().energy
    assert margin.received_w(harvester, anchors)[0][0] == pytest.approx(blocked * 10 ** -0.3, rel=1e-9)


def test_the_planners_gradient_holds_through_a_long_blocked_link():
    # 7 m through concrete: the NLOS line (3.83) is the one that counts, and the gradient knows it.
    text = BASE.replace("[8.0, 6.0]", "[12.0, 6.0]").replace("[[4.0, 3.0], [2.0, 5.0]]", "[[9.5, 3.0]]") + RF + """
[[obstacles]]
kind = "box"
center = [6.0, 3.0]
size_m = [0.3, 1.0]
"""
    energy = loads(text).problem().energy
    harvesters, anchor = np.array([[9.5, 3.0]]), np.array([[2.5, 3.1]])
    p, exponent = energy.received_w(harvesters, anchor)
    assert exponent[0, 0] == 3.83
    grad = energy.power_gradient(harvesters, anchor)[0, 0, 0]
    step = 1e-6
    numeric = [(energy.power_table(harvesters, anchor + step * e)[0, 0, 0]
                - energy.power_table(harvesters, anchor - step * e)[0, 0, 0]) / (2 * step) for e in np.eye(2)]
    assert grad == pytest.approx(numeric, rel=1e-4)


@pytest.mark.parametrize(("text", "key"), [
    (BASE + RF + WOOD.replace('material = "wood"', 'material = "wood"\nloss_db = 3.0'), "obstacles[0].loss_db"),
    (BASE + RF + "[world.channel]\nexponent = 2.0\n", "world.channel"),
    (BASE + RF.replace('"3gpp-inh"', '"3gpp"'), "world.rf.model"),
    (BASE + RF + 'blockers = ["walls"]\n', "world.rf.blockers"),
    (BASE + WOOD.replace('"wood"', '"steel"'), "obstacles[0].material"),
    (BASE + "[harvesters.feedback]\nbits = 0\n", "harvesters.feedback.bits"),
    (BASE.replace("start = [0.5, 0.5]", 'start = [0.5, 0.5]\ncharging = "closed"'), "wet_robot.charging"),
    (BASE + "[planner]\nfade_margin_db = -1.0\n", "planner.fade_margin_db"),
])
def test_bad_radio_keys_are_named(text, key):
    with pytest.raises(ScenarioError) as raised:
        loads(text, "rf.toml")
    message = str(raised.value)
    assert message.startswith("rf.toml: ") and key in message and "\n" not in message


def synthetic_samples(energy, rng, n=300):
    """Power samples of a transmitter wandering the floor of RF + two wooden boxes, as the world's radio
    (InH LOS, NLOS + wood) would give them with 1 dB of noise; the planner's own geometry says which
    links the boxes block."""
    harvesters = np.array([[4.0, 3.0], [6.5, 1.5]])
    tx = rng.uniform([0.5, 0.5], [7.5, 5.5], (n, 2))
    k = rng.integers(0, 2, n)
    rx = harvesters[k]
    d = np.linalg.norm(tx - rx, axis=1)
    loss = energy.blockage.losses_db(rx, tx)[np.arange(n), np.arange(n)]
    blocked = ~np.isnan(loss)
    pl = np.where(blocked, nlos_pathloss_db(d, F) + 4.96 * np.nan_to_num(loss) / energy.blockage.loss_db[0],
                  los_pathloss_db(d, F) + 0.0)
    p = received(pl + rng.normal(0.0, 1.0, n))
    return Measurements(distances_m=d, p_in_w=p, p_dc_w=harvested_power_w(energy.curve, p), los=~blocked,
                        tx_xy=tx, rx_xy=rx)


def test_hil_refits_open_links_and_each_materials_loss_apart():
    two_boxes = WOOD + WOOD.replace("[3.0, 3.0]", "[5.5, 2.0]")
    # The planner starts from a wrong belief: concrete-like 12 dB through wood, exponent 2.2 in the open.
    text = (BASE + RF + two_boxes.replace('material = "wood"', "loss_db = 12.0")
            + "[channel]\nexponent = 2.2\n")
    energy = loads(text).problem().energy
    m = synthetic_samples(energy, np.random.default_rng(7))
    assert 30 < (~m.los).sum() < 270  # both kinds of link are in the samples
    fitted = refit_energy(energy, m)
    assert fitted.channel.exponent == pytest.approx(1.73, abs=0.08)
    assert fitted.channel.pathloss_1m_db == pytest.approx(31.63, abs=0.5)
    # Each box has its own loss_db here, so each is fitted on its own, both to the wood's 4.96 dB.
    assert fitted.blockage.loss_db == pytest.approx((4.96, 4.96), abs=0.5)
    models = radio_models(fitted, m)
    assert models["shadowing_sigma_db"][0] == pytest.approx(1.0, abs=0.2)
    assert models["material_loss_db"] == pytest.approx({"obstacles[0]": fitted.blockage.loss_db[0],
                                                        "obstacles[1]": fitted.blockage.loss_db[1]})
    assert with_radio_models(energy, models) == fitted


@pytest.mark.e2e
def test_hil_round_two_plans_with_the_radio_round_one_measured(tmp_path):
    # The planner believes a steeper channel than the InH world has, and 12 dB through a box that,
    # shadowed, shows the world's another loss: round 2 plans with what round 1's log says.
    text = BASE.replace("[[4.0, 3.0], [2.0, 5.0]]", "[[4.0, 3.0], [5.5, 4.5], [4.2, 1.8]]") + """
[world.rf]
model = "3gpp-inh"
[channel]
exponent = 2.2
[[obstacles]]
kind = "box"
center = [3.2, 3.0]
size_m = [0.3, 2.0]
loss_db = 12.0
"""
    scenario = loads(text)
    result = run_hil(scenario, mode="centralized", rounds=2, seed=1, log_dir=tmp_path, show_progress=False)
    assert len(result.rounds) == 2 and all(r.record.completed for r in result.rounds)
    read = read_log(tmp_path / "round1.mcap")
    assert any(not all(m["los"]) for _, m in read.topic("/harvesters/power"))
    # The scene shows the links, red where blocked, as Foxglove's schema has it.
    links = read.topic("/scene/links")
    assert read.schemas["/scene/links"] == "foxglove.SceneUpdate" and len(links) >= len(read.topic("/harvesters/power"))
    validator = jsonschema.Draft202012Validator(schema("foxglove.SceneUpdate"))
    for _, msg in links:
        validator.validate(msg)
    red = [c for _, msg in links for line in msg["entities"][0]["lines"] for c in line["colors"] if c["r"] > 0.9]
    assert red
    models = json.loads((tmp_path / "models-round1.json").read_text())
    # The refitted radio explains the logged samples better than the belief did, open links and blocked.
    measured = measurements(read, scenario.harvester_array())
    belief = scenario.problem().energy
    fitted = with_radio_models(belief, models)
    assert shadowing_spread_db(fitted, measured)[0] < shadowing_spread_db(belief, measured)[0]

    def blocked_bias(energy):
        _, counts, loss = blocked_samples(energy, measured)
        return abs(float(np.median(loss - counts @ np.asarray(energy.blockage.loss_db))))

    assert blocked_bias(fitted) < blocked_bias(belief)
    assert models["shadowing_sigma_db"] == pytest.approx(list(shadowing_spread_db(fitted, measured)))
    assert set(models["material_loss_db"]) == {"obstacles[0]"}
    assert models["material_loss_db"]["obstacles[0]"] != 12.0
    # Round 2 was planned with exactly the file's models.
    energy = result.rounds[1].problem.energy
    assert energy == with_radio_models(energy, models)
    assert energy.channel.exponent == models["channel"]["exponent"]
    assert energy.blockage.loss_db == (models["material_loss_db"]["obstacles[0]"],)
