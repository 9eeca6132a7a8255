"""A round rebuilt from its MCAP log alone: the one place that reads measurements out of a log.

`wetbed run` builds its report through `record_from_log` whenever it writes a log, and `wetbed replay`
does the same from the file, so for a complete log the two reports are equal by construction; HIL
refits its models from what `measurements` reads here.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from planner.hil import Measurements
from testbed.log.messages import (
    Collisions,
    Estimate,
    HarvesterEnergy,
    HarvesterPower,
    RoundEvent,
    RoundSummary,
    UwbFix,
)
from testbed.log.reader import Log
from testbed.log.report import Event, RoundRecord, leg_points, leg_spans, tours

SUMMARY_TOPIC = RoundSummary.TOPIC


def uwb_rmse(log: Log) -> dict[str, float] | None:
    """RMS position error of the UWB fixes the robots received and of their filtered estimates,
    against the true poses interpolated at each message's time (None when no robot used UWB)."""
    errors: dict[str, list[float]] = {"raw": [], "filtered": []}
    for robot_id in log.robot_ids():
        truth = log.poses(robot_id)
        if len(truth) < 2:
            continue
        for kind, msgs in (("raw", log.typed(UwbFix.topic(robot_id), UwbFix)),
                           ("filtered", log.typed(Estimate.topic(robot_id), Estimate))):
            if not msgs:
                continue
            t = np.array([ts for ts, _ in msgs])
            x = np.array([m.x_m for _, m in msgs])
            y = np.array([m.y_m for _, m in msgs])
            dx = x - np.interp(t, truth[:, 0], truth[:, 1])
            dy = y - np.interp(t, truth[:, 0], truth[:, 2])
            errors[kind].extend((dx * dx + dy * dy).tolist())
    if not errors["raw"]:
        return None
    return {k: math.sqrt(float(np.mean(v))) if v else 0.0 for k, v in errors.items()}


def record_from_log(log: Log) -> RoundRecord:
    """The round's record from its log: plan, events, energy, and the physics' summary."""
    plans = log.topic("/plan")
    if not plans:
        raise ValueError(f"{log.path}: no /plan message: not a wetbed round log, or cut before it began")
    plan = plans[0][1]
    events = tuple(Event(t, m.event, m.stop, m.detail, m.robot) for t, m in log.typed(RoundEvent.TOPIC, RoundEvent))
    energies = log.typed(HarvesterEnergy.TOPIC, HarvesterEnergy)
    energy = np.asarray(energies[-1][1].energy_j, float) if energies else np.zeros(0)
    summaries = log.typed(SUMMARY_TOPIC, RoundSummary)
    # A log cut before its first summary: what the other topics say, and zeros.
    summary = summaries[-1][1] if summaries else RoundSummary(
        round=1, completed=False, fault=None, collisions=Collisions(0, 0), min_clearance_m=0.0,
        requirement_j=(0.0,) * len(energy), sim_s=log.last_time_s or 0.0, wall_s=0.0)
    final = bool(events) and events[-1].kind in ("end", "fault")
    completed = bool(summary.completed) and final
    fault = summary.fault
    if not final:
        fault = (f"the log ends at {log.last_time_s or 0.0:.1f} s simulated, before the round did "
                 f"(its writer stopped: the run was killed or crashed)")
    return RoundRecord(
        round=int(summary.round), plan=plan, events=events, energy_j=energy,
        requirement_j=np.asarray(summary.requirement_j, float), collisions=summary.collisions.to_json(),
        min_clearance_m=float(summary.min_clearance_m), sim_s=float(summary.sim_s), wall_s=float(summary.wall_s),
        completed=completed, fault=fault, processes=tuple((p.name, int(p.pid)) for p in summary.processes),
        log=str(log.path), uwb_rmse_m=uwb_rmse(log), replans=summary.replans)


def _xy(point: Sequence[float]) -> tuple[float, float]:
    """A plan's point (x, y) as a pair."""
    return point[0], point[1]


