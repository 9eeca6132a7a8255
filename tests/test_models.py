"""The models of docs/formats.md and the paper's Appendix A, with their check values."""

import math

import numpy as np
import pytest

from planner.models import (
    Channel,
    Codebook,
    EnergyModel,
    HarvesterCurve,
    MotionModel,
    harvested_energy_j,
    harvested_power_slope,
    harvested_power_w,
    in_sector,
    motion_times,
    received_power_w,
)

ENERGY = EnergyModel(3.0, Channel(), HarvesterCurve(), Codebook())


def test_check_values_at_one_and_three_metres():
    p1 = float(received_power_w(3.0, Channel(), 1.0))
    p3 = float(received_power_w(3.0, Channel(), 3.0))
    assert p1 == pytest.approx(8.209e-3, rel=1e-3)
    assert p3 == pytest.approx(1.227e-3, rel=1e-3)
    y1 = float(harvested_power_w(HarvesterCurve(), p1))
    assert y1 == pytest.approx(3.855e-3, rel=1e-3)
    assert float(harvested_power_w(HarvesterCurve(), p3)) == pytest.approx(0.688e-3, rel=1e-3)
    assert 0.02 / y1 == pytest.approx(5.2, abs=0.05)


def test_default_pathloss_is_free_space_at_915_mhz():
    assert 32.4 + 20 * math.log10(915e6 / 1e9) == pytest.approx(Channel().pathloss_1m_db, abs=1e-3)


def test_harvester_curve_is_zero_below_sensitivity_and_saturates():
    curve = HarvesterCurve()
    assert float(harvested_power_w(curve, curve.p0_w)) == pytest.approx(0.0, abs=1e-12)
    assert float(harvested_power_w(curve, curve.p0_w / 2)) == 0.0
    assert float(harvested_power_w(curve, 1.0)) == pytest.approx(curve.p_max_w, rel=1e-6)
    powers = np.linspace(0, 0.05, 200)
    assert np.all(np.diff(harvested_power_w(curve, powers)) >= 0)


def test_slope_matches_finite_difference():
    curve = HarvesterCurve()
    p = np.array([1e-4, 1e-3, 5e-3, 2e-2])
    h = 1e-8
    numeric = (harvested_power_w(curve, p + h) - harvested_power_w(curve, p - h)) / (2 * h)
    assert np.allclose(harvested_power_slope(curve, p), numeric, rtol=1e-5)


def test_sector_membership_includes_edges_and_wraps():
    assert in_sector(np.array([-65.0 % 360, 0.0, 65.0]), -65.0, 65.0).all()
    assert not in_sector(np.array([66.0, 180.0, 294.0]), -65.0, 65.0).any()
    assert in_sector(np.array([175.0, 240.0, 305.0]), 175.0, 305.0).all()


def test_power_table_respects_beams():
    harvesters = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]])
    table = ENERGY.power_table(harvesters, np.zeros((1, 2)))
    y1 = float(harvested_power_w(HarvesterCurve(), received_power_w(3.0, Channel(), 1.0)))
    # +x lies in beam 0 only, -x (180 deg) in beam 1 and 2, +y (90 deg) in beam 1 only.
    assert np.allclose(table[0, 0], [y1, 0, 0])
    assert np.allclose(table[1, 0], [0, y1, y1])
    assert np.allclose(table[2, 0], [0, y1, 0])


def test_power_gradient_matches_finite_difference():
    harvesters = np.array([[1.3, 0.4], [2.0, -0.5], [0.5, 1.5]])
    anchor = np.array([0.1, 0.2])
    grad = ENERGY.power_gradient(harvesters, anchor)
    h = 1e-6
    for c in range(2):
        step = np.zeros(2)
        step[c] = h
        numeric = (ENERGY.power_table(harvesters, anchor + step)[:, 0] -
                   ENERGY.power_table(harvesters, anchor - step)[:, 0]) / (2 * h)
        assert np.allclose(grad[:, 0, :, c], numeric, rtol=1e-4, atol=1e-10)


def test_energy_is_dwell_times_power():
    harvesters = np.array([[1.0, 0.0]])
    dwell = np.array([[5.0, 0.0, 0.0]])
    e = harvested_energy_j(ENERGY, harvesters, np.zeros((1, 2)), dwell)
    assert e[0] == pytest.approx(5.0 * 3.855e-3, rel=1e-3)


def test_motion_time_is_distance_over_speed_with_measured_edges():
    model = MotionModel(0.2)
    pts = np.array([[0.0, 0.0], [3.0, 4.0]])
    assert np.allclose(motion_times(model, pts, pts), [[0, 25], [25, 0]])
    refined = MotionModel(0.2, scale=1.5, edges=(((0.0, 0.0), (3.0, 4.0), 40.0),))
    t = motion_times(refined, pts, pts)
    assert t[0, 1] == 40.0 and t[1, 0] == pytest.approx(37.5)
    assert motion_times(refined.with_velocity(0.4), pts, pts)[0, 1] == pytest.approx(20.0)


def test_narrowed_codebook():
    narrow = Codebook().narrowed(5.0)
    assert narrow.sectors_deg[0] == (-60.0, 60.0)
    assert np.allclose(narrow.middles_deg(), [0.0, 120.0, 240.0])
