"""The paper's models (Appendix A): motion time, channel, beam codebook, energy harvesting curve."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.distance import cdist

from planner.floor import FloorMap
from planner.kinematic import Kinematics
from planner.radio import Blockage

# Distances are clipped here so that a transmitter on top of a harvester saturates it
# instead of dividing by zero.
MIN_DISTANCE_M = 1e-3


@dataclass(frozen=True)
class Channel:
    """Log-distance pathloss: PL(d) = pathloss_1m_db + 10 * exponent * log10(d)."""

    pathloss_1m_db: float = 31.6284
    exponent: float = 1.73
    rx_gain_dbi: float = 6.0


@dataclass(frozen=True)
class HarvesterCurve:
    """Sensitivity-based logistic energy harvesting model (Powercast P2110 fit)."""

    p_max_w: float = 4.927e-3
    p0_w: float = 6.4e-5
    tau: float = 274.0
    nu: float = 0.29


@dataclass(frozen=True)
class Codebook:
    """Beam sectors in degrees, world frame, counter-clockwise from +x: rows of [lo, hi]."""

    sectors_deg: tuple[tuple[float, float], ...] = ((-65.0, 65.0), (55.0, 185.0), (175.0, 305.0))

    @property
    def size(self) -> int:
        """Number of beams."""
        return len(self.sectors_deg)

    def narrowed(self, margin_deg: float) -> Codebook:
        """The same beams, each `margin_deg` narrower on both sides."""
        return Codebook(tuple((lo + margin_deg, hi - margin_deg) for lo, hi in self.sectors_deg))

    @property
    def half_width_rad(self) -> float:
        """Half the narrowest sector's width: the beam one fixed antenna forms, whichever way it faces."""
        return math.radians(min(hi - lo for lo, hi in self.sectors_deg) / 2.0)

    def middles_deg(self) -> np.ndarray:
        """Direction the robot faces to realise each beam."""
        return np.array([(lo + hi) / 2.0 for lo, hi in self.sectors_deg])


# Pace lookups are done in blocks of about this many (segment, piece) pairs, to bound memory.
PACE_BLOCK = 2_000_000


