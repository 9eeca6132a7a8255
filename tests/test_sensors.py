"""Clocks, timers and per-process seeds; UWB, compass and network noise models."""

import math
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT

from testbed.config.scenario import ClockConfig, NetworkConfig, UwbConfig
from testbed.sim.clocks import LocalClock, Timer, clock_seed
from testbed.sim.sensors import COMPASS_SIGMA_RAD, Compass, Network, UwbFix, UwbSensor, wrap_angle


def _binomial_ok(count: int, n: int, p: float, z: float = 4.5) -> bool:
    return abs(count - n * p) <= z * math.sqrt(n * p * (1.0 - p)) + 1.0


# --- clocks ----------------------------------------------------------------------------------


def test_local_and_sim_are_inverse():
    clock = LocalClock(offset_s=-0.037, drift_ppm=83.0)
    for t in (0.0, 0.1, 12.345, 1800.0):
        assert clock.sim(clock.local(t)) == pytest.approx(t, abs=1e-12)
        assert clock.local(clock.sim(t)) == pytest.approx(t, abs=1e-12)
    assert clock.local(0.0) == -0.037
    assert clock.local(1000.0) - clock.local(0.0) == pytest.approx(1000.0 * (1.0 + 83e-6))


def test_drawn_clocks_stay_within_bounds_and_fill_them():
    config = ClockConfig(offset_ms_max=50.0, drift_ppm_max=100.0, jitter_ms=2.0)
    rng = np.random.default_rng(3)
    clocks = [LocalClock.draw(config, rng) for _ in range(2000)]
    offsets = np.array([c.offset_s for c in clocks])
    drifts = np.array([c.drift_ppm for c in clocks])
    assert np.all(np.abs(offsets) <= 0.050) and np.all(np.abs(drifts) <= 100.0)
    assert offsets.min() < -0.045 and offsets.max() > 0.045
    assert drifts.min() < -90.0 and drifts.max() > 90.0
    assert abs(offsets.mean()) < 0.003 and abs(drifts.mean()) < 5.0
    assert all(c.jitter_s == 0.002 for c in clocks)
    perfect = LocalClock.draw(ClockConfig(0.0, 0.0, 0.0), rng)
    assert perfect == LocalClock() and perfect.local(5.0) == 5.0


def test_clocks_and_timers_are_deterministic_from_a_seed():
    def draw(seed):
        rng = np.random.default_rng(seed)
        clock = LocalClock.draw(ClockConfig(), rng)
        timer = Timer(clock, 0.1, rng)
        return clock, [timer.advance() for _ in range(50)]

    assert draw(11) == draw(11)
    assert draw(11) != draw(12)


def test_timer_mean_period_and_jitter_on_the_local_clock():
    clock = LocalClock(offset_s=0.02, drift_ppm=-70.0, jitter_s=0.002)
    timer = Timer(clock, 0.1, np.random.default_rng(5))
    ticks = np.array([timer.advance() for _ in range(10_001)])
    intervals = np.diff(ticks)
    # Jitter does not accumulate: the span is n periods up to two ticks' errors.
    assert (ticks[-1] - ticks[0]) / 10_000 == pytest.approx(0.1, abs=1e-5)
    assert intervals.std() == pytest.approx(math.sqrt(2.0) * 0.002, rel=0.05)
    assert np.all(intervals >= 0.0)
    assert timer.ticks == 10_001
    assert abs(ticks[0] - clock.local(0.0)) < 5 * 0.002


def test_timer_never_goes_backwards_with_large_jitter():
    timer = Timer(LocalClock(jitter_s=0.2), 0.1, np.random.default_rng(0))
    ticks = np.array([timer.advance() for _ in range(2000)])
    assert np.all(np.diff(ticks) >= 0.0)
    assert (ticks[-1] - ticks[0]) / 1999 == pytest.approx(0.1, abs=1e-3)


def test_timer_ticks_map_back_to_simulated_time():
    clock = LocalClock(offset_s=-0.04, drift_ppm=100.0, jitter_s=0.0)
    timer = Timer(clock, 0.1, np.random.default_rng(1))
    assert timer.next_local_s == clock.local(0.0) and timer.next_sim_s == pytest.approx(0.0)
    # A fast clock ticks early in simulated time: 10,000 local periods are 1000 s / (1 + 100 ppm).
    sims = []
    for _ in range(10_001):
        sims.append(timer.next_sim_s)
        timer.advance()
    assert sims[-1] - sims[0] == pytest.approx(1000.0 / (1.0 + 100e-6), abs=1e-9)
    assert sims[-1] - sims[0] == pytest.approx(1000.0 - 0.1, abs=1e-3)


def test_timer_in_a_physics_loop():
    """A loop stepping 240 Hz simulated time sees each tick once, in the step where it falls due."""
    clock = LocalClock(offset_s=0.013, drift_ppm=-100.0, jitter_s=0.002)
    timer = Timer(clock, 0.1, np.random.default_rng(2))
    dt = 1.0 / 240.0
    seen = []
    for k in range(240 * 60):
        sim_now = k * dt
        assert timer.due_at_sim(sim_now) == (timer.next_sim_s <= sim_now + 1e-12)
        for tick in timer.pop_until_sim(sim_now):
            assert sim_now - dt < clock.sim(tick) <= sim_now + 1e-12 or k == 0
            seen.append(tick)
        assert not timer.due_at_sim(sim_now)
    # 60 s simulated on a slow clock: 59.994 local seconds, about 600 ticks (the first at local 0).
    assert abs(len(seen) - 600) <= 1
    assert np.all(np.diff(seen) >= 0.0)


