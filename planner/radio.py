"""3GPP TR 38.901 InH-office radio: LOS and NLOS pathloss, penetration losses, and the blockage
the planner believes (a link through a static obstacle: the NLOS line plus the obstacle's loss).

d is in metres and f in GHz, as the standard writes them; no clamp below 1 m (the contract's
"Radio"): the formulas are extrapolated down to the model's least distance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from planner.floor import Obstacle, crossings

# TR 38.901 Table 7.4.3-1: penetration loss a + b f (f in GHz), dB.
MATERIALS: dict[str, tuple[float, float]] = {
    "concrete": (5.0, 4.0),
    "wood": (4.85, 0.12),
    "glass": (2.0, 0.2),
    "irr-glass": (23.0, 0.3),
}
# TR 38.901 Table 7.4.1-1, InH-office: LOS 32.4 + 17.3 log10 d + 20 log10 f; NLOS
# max(PL_LOS, 17.3 + 38.3 log10 d + 24.9 log10 f).
LOS_EXPONENT, NLOS_EXPONENT = 1.73, 3.83
# Table 7.5-6 Part-2, InH-office: shadow fading sigma, dB.
SHADOWING_SIGMA_DB = (3.0, 8.03)


def los_pathloss_1m_db(frequency_hz: float) -> float:
    """The InH LOS line's value at 1 m: 32.4 + 20 log10(f / 1 GHz)."""
    return 32.4 + 20.0 * math.log10(frequency_hz / 1e9)


def nlos_pathloss_1m_db(frequency_hz: float) -> float:
    """The InH NLOS line's value at 1 m (before the max with LOS): 17.3 + 24.9 log10(f / 1 GHz)."""
    return 17.3 + 24.9 * math.log10(frequency_hz / 1e9)


def pathloss_db(distance_m: np.ndarray | float, frequency_hz: float, blocked: np.ndarray | bool = False,
                loss_db: np.ndarray | float = 0.0) -> np.ndarray:
    """InH-office pathloss, dB: LOS, or where `blocked` NLOS (never below LOS) plus `loss_db`."""
    log_d = np.log10(np.asarray(distance_m, float))
    los = los_pathloss_1m_db(frequency_hz) + 10.0 * LOS_EXPONENT * log_d
    if not np.any(blocked):
        return los
    nlos = np.maximum(los, nlos_pathloss_1m_db(frequency_hz) + 10.0 * NLOS_EXPONENT * log_d) + loss_db
    return np.where(blocked, nlos, los)


def los_pathloss_db(distance_m: np.ndarray | float, frequency_hz: float) -> np.ndarray:
    """InH-office LOS pathloss, dB."""
    return pathloss_db(distance_m, frequency_hz)


def nlos_pathloss_db(distance_m: np.ndarray | float, frequency_hz: float) -> np.ndarray:
    """InH-office NLOS pathloss, dB: never below the LOS value at the same distance."""
    return pathloss_db(distance_m, frequency_hz, True)


def material_loss_db(material: str, frequency_hz: float) -> float:
    """Penetration loss through one body of a TR 38.901 material, dB."""
    a, b = MATERIALS[material]
    return a + b * frequency_hz / 1e9


@dataclass(frozen=True)
class Blockage:
    """Static obstacles as the planner's radio sees them: a link crossing one's footprint follows the
    NLOS line (max with the open link's) plus the penetration loss of every obstacle it crosses."""

    obstacles: tuple[Obstacle, ...]
    loss_db: tuple[float, ...]  # each obstacle's penetration loss
    nlos_pathloss_1m_db: float
    nlos_exponent: float = NLOS_EXPONENT
    materials: tuple[str, ...] = field(default=())  # each obstacle's material name, for HIL's refits

    def losses_db(self, harvesters: np.ndarray, anchors: np.ndarray) -> np.ndarray:
        """Summed penetration loss of the obstacles each link crosses, (K, M); NaN where none is crossed."""
        h = np.asarray(harvesters, float).reshape(-1, 2)
        a = np.asarray(anchors, float).reshape(-1, 2)
        out = np.full(len(h) * len(a), np.nan)
        if self.obstacles and len(out):
            seg, ob = crossings(np.repeat(h, len(a), axis=0), np.tile(a, (len(h), 1)), self.obstacles)
            if len(seg):
                out[np.unique(seg)] = 0.0
                np.add.at(out, seg, self._loss[ob])
        return out.reshape(len(h), len(a))

    @cached_property
    def _loss(self) -> np.ndarray:
        return np.asarray(self.loss_db, float)