@dataclass(frozen=True)
class PaceGrid:
    """Relative travel pace on a coarse floor grid anchored at (0, 0): 1 is the fitted average.

    `pace[i][j]` covers x in [i * cell_m, (i + 1) * cell_m) and y likewise; points off the grid
    take the nearest cell. A straight segment costs its length times the mean pace along it,
    each cell weighted by the exact length of segment inside it.
    """

    cell_m: float
    pace: tuple[tuple[float, ...], ...]

    @property
    def shape(self) -> tuple[int, int]:
        """Cells along x and along y."""
        return len(self.pace), len(self.pace[0])

    def pieces(self, origin: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cells (ix, iy) and length fractions of the pieces of segments origin -> origin + delta.

        origin and delta broadcast to (..., 2); the results have shape (..., L), L = nx + ny - 1,
        zero-length pieces included (weight 0); the fractions of a segment sum to 1.
        """
        nx, ny = self.shape
        o = np.asarray(origin, float)
        dlt = np.asarray(delta, float)
        o, dlt = np.broadcast_arrays(o, dlt)
        # Where the segment crosses the grid's inner lines, as fractions along it.
        lines = [self.cell_m * np.arange(1, n) for n in (nx, ny)]
        with np.errstate(divide="ignore", invalid="ignore"):
            cross = [(lines[c] - o[..., c:c + 1]) / dlt[..., c:c + 1] for c in (0, 1)]
        t = np.concatenate([np.zeros(o.shape[:-1] + (1,)), np.ones(o.shape[:-1] + (1,)), *cross], axis=-1)
        t = np.sort(np.where(np.isfinite(t) & (t >= 0.0) & (t <= 1.0), t, 1.0), axis=-1)
        mid = (t[..., :-1] + t[..., 1:]) / 2.0
        weight = np.diff(t, axis=-1)
        idx = np.floor((o[..., None, :] + dlt[..., None, :] * mid[..., None]) / self.cell_m).astype(np.int64)
        return np.clip(idx[..., 0], 0, nx - 1), np.clip(idx[..., 1], 0, ny - 1), weight

    def mean_along(self, origins: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Mean pace along the straight segment from each origin (P, 2) to each target (Q, 2): (P, Q)."""
        a = np.asarray(origins, float).reshape(-1, 2)
        b = np.asarray(targets, float).reshape(-1, 2)
        grid = np.asarray(self.pace, float)
        out = np.empty((len(a), len(b)))
        step = max(1, PACE_BLOCK // max(1, len(b) * sum(self.shape)))
        for r in range(0, len(a), step):
            o = a[r:r + step, None, :]
            ix, iy, w = self.pieces(o, b[None, :, :] - o)
            out[r:r + step] = np.sum(grid[ix, iy] * w, axis=-1)
        return out


@dataclass(frozen=True)
class MotionModel:
    """Motion time: distance over velocity times `scale`, with measured edges overriding it.

    `edges` holds ((from_x, from_y), (to_x, to_y), seconds): a time measured for one directed
    edge, which HIL rounds feed back; the matrix may then be asymmetric. `overhead_s` is a fixed
    time per leg of nonzero length (turning, accelerating) and `pace` a relative pace per floor
    region (congestion); both default to the ideal model and are learnt by planner.hil. With `floor`,
    distance is the shortest path around its obstacles, not the straight line. With `kinematics`
    (the "kinematic" motion model), a leg also costs its turns, speeding up and approach
    (planner/kinematic.py).
    """

    velocity_mps: float
    scale: float = 1.0
    edges: tuple[tuple[tuple[float, float], tuple[float, float], float], ...] = field(default=())
    overhead_s: float = 0.0
    pace: PaceGrid | None = None
    floor: FloorMap | None = field(default=None, compare=False)
    kinematics: Kinematics | None = None

    def with_velocity(self, velocity_mps: float) -> MotionModel:
        """The same model at another speed (measured edges and the overhead scale with it)."""
        ratio = self.velocity_mps / velocity_mps
        edges = tuple((a, b, s * ratio) for a, b, s in self.edges)
        return replace(self, velocity_mps=velocity_mps, edges=edges, overhead_s=self.overhead_s * ratio)


def pathloss_db(channel: Channel, distance_m: np.ndarray | float) -> np.ndarray:
    """Pathloss in dB at the given distances."""
    d = np.maximum(np.asarray(distance_m, dtype=float), MIN_DISTANCE_M)
    return channel.pathloss_1m_db + 10.0 * channel.exponent * np.log10(d)


def received_power_w(power_w: float, channel: Channel, distance_m: np.ndarray | float) -> np.ndarray:
    """RF power at a harvester inside the active beam."""
    gain = 10.0 ** (channel.rx_gain_dbi / 10.0)
    return power_w * gain * 10.0 ** (-pathloss_db(channel, distance_m) / 10.0)


def harvested_power_w(curve: HarvesterCurve, p_in_w: np.ndarray | float) -> np.ndarray:
    """DC power Y(P_in) of the sensitivity-based logistic model, zero below sensitivity."""
    p = np.asarray(p_in_w, dtype=float)
    e0 = math.exp(-curve.tau * curve.p0_w + curve.nu)
    y = curve.p_max_w / e0 * ((1.0 + e0) / (1.0 + np.exp(-curve.tau * p + curve.nu)) - 1.0)
    return np.maximum(y, 0.0)


def harvested_power_slope(curve: HarvesterCurve, p_in_w: np.ndarray) -> np.ndarray:
    """dY/dP_in (zero where Y is clipped at zero)."""
    p = np.asarray(p_in_w, dtype=float)
    e0 = math.exp(-curve.tau * curve.p0_w + curve.nu)
    z = np.exp(-curve.tau * p + curve.nu)
    slope = curve.p_max_w / e0 * (1.0 + e0) * curve.tau * z / (1.0 + z) ** 2
    return np.where(p > curve.p0_w, slope, 0.0)


def bearings_deg(origins: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Bearing from every origin (M, 2) to every target (K, 2), degrees in [0, 360): shape (K, M)."""
    diff = np.asarray(targets, float)[:, None, :] - np.asarray(origins, float)[None, :, :]
    return np.degrees(np.arctan2(diff[..., 1], diff[..., 0])) % 360.0


def in_sector(bearing_deg: np.ndarray, lo_deg: float, hi_deg: float) -> np.ndarray:
    """Whether bearings lie in the sector [lo, hi], edges included."""
    return (np.asarray(bearing_deg) - lo_deg) % 360.0 <= (hi_deg - lo_deg) + 1e-9


def distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances between rows of a (P, 2) and rows of b (Q, 2): shape (P, Q)."""
    return cdist(np.asarray(a, float).reshape(-1, 2), np.asarray(b, float).reshape(-1, 2))


def motion_times(model: MotionModel, origins: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Planned travel time from each origin to each target, shape (P, Q)."""
    d = model.floor.lengths(origins, targets) if model.floor is not None else distances(origins, targets)
    times = d / model.velocity_mps * model.scale
    if model.pace is not None:
        times *= model.pace.mean_along(origins, targets)
    times = _leg_costs(model, d, times)
    if model.edges:
        origins = np.asarray(origins, float)
        targets = np.asarray(targets, float)
        for start, end, seconds in model.edges:
            rows = np.nonzero(np.all(np.abs(origins - start) < 1e-6, axis=1))[0]
            cols = np.nonzero(np.all(np.abs(targets - end) < 1e-6, axis=1))[0]
            times[np.ix_(rows, cols)] = seconds
    return times


def motion_bounds(model: MotionModel, origins: np.ndarray, targets: np.ndarray) -> np.ndarray | None:
    """Lower bounds on motion_times from straight lengths (no path is shorter), or None where a pace
    or fixed edges allow none: (P, Q), exact without obstacles."""
    if model.pace is not None or model.edges:
        return None
    d = distances(origins, targets)
    return _leg_costs(model, d, d / model.velocity_mps * model.scale)


def _leg_costs(model: MotionModel, d: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Times of legs of path length d driven at `times`, with the kinematic model's and the fixed
    costs of a leg added."""
    if model.kinematics is not None:
        times = times * model.kinematics.cruise_factor(model.velocity_mps)
        times += np.where(d > 1e-9, model.kinematics.expected_leg_s(model.velocity_mps), 0.0)
    if model.overhead_s:
        times = times + np.where(d > 1e-9, model.overhead_s, 0.0)
    return times


def leg_times(model: MotionModel, origins: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Planned travel time from each origin (P, 2) to the target of the same row (P, 2): (P,)."""
    a = np.asarray(origins, float).reshape(-1, 2)
    b = np.asarray(targets, float).reshape(-1, 2)
    if model.pace is not None or model.edges:
        return np.array([motion_times(model, p[None], q[None])[0, 0] for p, q in zip(a, b, strict=True)])
    d = model.floor.pair_lengths(a, b) if model.floor is not None else np.linalg.norm(a - b, axis=-1)
    return _leg_costs(model, d, d / model.velocity_mps * model.scale)


@dataclass(frozen=True)
class EnergyModel:
    """Everything that turns a transmitter pose and a dwell into harvested power.

    With `blockage`, a link through a static obstacle follows the NLOS line (where it lies above the
    channel's) plus the obstacles' penetration losses; `fade_margin_db` is taken off every link (planning
    against fading)."""

    power_w: float
    channel: Channel
    curve: HarvesterCurve
    codebook: Codebook
    blockage: Blockage | None = None
    fade_margin_db: float = 0.0

    def received_w(self, harvesters: np.ndarray, anchors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """RF power at each harvester from each anchor inside the beam, (K, M), and the pathloss
        exponent that holds there (the NLOS line's where it is the one that counts)."""
        d = np.maximum(distances(harvesters, anchors), MIN_DISTANCE_M)
        ch = self.channel
        pl = pathloss_db(ch, d)
        exponent = np.full(d.shape, ch.exponent)
        if self.blockage is not None and self.blockage.obstacles:
            b = self.blockage
            loss = b.losses_db(harvesters, anchors)
            blocked = ~np.isnan(loss)
            nlos = b.nlos_pathloss_1m_db + 10.0 * b.nlos_exponent * np.log10(d)
            steeper = blocked & (nlos > pl)
            exponent = np.where(steeper, b.nlos_exponent, exponent)
            pl = np.where(blocked, np.maximum(pl, nlos) + np.nan_to_num(loss), pl)
        p = self.power_w * 10.0 ** ((ch.rx_gain_dbi - self.fade_margin_db - pl) / 10.0)
        return p, exponent

    def _beams(self, harvesters: np.ndarray, anchors: np.ndarray) -> np.ndarray:
        """Whether each harvester lies in each anchor's beams: (K, M, N)."""
        bearing = bearings_deg(anchors, harvesters)
        return np.stack([in_sector(bearing, lo, hi) for lo, hi in self.codebook.sectors_deg], axis=-1)

    def power_table(self, harvesters: np.ndarray, anchors: np.ndarray) -> np.ndarray:
        """Harvested DC power at each harvester from each anchor and beam: shape (K, M, N)."""
        harvesters = np.asarray(harvesters, float).reshape(-1, 2)
        anchors = np.asarray(anchors, float).reshape(-1, 2)
        y = harvested_power_w(self.curve, self.received_w(harvesters, anchors)[0])
        return y[:, :, None] * self._beams(harvesters, anchors)

    def power_gradient(self, harvesters: np.ndarray, anchors: np.ndarray) -> np.ndarray:
        """d(harvested power)/d(anchor position) per anchor, beams and blockage held fixed: (K, M, N, 2)."""
        harvesters = np.asarray(harvesters, float).reshape(-1, 2)
        anchors = np.asarray(anchors, float).reshape(-1, 2)
        diff = anchors[None, :, :] - harvesters[:, None, :]  # (K, M, 2)
        d = np.maximum(np.linalg.norm(diff, axis=-1), MIN_DISTANCE_M)
        p, exponent = self.received_w(harvesters, anchors)
        # P = c * d^-n, so dP/dd = -n P / d.
        dp_dd = -exponent * p / d
        dy_da = (harvested_power_slope(self.curve, p) * dp_dd / d)[..., None] * diff
        return self._beams(harvesters, anchors)[..., None] * dy_da[:, :, None, :]


def harvested_energy_j(
    energy: EnergyModel, harvesters: np.ndarray, anchors: np.ndarray, dwell_s: np.ndarray
) -> np.ndarray:
    """Energy each harvester receives from dwelling dwell_s[m, n] at anchor m with beam n."""
    table = energy.power_table(harvesters, anchors)
    return np.einsum("kmn,mn->k", table, np.asarray(dwell_s, float).reshape(table.shape[1:]))
