"""Noise models of what a robot senses and how its messages travel: UWB fixes, compass, network."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the scenario module pulls in the planner; these modules need only its types
    from testbed.config.scenario import NetworkConfig, UwbConfig

COMPASS_SIGMA_RAD = math.radians(1.0)  # a calibrated IMU/magnetometer yaw indoors
LATENCY_JITTER_FRACTION = 0.1
# The WET robot's ring of short-range sensors (bumper-height IR or ultrasound): what it sees and how well.
PROXIMITY_RANGE_M = 0.3  # surface distance
PROXIMITY_SIGMA_M = 0.01  # per coordinate, distributed mode  # mean of the exponential queueing delay, as a fraction of the latency


@dataclass(frozen=True)
class UwbFix:
    """A UWB position fix as the robot receives it; `outlier` marks a non-line-of-sight fix."""

    x_m: float
    y_m: float
    outlier: bool = False


class UwbSensor:
    """UWB fixes of a true position: dropouts, Gaussian noise and biased NLOS outliers per UwbConfig."""

    def __init__(self, config: UwbConfig, rng: np.random.Generator) -> None:
        """A sensor drawing from `rng` (one generator per sensor keeps runs reproducible)."""
        self.config = config
        self._rng = rng

    @property
    def period_s(self) -> float:
        """Seconds between fixes at the configured rate."""
        return 1.0 / self.config.rate_hz

    def fix(self, x: float, y: float) -> UwbFix | None:
        """A fix of the true position (x, y), or None when this fix drops out."""
        c = self.config
        if self._rng.random() < c.dropout_probability:
            return None
        ex, ey = self._rng.normal(0.0, c.sigma_m, size=2) if c.sigma_m > 0.0 else (0.0, 0.0)
        outlier = bool(self._rng.random() < c.outlier_probability)
        if outlier:
            # A non-line-of-sight path is longer than the direct one: a bias, here in any direction.
            angle = self._rng.uniform(-math.pi, math.pi)
            ex += c.outlier_bias_m * math.cos(angle)
            ey += c.outlier_bias_m * math.sin(angle)
        return UwbFix(float(x + ex), float(y + ey), outlier)


def wrap_angle(angle_rad: float) -> float:
    """The angle in [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


class Compass:
    """Heading sensor (compass/IMU yaw): the true yaw plus Gaussian noise, 1 degree std by default."""

    def __init__(self, rng: np.random.Generator, sigma_rad: float = COMPASS_SIGMA_RAD) -> None:
        """A compass with noise std `sigma_rad` (default COMPASS_SIGMA_RAD, 1 degree)."""
        self.sigma_rad = float(sigma_rad)
        self._rng = rng

    def yaw(self, true_yaw: float) -> float:
        """A noisy reading of `true_yaw`, wrapped to [-pi, pi)."""
        noise = float(self._rng.normal(0.0, self.sigma_rad)) if self.sigma_rad > 0.0 else 0.0
        return wrap_angle(true_yaw + noise)


class Network:
    """Per-message network emulation: drops with drop_probability and a one-way latency.

    The latency is the configured one as a floor plus an exponential queueing delay whose mean is
    LATENCY_JITTER_FRACTION of it (10 ms configured: 10 ms minimum, 11 ms mean; 0 ms: none at all).
    Jittered latencies can reorder messages; a transport that keeps order clamps arrivals itself.
    """

    def __init__(self, config: NetworkConfig, rng: np.random.Generator,
                 jitter_fraction: float = LATENCY_JITTER_FRACTION) -> None:
        """A link drawing from `rng`; `jitter_fraction` 0 gives exactly the configured latency."""
        self.config = config
        self.jitter_fraction = float(jitter_fraction)
        self._rng = rng

    def deliver(self) -> bool:
        """Whether this message arrives (False with drop_probability)."""
        return bool(self._rng.random() >= self.config.drop_probability)

    def latency_s(self) -> float:
        """This message's one-way latency, seconds."""
        base = self.config.latency_ms * 1e-3
        mean_jitter = base * self.jitter_fraction
        return base + (float(self._rng.exponential(mean_jitter)) if mean_jitter > 0.0 else 0.0)

    def arrival_s(self, sent_s: float) -> float | None:
        """When a message sent at `sent_s` arrives, or None when it is dropped."""
        return sent_s + self.latency_s() if self.deliver() else None


class ProximitySensor:
    """Noisy readings of the proximity ring: each point moved by Gaussian noise of `sigma_m` per axis."""

    def __init__(self, rng: np.random.Generator, sigma_m: float = PROXIMITY_SIGMA_M) -> None:
        self._rng = rng
        self.sigma_m = sigma_m

    def read(self, points: list[tuple[float, float]]) -> list[tuple[float, float]]:
        """The points as the sensor reports them."""
        if not points or self.sigma_m <= 0.0:
            return list(points)
        noise = self._rng.normal(0.0, self.sigma_m, size=(len(points), 2))
        return [(float(x + ex), float(y + ey)) for (x, y), (ex, ey) in zip(points, noise, strict=True)]
