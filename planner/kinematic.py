"""The kinematic motion-time model: what a differential drive really spends on a leg.

The paper's model is distance over speed. The testbed's WET robot (agents/wet.py, agents/drive.py)
also turns in place at every stop to face each beam, turns before it sets off when the way out lies
more than `turn_in_place_rad` off its heading, speeds up and slows down, and creeps the last
decimetres to its anchor. This model prices each of those from the robot's own limits:

- a turn in place by theta: the yaw rate is heading_gain * error capped at max_omega_rps, so
  max(0, theta - w/k) / w saturated, then control periods that each shrink the error by
  1 - k * period down to the tolerance, plus one control period to notice;
- setting off at an angle phi: the turn in place down to turn_in_place_rad, then arcs;
- a corner of a path round obstacles: the same as setting off, at the corner's turn;
- speeding up: v / 2a (a = the wheels' acceleration) once per leg;
- cruising below top speed: the agent adds noise of sigma s to its preferred velocity (agents.wet,
  `noise_mps`) and the drive clips the result at top speed, so on average the robot makes
  v - s / sqrt(2 pi) - s^2 / 2v along its way (the lost forward half of the noise, and the sideways
  part's cosine);
- a turn in place at setting off starts a control period after the decision and spins the wheels
  up at their acceleration: one period plus half the spin-up time, beyond the turn itself;
- the approach: within approach_m the speed falls in proportion to the distance, so the last
  approach_m take approach_m / v * ln(approach_m / arrival_m) instead of approach_m / v;
- traffic: noncooperative robots now and then hold the robot up on its way (the logs show the
  hold-ups on legs, never at stops: a stop's dwell is the same with or without robots about). Their
  expected cost is a fraction of the driving time proportional to the robots' density on the free
  floor, `traffic_fraction`: HOLD_UP_M2 * robots / free area. HOLD_UP_M2 is a cross-section times
  a relative speed times the mean hold-up, measured as one number (BENCHMARKS.md, "The motion
  models").

In the search (motion_times) a robot's headings at a stop are not known yet: a leg is charged the
expected departure and arrival turns (headings uniform). The plan's own legs (legs_s) use the
headings it has: the last beam at the stop it leaves, the first beam at the stop it reaches, and
the turns between that stop's beams (counted in the leg that arrives there).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

# The expected driving time lost to hold-ups, per robot per square metre of free floor: measured on
# paper20's reciprocal robots over 20 centralized rounds (two plans, 10 seeds each, BENCHMARKS.md).
HOLD_UP_M2 = 1.4


@dataclass(frozen=True)
class Kinematics:
    """The drive's limits the model prices (defaults: agents.drive.DriveLimits and agents.wet.WetConfig)."""

    max_omega_rps: float = 1.5
    heading_gain: float = 3.0
    heading_tolerance_rad: float = math.radians(2.0)
    turn_in_place_rad: float = math.radians(45.0)
    accel_mps2: float = 1.0
    approach_m: float = 0.3
    arrival_m: float = 0.1
    control_period_s: float = 0.1
    noise_mps: float = 0.01
    axle_m: float = 0.23
    traffic: float = 0.0  # expected fraction of driving time lost to hold-ups (traffic_fraction)

    def cruise_mps(self, speed_mps: float) -> float:
        """The mean forward speed of a robot told speed_mps, its velocity noise clipped at that speed."""
        s = self.noise_mps
        return speed_mps - s / math.sqrt(2.0 * math.pi) - s * s / (2.0 * speed_mps)

    def turn_s(self, angle_rad: float) -> float:
        """Time to turn in place by angle_rad to within the heading tolerance."""
        theta = abs(angle_rad)
        if theta <= self.heading_tolerance_rad:
            return 0.0
        knee = self.max_omega_rps / self.heading_gain
        saturated = max(0.0, theta - knee) / self.max_omega_rps
        # Below the knee each control period takes the error down by the factor 1 - gain * period.
        shrink = max(1e-9, 1.0 - self.heading_gain * self.control_period_s)
        ticks = math.log(min(theta, knee) / self.heading_tolerance_rad) / -math.log(shrink) if shrink < 1 else 0.0
        return saturated + ticks * self.control_period_s + self.control_period_s

    def set_off_s(self, angle_rad: float) -> float:
        """Time lost setting off (or rounding a corner) angle_rad off the heading: the turn in place."""
        theta = abs(angle_rad)
        if theta <= self.turn_in_place_rad:
            return 0.0
        spin_up = self.max_omega_rps * self.axle_m / 2.0 / self.accel_mps2
        return (theta - self.turn_in_place_rad) / self.max_omega_rps + self.control_period_s + spin_up / 2.0

    def drive_overhead_s(self, speed_mps: float) -> float:
        """Speeding up, braking and the slow approach, beyond length over speed, per leg."""
        ramp = speed_mps / (2.0 * self.accel_mps2)  # reaching top speed takes v / a over v^2 / 2a
        a, r = self.approach_m, self.arrival_m
        # The leg ends r short of its goal; within a of it the speed falls as the distance.
        approach = a / speed_mps * (math.log(a / r) - 1.0) if 0.0 < r < a else -r / speed_mps
        return ramp + approach

    def cruise_factor(self, speed_mps: float) -> float:
        """How much longer a leg's length takes at the cruise speed, held up by traffic, than at speed_mps."""
        return speed_mps / self.cruise_mps(speed_mps) * (1.0 + self.traffic)

    def expected_leg_s(self, speed_mps: float) -> float:
        """A leg's time beyond its length over the cruise speed when its headings are not known (uniform)."""
        angles = np.linspace(0.0, math.pi, 181)
        departure = float(np.mean([self.set_off_s(a) for a in angles]))
        arrival = float(np.mean([self.turn_s(a) for a in angles]))
        return departure + arrival + self.drive_overhead_s(speed_mps)


def traffic_fraction(robots: int, free_area_m2: float) -> float:
    """The expected fraction of driving time that `robots` noncooperative robots on `free_area_m2`
    of floor cost in hold-ups."""
    return HOLD_UP_M2 * robots / free_area_m2 if robots > 0 else 0.0


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def leg_times_s(kin: Kinematics, speed_mps: float, legs: Sequence[np.ndarray],
                headings: Sequence[Sequence[float]]) -> np.ndarray:
    """Each leg's time: `legs[i]` its polyline (start, corners, end), `headings[j]` the beam headings
    (radians, in the order they are served) at stop j (stop 0 the start: [0.0], the last the return)."""
    out = np.zeros(len(legs))
    for i, leg in enumerate(legs):
        pts = np.asarray(leg, float).reshape(-1, 2)
        seg = np.diff(pts, axis=0)
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        keep = lengths > 1e-9
        seg, lengths = seg[keep], lengths[keep]
        if not len(seg):
            continue
        directions = np.arctan2(seg[:, 1], seg[:, 0])
        leaving = headings[i][-1] if headings[i] else directions[0]
        t = kin.set_off_s(_wrap(directions[0] - leaving))
        t += sum(kin.set_off_s(_wrap(b - a)) for a, b in zip(directions[:-1], directions[1:], strict=True))
        t += float(lengths.sum()) / speed_mps * kin.cruise_factor(speed_mps) + kin.drive_overhead_s(speed_mps)
        arriving = list(headings[i + 1]) if i + 1 < len(headings) else []
        previous = directions[-1]
        for heading in arriving:  # to the first beam, then from beam to beam
            t += kin.turn_s(_wrap(heading - previous))
            previous = heading
        out[i] = t
    return out
