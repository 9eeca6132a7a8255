"""Each process's local clock (offset, drift, jitter), its periodic timers, and per-process seeds.

Simulated time is the physics server's clock and the one every log and report uses; a robot process
only ever reads its own local clock, local = offset + sim * (1 + drift_ppm * 1e-6).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the scenario module pulls in the planner; these modules need only its types
    from testbed.config.scenario import ClockConfig


@dataclass(frozen=True)
class LocalClock:
    """A process's clock: a fixed offset and a constant drift from simulated time, and timer jitter."""

    offset_s: float = 0.0
    drift_ppm: float = 0.0
    jitter_s: float = 0.0  # std of a timer tick's wake-up error (Gaussian)

    @property
    def rate(self) -> float:
        """Local seconds per simulated second."""
        return 1.0 + self.drift_ppm * 1e-6

    def local(self, sim_s: float) -> float:
        """The local clock's reading at simulated time `sim_s`."""
        return self.offset_s + sim_s * self.rate

    def sim(self, local_s: float) -> float:
        """The simulated time at which the local clock reads `local_s` (the inverse of `local`)."""
        return (local_s - self.offset_s) / self.rate

    @classmethod
    def draw(cls, config: ClockConfig, rng: np.random.Generator) -> LocalClock:
        """A clock with offset and drift uniform in +-their maxima and jitter_ms as the tick std."""
        offset_ms = rng.uniform(-config.offset_ms_max, config.offset_ms_max)
        drift_ppm = rng.uniform(-config.drift_ppm_max, config.drift_ppm_max)
        return cls(offset_s=float(offset_ms) * 1e-3, drift_ppm=float(drift_ppm),
                   jitter_s=config.jitter_ms * 1e-3)


class Timer:
    """A periodic timer on a local clock: tick k is due at start + k * period (local) plus jitter.

    The jitter is a Gaussian wake-up error on each tick around its nominal time, so it does not
    accumulate (the mean period is exactly `period_s` local seconds); a tick never comes before the
    previous one. Loops either poll `due(local_now)` and call `advance()`, or ask `next_sim_s` to know
    how long they may sleep (the physics server) and `pop_until_sim(sim_s)` to consume every tick due.
    """

    def __init__(self, clock: LocalClock, period_s: float, rng: np.random.Generator,
                 start_local_s: float | None = None, jitter_s: float | None = None) -> None:
        """A timer whose first nominal tick is at `start_local_s` (default: the clock at sim 0)."""
        if not period_s > 0.0:
            raise ValueError(f"timer period must be positive, got {period_s!r}")
        self.clock = clock
        self.period_s = float(period_s)
        self.jitter_s = clock.jitter_s if jitter_s is None else float(jitter_s)
        self._rng = rng
        self._start = clock.local(0.0) if start_local_s is None else float(start_local_s)
        self._index = 0
        self._last = -np.inf
        self._next = self._draw()

    def _draw(self) -> float:
        nominal = self._start + self._index * self.period_s
        error = float(self._rng.normal(0.0, self.jitter_s)) if self.jitter_s > 0.0 else 0.0
        return max(nominal + error, self._last)

    @property
    def ticks(self) -> int:
        """How many ticks have been consumed."""
        return self._index

    @property
    def next_local_s(self) -> float:
        """The local time of the next tick."""
        return self._next

    @property
    def next_sim_s(self) -> float:
        """The simulated time of the next tick."""
        return self.clock.sim(self._next)

    def due(self, local_now_s: float) -> bool:
        """Whether the next tick is due at local time `local_now_s`."""
        return local_now_s >= self._next

    def due_at_sim(self, sim_s: float) -> bool:
        """Whether the next tick is due at simulated time `sim_s`."""
        return self.due(self.clock.local(sim_s))

    def advance(self) -> float:
        """Consume the next tick and return its local time."""
        tick = self._next
        self._last = tick
        self._index += 1
        self._next = self._draw()
        return tick

    def pop_until_sim(self, sim_s: float) -> list[float]:
        """Consume every tick due by simulated time `sim_s`; their local times, oldest first."""
        local_now = self.clock.local(sim_s)
        ticks = []
        while self.due(local_now):
            ticks.append(self.advance())
        return ticks


def clock_seed(seed: int, name: str) -> int:
    """A per-process seed from the round's seed and the process name, the same in every process."""
    # Python's hash() of a str is salted per process; a digest is not.
    name_key = int.from_bytes(hashlib.sha256(name.encode("utf-8")).digest()[:8], "little")
    return int(np.random.SeedSequence([int(seed), name_key]).generate_state(1, dtype=np.uint64)[0])
