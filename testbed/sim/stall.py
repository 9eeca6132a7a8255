"""Whether a round is getting anywhere: the WET robot dwelling, raising events, or nearing its goal.

A round can stop making progress without anything failing: the WET robot pinned against another
robot, an ORCA deadlock, a robot that dithers in place. Waiting out `testbed.max_round_s` for that
wastes half an hour of a sweep; `StallWatch` says after `testbed.stall_s` instead.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

Vec = tuple[float, float]

IMPROVE_M = 0.1  # getting this much closer to the goal than ever since the last event is progress


class StallWatch:
    """Tracks the WET robot's progress from its events and its true position."""

    def __init__(self, anchors: Sequence[Vec], start: Vec, stall_s: float) -> None:
        self.anchors: list[Vec] = [(float(a[0]), float(a[1])) for a in anchors]
        self.start: Vec = (float(start[0]), float(start[1]))
        self.stall_s = stall_s
        self.goal_stop = 0  # index of the stop the robot is heading for or at; len(anchors): home
        self.dwelling = False
        self.mark_s = 0.0  # simulated time of the latest progress
        self.best_m = math.inf  # least distance to the goal since the latest event
        self.home = False  # arrived back at the start after its last stop

    @property
    def goal(self) -> Vec:
        """Where the WET robot should be heading: its stop's anchor, or the start."""
        return self.anchors[self.goal_stop] if self.goal_stop < len(self.anchors) else self.start

    def event(self, kind: str, stop: int | None, detail: str, t_s: float) -> None:
        """An agent event: always progress; it may change the goal."""
        self.mark_s, self.best_m = t_s, math.inf
        if stop is None:
            # Back at the start: nothing more to make progress on (a fleet's other robots may go on).
            self.home = self.home or (kind == "arrive" and self.goal_stop >= len(self.anchors))
            return
        self.dwelling = kind == "dwell_start"
        # After the last dwell of a stop the next stop is the goal; until another dwell_start follows.
        self.goal_stop = stop + 1 if kind == "dwell_end" and detail != "interrupted" else stop

    def stalled(self, position: Vec, t_s: float) -> bool:
        """Whether no progress has been made for stall_s (never while dwelling, nor once home)."""
        if self.home:
            return False
        distance = math.dist(position, self.goal)
        if self.dwelling or distance < self.best_m - IMPROVE_M:
            self.mark_s, self.best_m = t_s, min(distance, self.best_m)
            return False
        return t_s - self.mark_s > self.stall_s
