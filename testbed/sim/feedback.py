"""The harvesters' side of feedback: each reads its stored energy every period, quantises it, and
sends it over its own radio, where a report may be lost and arrives late ([harvesters.feedback]).

Runs beside the physics (it reads the true energy): in the centralized loop, and in the physics server
of a distributed round, which publishes what arrives on the bus. Reports of one harvester are spread
over the period by a phase drawn from the seed, as independent devices' would be.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from agents.interface import Report
from testbed.config.scenario import Feedback

_STREAM = 17_403


def quantise_down(energy_j: np.ndarray | float, requirement_j: float, bits: int) -> np.ndarray:
    """Energy as a report carries it: down to a level of 2^bits over [0, 2 x requirement_j]. The
    requirement is a level, so a full harvester never reads short."""
    levels = 2 ** bits
    step = 2.0 * requirement_j / levels
    return np.minimum(np.floor(np.asarray(energy_j, float) / step + 1e-9), levels - 1) * step


class Reporter:
    """Every harvester's reports: made at their reading times, dropped or delayed, delivered when due."""

    def __init__(self, config: Feedback, requirement_j: float, count: int, seed: int):
        self.config = config
        self.requirement_j = requirement_j
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, _STREAM]))
        self._next = self.rng.uniform(0.0, config.period_s, count)  # each harvester's next reading
        self._pending: list[tuple[float, int, Report]] = []  # (arrival, sequence, report)
        self._sent = 0
        self.lost = 0

    def read(self, t_s: float, energy_j: np.ndarray) -> None:
        """Take every reading due by t_s from the harvesters' energies now."""
        c = self.config
        due = np.nonzero(self._next <= t_s + 1e-12)[0]
        if not len(due):
            return
        values = quantise_down(np.asarray(energy_j, float)[due], self.requirement_j, c.bits)
        for k, value in zip(due, values, strict=True):
            stamp = float(t_s)
            # The next reading a period after the one due (a reading missed between two calls is gone).
            self._next[k] += c.period_s * (math.floor((t_s - self._next[k]) / c.period_s) + 1)
            if self.rng.random() < c.drop_probability:
                self.lost += 1
                continue
            self._sent += 1
            heapq.heappush(self._pending, (stamp + c.latency_ms / 1000.0, self._sent, Report(int(k), float(value), stamp)))

    def arrived(self, t_s: float) -> list[Report]:
        """The reports that have arrived by t_s, oldest first, each once."""
        out = []
        while self._pending and self._pending[0][0] <= t_s + 1e-12:
            out.append(heapq.heappop(self._pending)[2])
        return out
