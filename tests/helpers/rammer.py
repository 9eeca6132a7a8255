"""Agent plug-ins for the safety tests: a noncooperative robot that rams a WET robot standing still,
and a WET robot that does not evade.

It waits (standing still itself) until the WET robot has stood still for a second, say at a stop,
homes in on it while it keeps standing, and once within COMMIT_M drives straight through the point
where it stood, at top speed, for good: it yields to no robot, only to walls and harvesters.
"""

import math
from dataclasses import replace

from agents import Command, NoncooperativeAgent, Observation, WetAgent
from agents.drive import velocity_command
from agents.orca import orca_velocity

COMMIT_M = 1.2
STILL_S = 1.0
STILL_M = 0.1


class Rammer(NoncooperativeAgent):
    """Drives at a standing WET robot and on through where it stood."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.heading: float | None = None  # committed once close
        self.seen: list[tuple[float, tuple[float, float]]] = []  # (time, where the WET robot was)

    def step(self, observation: Observation, local_time_s: float) -> Command:
        """One control tick."""
        c = self.config
        wet = next((n for n in observation.neighbours if n.id == "wet0"), None)
        if self.heading is None:
            if wet is None:
                return Command()
            # Still: within STILL_M of where it was STILL_S ago (distributed mode sees it through noise).
            self.seen = [(t, p) for t, p in self.seen if local_time_s - t <= STILL_S] + [(local_time_s, wet.position)]
            if local_time_s - self.seen[0][0] < STILL_S - 0.15 or math.dist(self.seen[0][1], wet.position) > STILL_M:
                return Command()
            dx, dy = wet.position[0] - observation.position[0], wet.position[1] - observation.position[1]
            if math.hypot(dx, dy) < COMMIT_M:
                self.heading = math.atan2(dy, dx)
            direction = math.atan2(dy, dx)
        else:
            direction = self.heading
        preferred = (c.orca.max_speed_mps * math.cos(direction), c.orca.max_speed_mps * math.sin(direction))
        velocity = orca_velocity(observation.position, observation.velocity, preferred, (), self.floor, c.orca,
                                 time_step_s=c.control_period_s, include_robots=False)
        return velocity_command(velocity, observation.yaw_rad, c.drive)


class UnguardedWetAgent(WetAgent):
    """The built-in WET agent with its evasion switched off: it never sees a robot as a threat."""

    def __init__(self, **kwargs):
        config = kwargs["config"]
        safety = replace(config.safety, threat_horizon_s=0.0, reciprocal_threat_horizon_s=0.0,
                         oblivious_crowd_gap_m=config.safety.crowd_gap_m)
        super().__init__(**{**kwargs, "config": replace(config, safety=safety)})
