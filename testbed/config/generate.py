"""Seeded random scenarios, for tests and benchmarks: clustered harvesters on a square floor."""

from __future__ import annotations

from typing import Any

import numpy as np

from testbed.config.bodies import HARVESTER_RADIUS_M
from testbed.config.scenario import Scenario, scenario_from_dict

# paper20's density: 20 harvesters on 100 square metres.
HARVESTERS_PER_M2 = 0.2
_GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))


def _moved_apart(points: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The points (3 decimals) with each one that overlaps an earlier harvester moved just clear of it."""
    gap = 2 * HARVESTER_RADIUS_M + 2e-3  # room for the rounding
    out = points.copy()
    for j in range(1, len(out)):
        for turn in range(100):
            d = np.linalg.norm(out[:j] - out[j], axis=1)
            if d.min() >= gap:
                break
            i = int(np.argmin(d))
            away = out[j] - out[i] if d[i] > 0 and turn < 50 else np.array(
                [np.cos(_GOLDEN_ANGLE * (j + turn)), np.sin(_GOLDEN_ANGLE * (j + turn))])
            out[j] = np.round(np.clip(out[i] + away / np.linalg.norm(away) * gap, lo, hi), 3)
    return out


def random_scenario(harvesters: int, seed: int, *, size_m: float | None = None,
                    cluster_size: int = 4, spread_m: float = 0.5, **tables: dict) -> Scenario:
    """A scenario of `harvesters` in clusters of about `cluster_size`, at paper20's density, none overlapping."""
    rng = np.random.default_rng(seed)
    size = size_m or max(4.0, float(np.sqrt(harvesters / HARVESTERS_PER_M2)))
    clusters = max(1, harvesters // cluster_size)
    centres = rng.uniform(1.0, size - 1.0, (clusters, 2))
    points = centres[rng.integers(clusters, size=harvesters)] + rng.normal(0.0, spread_m, (harvesters, 2))
    points = _moved_apart(np.round(np.clip(points, 0.2, size - 0.2), 3), 0.2, size - 0.2)
    data: dict[str, Any] = {
        "name": f"random{harvesters}-{seed}",
        "seed": seed,
        "area": {"size_m": [size, size]},
        "wet_robot": {"start": [0.5, 0.5]},
        "harvesters": {"positions": points.tolist()},
    }
    for table, values in tables.items():
        data.setdefault(table, {}).update(values)
    return scenario_from_dict(data, file=f"<random {harvesters} seed {seed}>")
