"""Robot agents, identical in centralized and distributed mode.

An agent is a plain object: `step(observation, local_time_s) -> Command`, `drain_events()` and, for the
WET robot, `done`. A plug-in agent class is constructed with the same keyword arguments as the
built-in `WetAgent` or `NoncooperativeAgent` (docs/api.md).
"""

from agents.interface import Agent, AgentEvent, Command, Disc, Floor, Neighbour, Observation
from agents.noncooperative import NoncooperativeAgent, WanderConfig
from agents.wet import Dwell, Stop, WetAgent, WetConfig

__all__ = ["Agent", "AgentEvent", "Command", "Disc", "Dwell", "Floor", "Neighbour", "NoncooperativeAgent",
           "Observation", "Stop", "WanderConfig", "WetAgent", "WetConfig"]
