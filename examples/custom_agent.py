"""An agent plug-in: a WET robot that halves its speed whenever another robot is within a metre.

Name it in the scenario, and it runs wherever the WET robot runs: in the centralized loop, or in the
WET robot's own process in distributed mode:

    [wet_robot]
    agent = "custom_agent.py:CautiousWetAgent"    # a file path is relative to the scenario file

This script writes such a scenario next to itself in a temporary folder and runs one distributed round:

    .venv/bin/python examples/custom_agent.py
"""

import math
import os
import tempfile
from pathlib import Path

import testbed
from agents import Command, Observation, WetAgent

CAUTION_M = 1.0


class CautiousWetAgent(WetAgent):
    """The built-in WET agent, at half speed near other robots."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.pid = os.getpid()  # where it runs: the WET robot's own process in distributed mode

    def step(self, observation: Observation, local_time_s: float) -> Command:
        """The built-in command, slowed while a neighbour is within CAUTION_M."""
        command = super().step(observation, local_time_s)
        near = any(math.dist(n.position, observation.position) < CAUTION_M for n in observation.neighbours)
        return Command(command.v_mps * 0.5, command.omega_rps) if near else command


SCENARIO = """
name = "cautious"
seed = 4
[area]
size_m = [5.0, 5.0]
[wet_robot]
start = [0.5, 0.5]
agent = "custom_agent.py:CautiousWetAgent"
[harvesters]
positions = [[1.5, 2.0], [3.5, 3.0], [4.0, 1.5]]
[noncooperative]
count = 2
"""


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "custom_agent.py").write_text(Path(__file__).read_text())
        (folder / "cautious.toml").write_text(SCENARIO)
        scenario = testbed.load_scenario(folder / "cautious.toml")
        check = testbed.check_agent(role="wet", scenario=scenario)
        print(f"check_agent: {check.agent} passed ({len(check.events)} events, done={check.done})")
        plan = testbed.make_plan(scenario)
        record = testbed.run_round(scenario, plan, mode="distributed", log=folder / "round.mcap")
        print(f"distributed round with {check.agent}: completed {record.completed}, mission "
              f"{record.mission_s:.1f} s (planned {plan.total_s:.1f} s), satisfied {sum(record.satisfied)}/"
              f"{len(record.satisfied)}, WET-robot collisions {record.collisions['wet_robot']}")
        print("processes: " + ", ".join(f"{name} {pid}" for name, pid in record.processes))


if __name__ == "__main__":
    main()
