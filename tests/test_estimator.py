"""The UWB Kalman filter: model matrices, accuracy on a stop-and-go trajectory, gating, dropouts."""

import json
import math
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from agents.estimator import (
    GATE_CHI2,
    INIT_SPEED_SIGMA_MPS,
    MAX_REJECTIONS,
    UwbFilter,
    process_noise,
    transition,
)
from testbed.config.scenario import UwbConfig
from testbed.sim.sensors import UwbSensor

SCHEMA = Path(__file__).resolve().parents[1] / "testbed" / "schemas" / "wetbed.Estimate.json"


def stop_and_go(dt: float = 0.01, speed: float = 0.2, accel: float = 1.0):
    """(t, x, y) of a ground robot: straight legs ramped at `accel`, stops, turns in place, an arc."""
    xs, ys = [1.0], [1.0]

    def hold(seconds):
        for _ in range(round(seconds / dt)):
            xs.append(xs[-1])
            ys.append(ys[-1])

    def leg(tx, ty):
        x0, y0 = xs[-1], ys[-1]
        d = math.hypot(tx - x0, ty - y0)
        ux, uy = (tx - x0) / d, (ty - y0) / d
        s = v = 0.0
        while s < d - 1e-9:
            braking = d - s <= v * v / (2.0 * accel) + 1e-9
            v = max(0.0, v - accel * dt) if braking else min(speed, v + accel * dt)
            if v == 0.0:
                v = min(accel * dt, d - s) / dt
            s = min(d, s + v * dt)
            xs.append(x0 + ux * s)
            ys.append(y0 + uy * s)

    def arc(omega, seconds, heading):
        for _ in range(round(seconds / dt)):
            heading += omega * dt
            xs.append(xs[-1] + speed * math.cos(heading) * dt)
            ys.append(ys[-1] + speed * math.sin(heading) * dt)

    hold(2.0)
    for p in [(4.0, 1.0), (4.0, 3.5), (1.5, 4.0)]:
        leg(*p)
        hold(3.0)  # stopped while turning in place toward the next waypoint
    leg(2.0, 2.0)
    arc(0.3, 8.0, math.atan2(-2.0, 0.5))  # straight into a curve, without stopping
    hold(2.0)
    return np.arange(len(xs)) * dt, np.array(xs), np.array(ys)


TRAJECTORY = stop_and_go()


def run_filter(config: UwbConfig, seed: int, rate_hz: float = 10.0):
    """Raw and filtered 2D RMSE, and per-tick (truth, estimate), of the filter on the trajectory."""
    t, x, y = TRAJECTORY
    idx = np.arange(0, len(t), round(1.0 / (rate_hz * 0.01)))
    sensor = UwbSensor(config, np.random.default_rng(seed))
    f = UwbFilter(config.sigma_m)
    raw, est = [], []
    for i, k in enumerate(idx):
        if i:
            f.predict(t[k] - t[idx[i - 1]])
        fix = sensor.fix(x[k], y[k])
        if fix is not None:
            raw.append((fix.x_m - x[k], fix.y_m - y[k]))
            f.update(fix.x_m, fix.y_m)
        if f.initialised:
            est.append((x[k], y[k], *f.position))
    est = np.array(est)
    rmse_raw = math.sqrt(np.mean(np.sum(np.square(raw), axis=1)))
    rmse_filtered = math.sqrt(np.mean(np.sum(np.square(est[:, 2:] - est[:, :2]), axis=1)))
    return rmse_raw, rmse_filtered, f, est


def converged(x=1.0, y=2.0, vx=0.0, vy=0.0, seconds=10.0, seed=0) -> UwbFilter:
    """A filter that has tracked noisy fixes of a constant-velocity robot for `seconds`."""
    rng = np.random.default_rng(seed)
    f = UwbFilter(0.10)
    for k in range(round(seconds * 10)):
        if k:
            f.predict(0.1)
        t = k * 0.1
        f.update(x + vx * t + rng.normal(0, 0.1), y + vy * t + rng.normal(0, 0.1))
    return f


# --- model matrices ---------------------------------------------------------------------------


