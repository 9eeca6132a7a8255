"""Who hears whom in distributed mode: the cell grid, and subscriptions that follow a robot (real Zenoh)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from conftest import publish_until

from testbed.runners.regions import CELL_M, NearEstimates, cell_of, cell_topic, cells_within, robot_of
from testbed.transport.bus import Bus


def test_cells_within_is_exactly_the_cells_the_reach_touches():
    rng = np.random.default_rng(4)
    for _ in range(300):
        x, y = rng.uniform(-3.0, 30.0, 2)
        reach = float(rng.uniform(0.1, 9.0))
        got = cells_within(x, y, reach)
        # Brute force: sample each candidate cell's closest point to (x, y).
        want = set()
        for cx in range(-5, 12):
            for cy in range(-5, 12):
                px = min(max(x, cx * CELL_M), (cx + 1) * CELL_M)
                py = min(max(y, cy * CELL_M), (cy + 1) * CELL_M)
                if math.hypot(px - x, py - y) <= reach:
                    want.add((cx, cy))
        assert got == want
        assert cell_of(x, y) in got


def test_a_robot_within_reach_is_always_heard():
    rng = np.random.default_rng(5)
    reach = 4.5
    for _ in range(2000):
        a = rng.uniform(0.0, 28.0, 2)
        angle, dist = rng.uniform(0.0, 2 * math.pi), rng.uniform(0.0, reach)
        b = a + dist * np.array([math.cos(angle), math.sin(angle)])
        assert cell_of(*b) in cells_within(*a, reach)


def test_topics_name_cell_and_robot():
    topic = cell_topic(cell_of(-0.1, 9.2), "nc3")
    assert topic == "/near/-1_2/nc3"
    assert robot_of(topic) == "nc3"


def _heard(near: NearEstimates, timeout_s: float = 2.0) -> list[str]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = near.drain()
        if got:
            return [robot for robot, _ in got]
        time.sleep(0.02)
    return []


@pytest.fixture
def router():
    with Bus.router("t") as bus:
        yield bus


def test_near_estimates_follow_the_robot(router):
    with Bus.client("t", router.listen) as listener, Bus.client("t", router.listen) as talker:
        near = NearEstimates(listener, reach_m=4.5)
        near.follow(1.0, 1.0)
        assert set(near.boxes) == cells_within(1.0, 1.0, 4.5)
        # A fresh subscription reaches the router a little later: publish until it is heard.
        heard: list[str] = []
        assert publish_until(lambda: talker.publish(cell_topic(cell_of(3.0, 2.0), "nc1"), {"x_m": 3.0}),
                             lambda: heard.extend(r for r, _ in near.drain()) or heard)
        assert set(heard) == {"nc1"}
        far = cell_of(20.0, 20.0)
        talker.publish(cell_topic(far, "nc2"), {"x_m": 20.0})
        assert _heard(near, 0.5) == []
        near.follow(18.0, 19.0)  # the listener drove over there
        assert far in near.boxes and cell_of(1.0, 1.0) not in near.boxes
        heard.clear()
        assert publish_until(lambda: talker.publish(cell_topic(far, "nc2"), {"x_m": 20.0}),
                             lambda: heard.extend(r for r, _ in near.drain()) or heard)
        assert set(heard) == {"nc2"}
        talker.publish(cell_topic(cell_of(1.0, 1.0), "nc1"), {"x_m": 1.0})
        assert _heard(near, 0.5) == []  # the cell it left is no longer heard
        # On a border, small moves keep the subscriptions (hysteresis).
        before = set(near.boxes)
        near.follow(18.0 + 0.3, 19.0 - 0.3)
        assert before <= set(near.boxes)