def measurements(log: Log, harvesters: np.ndarray, half_width_rad: float | None = None) -> Measurements:
    """What HIL refits its models from: every leg's measured time and driven path (a fleet's: every
    robot's), and the received and harvested power of every harvester inside the beam against its
    true distance. In a fleet's round a sample counts only where exactly one WET robot's beam (half
    width `half_width_rad`, needed then) holds the harvester: the power is then that robot's alone."""
    record = record_from_log(log)
    legs: list[tuple] = []
    paths: list[np.ndarray] = []
    for robot, tour in tours(record.plan):
        truth = log.poses(robot)
        spans = leg_spans(record, robot)
        ends = leg_points(tour)
        legs += [(_xy(ends[i][0]), _xy(ends[i][1]), b - a) for i, (a, b) in enumerate(spans)]
        paths += [truth[(truth[:, 0] >= a) & (truth[:, 0] <= b), 1:3] for a, b in spans]
    samples = log.typed(HarvesterPower.TOPIC, HarvesterPower)
    h = np.asarray(harvesters, float).reshape(-1, 2)
    robots = record.robots
    poses = [log.poses(robot) for robot in robots]
    if not samples or any(len(p) < 2 for p in poses) or not len(h):
        return Measurements(legs=tuple(legs), paths=tuple(paths))
    t = np.array([ts for ts, _ in samples])
    p_in = np.array([m.p_in_w for _, m in samples], float)
    p_dc = np.array([m.p_dc_w for _, m in samples], float)
    # Logs from before the radio model carry no line of sight: every link was open.
    los = np.array([m.los if len(m.los) else (True,) * len(m.p_in_w) for _, m in samples], bool)
    at = [_pose_at(p, t) for p in poses]  # each robot's (x, y, yaw) at every sample, (S,)
    if len(robots) == 1:
        owner = np.zeros(p_in.shape, int)
        seen = p_in > 0
    else:
        if half_width_rad is None:
            raise ValueError("a fleet's measurements need the beam's half width")
        inside = np.stack([_in_beam(x, y, yaw, h, half_width_rad) for x, y, yaw in at])  # (R, S, K)
        owner = np.argmax(inside, axis=0)
        seen = (p_in > 0) & (inside.sum(axis=0) == 1)
    xs = np.stack([x for x, _, _ in at])[owner, np.arange(len(t))[:, None]]  # (S, K): the owner's x
    ys = np.stack([y for _, y, _ in at])[owner, np.arange(len(t))[:, None]]
    d = np.hypot(h[None, :, 0] - xs, h[None, :, 1] - ys)
    tx = np.stack([xs, ys], axis=-1)
    rx = np.broadcast_to(h[None, :, :], (*d.shape, 2))
    return Measurements(legs=tuple(legs), distances_m=d[seen], p_in_w=p_in[seen], p_dc_w=p_dc[seen],
                        paths=tuple(paths), los=los[seen], tx_xy=tx[seen], rx_xy=rx[seen])


def beams_holding(log: Log, robots: Sequence[str], harvesters: np.ndarray, half_width_rad: float,
                  t: np.ndarray) -> np.ndarray:
    """Whether each robot's beam holds each harvester at times t, by the robots' true poses: (R, S, K)."""
    h = np.asarray(harvesters, float).reshape(-1, 2)
    return np.stack([_in_beam(*_pose_at(log.poses(robot), t), h, half_width_rad) for robot in robots])


def _pose_at(truth: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A robot's true x, y and yaw interpolated at times t (yaw unwrapped first)."""
    return (np.interp(t, truth[:, 0], truth[:, 1]), np.interp(t, truth[:, 0], truth[:, 2]),
            np.interp(t, truth[:, 0], np.unwrap(truth[:, 3])))


def _in_beam(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, h: np.ndarray, half_rad: float) -> np.ndarray:
    """Whether each harvester (K, 2) lies in the beam of a transmitter at each (x, y, yaw) (S,): (S, K)."""
    dx, dy = h[None, :, 0] - x[:, None], h[None, :, 1] - y[:, None]
    d = np.hypot(dx, dy)
    return dx * np.cos(yaw)[:, None] + dy * np.sin(yaw)[:, None] >= d * math.cos(half_rad) - 1e-12


@dataclass(frozen=True)
class Message:
    """One logged message to publish again."""

    t_s: float
    topic: str
    msg: dict


def timeline(log: Log) -> list[Message]:
    """Every message of the log in log-time order."""
    out = [Message(t, topic, msg) for topic, msgs in log.messages.items() for t, msg in msgs]
    out.sort(key=lambda m: m.t_s)
    return out


def republish(log: Log, publish: Callable[[str, dict], None], speed: float = 1.0,
              sleep: Callable[[float], None] = time.sleep, progress: Callable[[float], None] | None = None) -> int:
    """Publish every message again at its original pace divided by `speed`; how many were sent."""
    messages = timeline(log)
    if not messages:
        return 0
    wall0 = time.monotonic()
    t0 = messages[0].t_s
    for count, m in enumerate(messages, start=1):
        ahead = (m.t_s - t0) / speed - (time.monotonic() - wall0)
        if ahead > 0:
            sleep(ahead)
        publish(m.topic, m.msg)
        if progress is not None and count % 200 == 0:
            progress(m.t_s)
    return len(messages)