def test_timer_rejects_a_non_positive_period():
    with pytest.raises(ValueError):
        Timer(LocalClock(), 0.0, np.random.default_rng(0))


def test_clock_seed_is_the_same_in_another_process(no_leftover_processes):
    names = ["physics", "wet0", "nc3"]
    here = [clock_seed(42, name) for name in names]
    code = ("import sys; from testbed.sim.clocks import clock_seed; "
            f"print(*[clock_seed(42, n) for n in {names!r}])")
    env = dict(os.environ, PYTHONHASHSEED="12345")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                         text=True, check=True, timeout=120).stdout.split()
    assert [int(v) for v in out] == here
    assert len(set(here)) == 3 and clock_seed(43, "wet0") != clock_seed(42, "wet0")
    assert all(0 <= s < 2**64 for s in here)
    np.random.default_rng(here[0])


# --- UWB -------------------------------------------------------------------------------------


def test_uwb_rates_noise_and_outliers():
    config = UwbConfig(sigma_m=0.10, outlier_probability=0.02, outlier_bias_m=0.5,
                       dropout_probability=0.02)
    sensor = UwbSensor(config, np.random.default_rng(7))
    n = 40_000
    fixes = [sensor.fix(2.0, 3.0) for _ in range(n)]
    got = [f for f in fixes if f is not None]
    assert _binomial_ok(n - len(got), n, 0.02)
    flagged = [f for f in got if f.outlier]
    assert _binomial_ok(len(flagged), len(got), 0.02)
    clean = np.array([(f.x_m - 2.0, f.y_m - 3.0) for f in got if not f.outlier])
    assert np.abs(clean.mean(axis=0)).max() < 0.003
    assert clean.std(axis=0) == pytest.approx([0.10, 0.10], rel=0.03)
    bias = np.array([math.hypot(f.x_m - 2.0, f.y_m - 3.0) for f in flagged])
    assert np.median(bias) == pytest.approx(0.5, abs=0.04)
    assert bias.min() > 0.5 - 5 * 0.10
    # Outliers point every way, not along one axis.
    angles = np.array([math.atan2(f.y_m - 3.0, f.x_m - 2.0) for f in flagged])
    assert abs(np.cos(angles).mean()) < 0.15 and abs(np.sin(angles).mean()) < 0.15


def test_uwb_without_noise_and_determinism():
    perfect = UwbSensor(UwbConfig(sigma_m=0.0, outlier_probability=0.0, dropout_probability=0.0),
                        np.random.default_rng(0))
    assert perfect.fix(1.25, -0.5) == UwbFix(1.25, -0.5, False)
    assert perfect.period_s == pytest.approx(0.1)
    a = UwbSensor(UwbConfig(), np.random.default_rng(9))
    b = UwbSensor(UwbConfig(), np.random.default_rng(9))
    assert [a.fix(1.0, 1.0) for _ in range(500)] == [b.fix(1.0, 1.0) for _ in range(500)]
    always = UwbSensor(UwbConfig(dropout_probability=1.0), np.random.default_rng(0))
    assert all(always.fix(0.0, 0.0) is None for _ in range(100))


# --- compass and network ---------------------------------------------------------------------


def test_compass_noise_and_wrap():
    assert COMPASS_SIGMA_RAD == pytest.approx(math.radians(1.0))
    compass = Compass(np.random.default_rng(4))
    errors = np.array([wrap_angle(compass.yaw(0.7) - 0.7) for _ in range(20_000)])
    assert errors.std() == pytest.approx(math.radians(1.0), rel=0.03)
    assert abs(errors.mean()) < math.radians(0.05)
    near_pi = [compass.yaw(math.pi - 1e-4) for _ in range(1000)]
    assert all(-math.pi <= v < math.pi for v in near_pi)
    assert Compass(np.random.default_rng(0), sigma_rad=0.0).yaw(3 * math.pi) == pytest.approx(-math.pi)


def test_network_drops_and_latency():
    net = Network(NetworkConfig(latency_ms=10.0, drop_probability=0.01), np.random.default_rng(8))
    n = 40_000
    delivered = sum(net.deliver() for _ in range(n))
    assert _binomial_ok(n - delivered, n, 0.01)
    latencies = np.array([net.latency_s() for _ in range(n)])
    assert latencies.min() >= 0.010
    assert latencies.mean() == pytest.approx(0.011, rel=0.02)
    exact = Network(NetworkConfig(latency_ms=10.0, drop_probability=0.0), np.random.default_rng(0),
                    jitter_fraction=0.0)
    assert exact.latency_s() == 0.010 and exact.arrival_s(2.0) == pytest.approx(2.010)
    assert Network(NetworkConfig(latency_ms=0.0), np.random.default_rng(0)).latency_s() == 0.0
    lossy = Network(NetworkConfig(drop_probability=1.0), np.random.default_rng(0))
    assert lossy.arrival_s(1.0) is None