def test_model_matrices_for_a_given_dt():
    dt = 0.1
    f = transition(dt)
    assert f.shape == (4, 4)
    np.testing.assert_array_equal(f, [[1, dt, 0, 0], [0, 1, 0, 0], [0, 0, 1, dt], [0, 0, 0, 1]])
    q = process_noise(dt, 0.5)
    assert q.shape == (4, 4)
    block = 0.5 * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    np.testing.assert_allclose(q[:2, :2], block)
    np.testing.assert_allclose(q[2:, 2:], block)
    np.testing.assert_array_equal(q[:2, 2:], 0.0)
    np.testing.assert_array_equal(q[2:, :2], 0.0)
    assert np.all(np.linalg.eigvalsh(q) > 0)

    kf = UwbFilter(0.2).kf
    assert kf.x.shape == (4, 1) and kf.P.shape == (4, 4)
    np.testing.assert_array_equal(kf.H, [[1, 0, 0, 0], [0, 0, 1, 0]])
    np.testing.assert_allclose(kf.R, 0.04 * np.eye(2))
    assert GATE_CHI2 == pytest.approx(11.618, abs=1e-3)  # chi-square 2 dof at 99.7 %


def test_two_half_steps_equal_one_step():
    a, b = UwbFilter(), UwbFilter()
    for f in (a, b):
        f.update(1.0, 1.0)
        f.predict(0.1)
        f.update(1.02, 1.01)
    a.predict(0.3)
    b.predict(0.15)
    b.predict(0.15)
    np.testing.assert_allclose(a.kf.x, b.kf.x)
    np.testing.assert_allclose(a.kf.P, b.kf.P)


# --- initialisation and the estimate message ---------------------------------------------------


def test_initialises_on_the_first_fix():
    f = UwbFilter(0.1)
    assert not f.initialised
    f.predict(0.1)  # nothing to predict yet
    with pytest.raises(RuntimeError):
        f.estimate(0.0, 0.0)
    assert f.update(2.5, -1.0)
    assert f.initialised and f.position == (2.5, -1.0) and f.velocity == (0.0, 0.0)
    np.testing.assert_allclose(f.position_covariance, 0.01 * np.eye(2))
    assert f.kf.P[1, 1] == f.kf.P[3, 3] == INIT_SPEED_SIGMA_MPS**2
    with pytest.raises(ValueError):
        f.predict(-0.1)


def test_estimate_message_validates_against_the_schema():
    schema = json.loads(SCHEMA.read_text())
    f = converged(vx=0.2)
    msg = f.estimate(yaw_rad=0.3, stamp_local_s=12.5)
    jsonschema.Draft202012Validator(schema).validate(msg)
    assert set(msg) == set(schema["properties"])
    assert msg["stamp_local_s"] == 12.5 and msg["yaw_rad"] == 0.3
    assert (msg["x_m"], msg["y_m"]) == f.position and (msg["vx_mps"], msg["vy_mps"]) == f.velocity_along(0.3)
    np.testing.assert_allclose(msg["cov_xy"], f.position_covariance)
    json.dumps(msg)  # plain floats and lists only


# --- accuracy and lag -------------------------------------------------------------------------


def test_filtered_error_is_well_below_raw_on_a_stop_and_go_trajectory():
    config = UwbConfig()  # 0.10 m sigma, 2 % outliers at 0.5 m, 2 % dropouts, 10 Hz
    results = [run_filter(config, seed)[:2] for seed in range(3)]
    for raw, filtered in results:
        assert raw == pytest.approx(math.sqrt(2 * 0.01 + 0.02 * 0.25), rel=0.15)
        assert filtered < 0.7 * raw
    assert np.mean([f for _, f in results]) < 0.5 * np.mean([r for r, _ in results])


def test_lag_on_starting_and_stopping_stays_small():
    # Noiseless fixes into a filter that assumes 0.10 m noise: the error left is the model's lag.
    t, x, y = TRAJECTORY
    f = UwbFilter(0.10)
    err, along = [], []
    for i, k in enumerate(range(0, len(t), 10)):
        if i:
            f.predict(0.1)
        assert f.update(x[k], y[k])
        err.append(math.hypot(f.position[0] - x[k], f.position[1] - y[k]))
        along.append(f.position[0] - x[k] if abs(y[k] - 1.0) < 1e-9 else 0.0)  # first leg, +x
    # At most 5 cm behind on a start or past the point on a stop (at 0.2 m/s, a quarter second).
    assert max(err) < 0.05
    assert min(along) > -0.05 and max(along) < 0.05
    assert np.mean(err) < 0.01
    # A noiseless sensor (R at its floor) is followed closely without tripping the gate.
    _, filtered, perfect, _ = run_filter(UwbConfig(sigma_m=0.0, outlier_probability=0.0,
                                                   dropout_probability=0.0), seed=0)
    assert filtered < 0.005 and perfect.reinitialisations == 0


# --- gating, dropouts, re-initialisation ------------------------------------------------------


