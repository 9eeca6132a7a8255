"""Who hears whose estimate in distributed mode: the floor cut into square cells, one Zenoh key per cell.

A robot publishes its estimate on its own cell's key (besides the log topic `/robots/<id>/estimate`,
which only the physics server's log reads) and subscribes to every cell within its reach, so the
router forwards an estimate only to robots that could use it: ORCA ignores robots farther than its
neighbour distance. Every robot hearing every other grows with the square of the robots (40 robots at
5 Hz: 8,000 deliveries a second); by cells, with the reach to its neighbours instead.
"""

from __future__ import annotations

import math

from testbed.transport.bus import BusLike, MailboxLike

CELL_M = 4.5  # ORCA's 4 m neighbour distance and a margin: a robot's reach touches about 8 cells
# A cell is dropped only this far beyond the reach, so a robot on a border does not flap.
HYSTERESIS_M = 0.5

Cell = tuple[int, int]


def cell_of(x: float, y: float, cell_m: float = CELL_M) -> Cell:
    """The cell holding the point (x, y)."""
    return math.floor(x / cell_m), math.floor(y / cell_m)


def cells_within(x: float, y: float, reach_m: float, cell_m: float = CELL_M) -> set[Cell]:
    """Every cell with a point within `reach_m` of (x, y)."""
    out = set()
    for cx in range(math.floor((x - reach_m) / cell_m), math.floor((x + reach_m) / cell_m) + 1):
        dx = max(cx * cell_m - x, 0.0, x - (cx + 1) * cell_m)
        for cy in range(math.floor((y - reach_m) / cell_m), math.floor((y + reach_m) / cell_m) + 1):
            dy = max(cy * cell_m - y, 0.0, y - (cy + 1) * cell_m)
            if dx * dx + dy * dy <= reach_m * reach_m:
                out.add((cx, cy))
    return out


def cell_topic(cell: Cell, robot_id: str) -> str:
    """The topic a robot in `cell` publishes its estimate on for the robots near it."""
    return f"/near/{cell[0]}_{cell[1]}/{robot_id}"


def robot_of(topic: str) -> str:
    """The robot that published on a cell topic."""
    return topic.rsplit("/", 1)[1]


class NearEstimates:
    """One robot's subscriptions to the cells within its reach, moved as the robot moves."""

    def __init__(self, bus: BusLike, reach_m: float, cell_m: float = CELL_M) -> None:
        """Follow nothing yet; `bus` is anything with the Bus's mailbox and close_mailbox."""
        self.bus = bus
        self.reach_m = reach_m
        self.cell_m = cell_m
        self.boxes: dict[Cell, MailboxLike] = {}

    def follow(self, x: float, y: float) -> None:
        """Subscribe to the cells now within reach of (x, y); leave those clearly out of it."""
        keep = cells_within(x, y, self.reach_m + HYSTERESIS_M, self.cell_m)
        for cell in [c for c in self.boxes if c not in keep]:
            self.bus.close_mailbox(self.boxes.pop(cell))
        for cell in cells_within(x, y, self.reach_m, self.cell_m) - self.boxes.keys():
            self.boxes[cell] = self.bus.mailbox(f"/near/{cell[0]}_{cell[1]}/*")

    def drain(self) -> list[tuple[str, dict]]:
        """Every estimate arrived from the cells followed, as (robot id, message)."""
        return [(robot_of(topic), msg) for box in self.boxes.values() for topic, msg in box.drain()]
