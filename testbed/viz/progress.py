"""A one-line progress bar on stderr for long runs (silent when stderr is not a terminal)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class ProgressBar:
    """Simulated time against the time expected, redrawn at most a few times a second."""

    def __init__(self, expected_s: float, label: str = "", stream: TextIO | None = None, width: int = 30):
        self.expected_s = max(expected_s, 1e-9)
        self.label = label
        self.stream = stream or sys.stderr
        self.width = width
        self.enabled = self.stream.isatty()
        self._t0 = time.monotonic()
        self._drawn = 0.0
        self.last_s = 0.0

    def update(self, sim_s: float, force: bool = False) -> None:
        """Redraw for this simulated time."""
        self.last_s = sim_s
        now = time.monotonic()
        if not self.enabled or (not force and now - self._drawn < 0.2):
            return
        self._drawn = now
        # A mission may run past its plan: the bar fills, the numbers go on.
        filled = int(self.width * min(sim_s / self.expected_s, 1.0))
        speed = sim_s / max(now - self._t0, 1e-9)
        bar = "#" * filled + "." * (self.width - filled)
        self.stream.write(f"\r{self.label} [{bar}] {sim_s:7.1f} / {self.expected_s:.1f} s simulated, "
                          f"x{speed:4.1f} real time ")
        self.stream.flush()

    def close(self, sim_s: float) -> None:
        """Draw the final state and end the line."""
        if self.enabled:
            self.update(sim_s, force=True)
            self.stream.write("\n")
            self.stream.flush()


class JobsBar:
    """Jobs done against jobs to run, with the time so far and an estimate of the time left."""

    def __init__(self, total: int, label: str = "jobs", stream: TextIO | None = None, width: int = 30):
        self.total = max(total, 1)
        self.label = label
        self.stream = stream or sys.stderr
        self.width = width
        self.enabled = self.stream.isatty() and total > 0
        self._t0 = time.monotonic()

    def update(self, done: int, note: str = "") -> None:
        """Redraw for `done` jobs finished; `note` says what the last one gave."""
        if not self.enabled:
            return
        elapsed = time.monotonic() - self._t0
        left = elapsed / done * (self.total - done) if done else float("nan")
        bar = "#" * int(self.width * done / self.total) + "." * (self.width - int(self.width * done / self.total))
        eta = "" if left != left else f", about {_duration(left)} left"
        self.stream.write(f"\r{self.label} [{bar}] {done}/{self.total} in {_duration(elapsed)}{eta} {note[:40]:<40}")
        self.stream.flush()

    def close(self) -> None:
        """End the line."""
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def _duration(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.0f} min"