def test_outlier_is_gated_and_barely_moves_the_estimate():
    f = converged()
    before = f.position
    assert not f.update(before[0] + 2.0, before[1])
    assert f.last_mahalanobis2 > GATE_CHI2
    after = f.position
    assert math.hypot(after[0] - before[0], after[1] - before[1]) < 0.1
    assert f.rejected == 1 and f.consecutive_rejections == 1
    f.predict(0.1)
    assert f.update(*before) and f.consecutive_rejections == 0


def test_most_nlos_outliers_are_gated_and_few_good_fixes_are():
    t, x, y = TRAJECTORY
    sensor = UwbSensor(UwbConfig(outlier_probability=0.1), np.random.default_rng(1))
    f = UwbFilter(0.10)
    gated = {True: 0, False: 0}
    total = {True: 0, False: 0}
    for i, k in enumerate(range(0, len(t), 10)):
        if i:
            f.predict(0.1)
        fix = sensor.fix(x[k], y[k])
        if fix is not None and i > 20:
            total[fix.outlier] += 1
            gated[fix.outlier] += not f.update(fix.x_m, fix.y_m)
        elif fix is not None:
            f.update(fix.x_m, fix.y_m)
    # A 0.5 m bias in a random direction plus noise sometimes lands near the truth: those pass.
    assert gated[True] / total[True] > 0.7
    assert gated[False] / total[False] < 0.02
    assert f.reinitialisations == 0


def test_prediction_continues_along_the_velocity_through_a_dropout():
    f = converged(vx=0.2, vy=-0.1, seconds=15.0)
    (x0, y0), (vx, vy) = f.position, f.velocity
    speed_sigma = math.sqrt(f.kf.P[1, 1])
    assert (vx, vy) == pytest.approx((0.2, -0.1), abs=3 * speed_sigma)
    cov0 = np.trace(f.position_covariance)
    for _ in range(10):  # 1 s of dropped fixes
        f.predict(0.1)
    x1, y1 = f.position
    assert (x1 - x0, y1 - y0) == pytest.approx((vx, vy), abs=1e-9)
    assert f.velocity == (vx, vy)
    assert np.trace(f.position_covariance) > 2 * cov0
    truth = (1.0 + 0.2 * 15.9, 2.0 - 0.1 * 15.9)
    miss = np.array([truth[0] - x1, truth[1] - y1])
    assert miss @ np.linalg.solve(f.position_covariance, miss) < GATE_CHI2  # the covariance grew enough
    assert f.update(*truth)  # so the first fix after the dropout passes the gate


def test_reinitialises_after_persistent_rejection():
    f = converged()
    for i in range(MAX_REJECTIONS):
        f.predict(0.1)
        assert not f.update(5.0 + 0.01 * i, 5.0)  # kidnapped: every fix is far from the estimate
        if i < MAX_REJECTIONS - 1:
            assert f.position == pytest.approx((1.0, 2.0), abs=0.1) and f.reinitialisations == 0
    assert f.reinitialisations == 1 and f.consecutive_rejections == 0
    assert f.position == (5.0 + 0.01 * (MAX_REJECTIONS - 1), 5.0) and f.velocity == (0.0, 0.0)
    f.predict(0.1)
    assert f.update(5.05, 5.0)



def test_the_velocity_along_the_heading_drops_the_noise_across_it():
    # A robot driving at 0.2 m/s heading 30 degrees, fixed at 10 Hz with 0.1 m noise: the filter's
    # velocity wanders across the heading; its part along the heading is parallel to it and nearer.
    rng = np.random.default_rng(3)
    yaw, speed = math.radians(30.0), 0.2
    truth = np.array([math.cos(yaw), math.sin(yaw)]) * speed
    f = UwbFilter(sigma_m=0.1)
    raw, along = [], []
    for k in range(300):
        t = 0.1 * k
        if k:
            f.predict(0.1)
        f.update(*(truth * t + rng.normal(0.0, 0.1, 2)))
        if t >= 5.0:
            v, a = np.array(f.velocity), np.array(f.velocity_along(yaw))
            assert abs(a[0] * math.sin(yaw) - a[1] * math.cos(yaw)) < 1e-12  # nothing across
            raw.append(np.linalg.norm(v - truth))
            along.append(np.linalg.norm(a - truth))
    assert np.sqrt(np.mean(np.square(along))) < 0.8 * np.sqrt(np.mean(np.square(raw)))
    message = f.estimate(yaw, 30.0)
    assert (message["vx_mps"], message["vy_mps"]) == pytest.approx(f.velocity_along(yaw))
