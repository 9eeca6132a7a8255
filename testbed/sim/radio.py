"""The world's radio under `[world.rf] model = "3gpp-inh"`: every link's line of sight by PyBullet ray
tests, TR 38.901 InH-office LOS/NLOS pathloss with the penetration loss of each body crossed, spatially
correlated log-normal shadow fading and optional Rician small-scale fading, all fixed by the seed.

Geometry is the contract's: 2D distance from the transmitting robot's centre, no clamp below 1 m, a
link blocked when the segment crosses a blocker's footprint. The rays run at one height through every
blocker (RAY_Z_M, lower for a lower obstacle) and stop at the harvester's surface, so the harvester's own
body is never a blocker; other harvesters are not blockers.

Shadowing: per harvester and link state, a Gaussian field over the transmitter's position with the
separable exponential correlation exp(-|dx|/d) exp(-|dy|/d) (d = decorrelation_m), made by a first-order
filter along each axis of a grid of white noise and interpolated bilinearly: two positions closer than d
see nearly the same fade. Small-scale fading is redrawn every coherence_s of simulated time, from the seed
and the interval's number alone, so it does not depend on how often the power is asked for.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import ModuleType

import numpy as np
from scipy.signal import lfilter

from planner.floor import Obstacle, footprints
from planner.models import MIN_DISTANCE_M
from planner.radio import LOS_EXPONENT, NLOS_EXPONENT, los_pathloss_1m_db, nlos_pathloss_1m_db
from testbed.config.bodies import HARVESTER_RADIUS_M, ROBOT_RADIUS_M
from testbed.config.scenario import RfConfig

RAY_Z_M = 0.06  # through a robot's body (0.012-0.112 m above the floor) and any obstacle of 0.12 m or more
# Only rays whose segment comes this close to a blocker's footprint are cast (a broadphase in 2D).
RAY_MARGIN_M = 0.05
# Blockers carry this bit in their collision filter group, and the rays test only such bodies. A
# blocker's own mask is untouched; the bit is one that Bullet's default masks already accept, so no
# contact changes (dynamic bodies default to group 1, mask all; static ones group 2, mask all but 2).
BLOCKER_GROUP = 1 << 5
# Links the caller needs (those in the beam) are ray-tested at this rate and hold their state between
# (robots move 2 cm in 0.1 s); every link, the others too, at the slower rate. Power, distance and
# fading are computed whenever asked.
BLOCKAGE_HZ = 10.0
ALL_LINKS_HZ = 2.0
# The shadowing fields are looked up again once the transmitter has moved this far (they change over
# metres: 1 cm moves a fade by about 0.01 sigma), so a dwelling robot costs no lookups.
SHADOW_MOVE_M = 0.01
MAX_HITS = 8  # bodies counted along one ray at most
GRID_PER_DECORRELATION = 8  # shadowing grid points per correlation distance
_SHADOW_STREAM, _FADE_STREAM = 17_401, 17_402


@dataclass(frozen=True)
class Links:
    """One evaluation of every link: received power (in the beam or not), line of sight, loss crossed."""

    p_w: np.ndarray  # (K,) RF power the transmitter would put at each harvester inside its beam
    los: np.ndarray  # (K,) bool: no blocker crossed
    loss_db: np.ndarray  # (K,) penetration loss summed over the bodies crossed


@dataclass(frozen=True)
class ShadowField:
    """`count` unit-variance Gaussian fields on a grid over the area, exponentially correlated along
    each axis; `at(x, y)` interpolates them bilinearly."""

    values: np.ndarray  # (count, nx, ny)
    step_m: tuple[float, float]

    def at(self, x: float, y: float) -> np.ndarray:
        """Every field's value at (x, y), (count,); the grid's edge value beyond it."""
        _, nx, ny = self.values.shape
        gx = min(max(x / self.step_m[0], 0.0), nx - 1.0)
        gy = min(max(y / self.step_m[1], 0.0), ny - 1.0)
        # Bilinear by hand: asked for at 50 Hz, where scipy's interpolators' per-call checks cost
        # ten times the arithmetic (tests compare it with scipy.ndimage.map_coordinates).
        i, j = min(int(gx), nx - 2), min(int(gy), ny - 2)
        u, v = gx - i, gy - j
        cell = self.values[:, i:i + 2, j:j + 2]
        return ((1 - u) * (1 - v) * cell[:, 0, 0] + u * (1 - v) * cell[:, 1, 0]
                + (1 - u) * v * cell[:, 0, 1] + u * v * cell[:, 1, 1])


def shadow_field(area_m: tuple[float, float], decorrelation_m: float, count: int,
                 rng: np.random.Generator) -> ShadowField:
    """`count` independent fields over the area with correlation distance `decorrelation_m`."""
    step = decorrelation_m / GRID_PER_DECORRELATION
    cells = [max(1, math.ceil(side / step)) for side in area_m]
    field = rng.standard_normal((count, cells[0] + 1, cells[1] + 1))
    for axis, side, n in ((1, area_m[0], cells[0]), (2, area_m[1], cells[1])):
        field = _ar1(field, math.exp(-side / n / decorrelation_m), axis)
    return ShadowField(field, (area_m[0] / cells[0], area_m[1] / cells[1]))


def _ar1(x: np.ndarray, rho: float, axis: int) -> np.ndarray:
    """A stationary first-order autoregression along `axis` driven by x (unit variance in, unit out)."""
    x = np.moveaxis(x, axis, 0)
    out = np.empty_like(x)
    out[0] = x[0]
    out[1:], _ = lfilter([math.sqrt(1.0 - rho * rho)], [1.0, -rho], x[1:], axis=0, zi=rho * x[:1])
    return np.moveaxis(out, 0, axis)


def small_scale_gain(k_factor_db: float, los: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Power gains of mean 1: Rician with the K-factor on LOS links, Rayleigh on the others."""
    k = 10.0 ** (k_factor_db / 10.0)
    scatter = (rng.standard_normal(len(los)) + 1j * rng.standard_normal(len(los))) / math.sqrt(2.0)
    rician = math.sqrt(k / (k + 1.0)) + math.sqrt(1.0 / (k + 1.0)) * scatter
    return np.where(los, np.abs(rician) ** 2, np.abs(scatter) ** 2)


@dataclass
class _Transmitter:
    """What one transmitter's links keep between calls: blockage, shadowing, fades and their product."""

    index: int  # its place among the world's transmitters: which small-scale fades it draws
    blockage: tuple[np.ndarray, np.ndarray] | None = None
    tested_s: float = 0.0  # when the wanted links were last ray-tested
    tested_all_s: float = 0.0  # when every link was
    shadow_at: tuple[float, float, list[np.ndarray | None]] | None = None
    fade_epoch: int = -1
    fade: dict[bool, np.ndarray] | None = None
    gain: tuple[np.ndarray, np.ndarray] | None = None  # see Radio._gains; None when a part changed


class Radio:
    """Received power at every harvester from each transmitter's pose, as the 3gpp-inh world has it."""

    def __init__(self, pb: ModuleType, client_id: int, rf: RfConfig, *, frequency_hz: float, power_w: float,
                 rx_gain_dbi: float, harvesters: np.ndarray, area_m: tuple[float, float],
                 robots: Mapping[int, float], obstacles: Sequence[tuple[int, Obstacle, float]], seed: int,
                 ray_z_m: float = RAY_Z_M, transmitters: Sequence[int] = ()):
        # robots: body id -> loss (dB); obstacles: (body id, footprint, loss (dB)); transmitters: the
        # WET robots' bodies in id order (each draws its own fades; any other is numbered on first use).
        self.pb, self.client_id, self.rf = pb, client_id, rf
        self.frequency_hz = frequency_hz
        self.eirp_w = power_w * 10.0 ** (rx_gain_dbi / 10.0)
        self.harvesters = np.asarray(harvesters, float).reshape(-1, 2)
        self.robots = dict(robots)
        self.blockers = self.robots | {body: loss for body, _, loss in obstacles}  # body id -> loss, dB
        self._footprints = footprints([o for _, o, _ in obstacles]) if obstacles else None
        self.ray_z_m = ray_z_m
        for body in self.robots:
            pb.setCollisionFilterGroupMask(body, -1, 1 | BLOCKER_GROUP, -1, physicsClientId=client_id)
        for body, _, _ in obstacles:
            pb.setCollisionFilterGroupMask(body, -1, 2 | BLOCKER_GROUP, ~2, physicsClientId=client_id)
        self.seed = seed
        k = len(self.harvesters)
        rng = np.random.default_rng(np.random.SeedSequence([seed, _SHADOW_STREAM]))
        self._shadow = [shadow_field(area_m, rf.decorrelation_m[s], k, rng) if rf.shadowing_sigma_db[s] > 0 else None
                        for s in (0, 1)]
        self._transmitters: dict[int | None, _Transmitter] = {b: _Transmitter(i) for i, b in enumerate(transmitters)}

    def links(self, x: float, y: float, t_s: float, transmitter_body: int | None = None,
              wanted: np.ndarray | None = None) -> Links:
        """Every link from a transmitter at (x, y), at simulated time t_s. `wanted` (bool per link, the
        ones inside the beam) are ray-tested at BLOCKAGE_HZ, the others at ALL_LINKS_HZ (all of them
        at BLOCKAGE_HZ without it)."""
        tx = self._transmitters.setdefault(transmitter_body, _Transmitter(len(self._transmitters)))
        dx, dy = self.harvesters[:, 0] - x, self.harvesters[:, 1] - y
        d2 = np.maximum(dx * dx + dy * dy, MIN_DISTANCE_M ** 2)
        if tx.blockage is None or t_s < tx.tested_s or t_s - tx.tested_all_s >= 1.0 / ALL_LINKS_HZ - 1e-9 or (
                wanted is None and t_s - tx.tested_s >= 1.0 / BLOCKAGE_HZ - 1e-9):
            tx.blockage = self.crossings(x, y, dx, dy, np.sqrt(d2), transmitter_body)
            tx.tested_s = tx.tested_all_s = t_s
            tx.gain = None
        elif wanted is not None and t_s - tx.tested_s >= 1.0 / BLOCKAGE_HZ - 1e-9:
            loss, crossed = self.crossings(x, y, dx, dy, np.sqrt(d2), transmitter_body, wanted)
            tx.blockage = (np.where(wanted, loss, tx.blockage[0]), np.where(wanted, crossed, tx.blockage[1]))
            tx.tested_s = t_s
            tx.gain = None
        loss, crossed = tx.blockage
        self._refresh_fading(tx, x, y, t_s)
        if tx.gain is None:
            tx.gain = self._gains(tx, crossed, loss)
        # PL = max(LOS line, NLOS line) + loss in dB is, in watts, the lesser of the two lines' powers; the
        # constants are cached between calls (asked for at 60 Hz, where the dB form's logarithms and
        # powers were a tenth of the round's time).
        los_line, nlos_line = tx.gain
        p = np.minimum(los_line * d2 ** (-LOS_EXPONENT / 2.0), nlos_line * d2 ** (-NLOS_EXPONENT / 2.0))
        return Links(p, ~crossed, loss)

    def _refresh_fading(self, tx: _Transmitter, x: float, y: float, t_s: float) -> None:
        """Look the shadowing up again after SHADOW_MOVE_M of motion, the fades at a new coherence interval."""
        if tx.shadow_at is None or math.hypot(x - tx.shadow_at[0], y - tx.shadow_at[1]) >= SHADOW_MOVE_M:
            # One field per harvester and state over the transmitter's position: every transmitter sees it.
            tx.shadow_at = (x, y, [None if field is None else self.rf.shadowing_sigma_db[state] * field.at(x, y)
                                   for state, field in enumerate(self._shadow)])
            tx.gain = None
        if self.rf.small_scale == "rician" and int(t_s // self.rf.coherence_s) != tx.fade_epoch:
            tx.fade_epoch = int(t_s // self.rf.coherence_s)
            # The first transmitter's stream is the one a single WET robot has always drawn.
            key = [self.seed, _FADE_STREAM, tx.fade_epoch] + ([tx.index] if tx.index else [])
            rng = np.random.default_rng(np.random.SeedSequence(key))
            every = np.ones(len(self.harvesters), dtype=bool)
            tx.fade = {True: small_scale_gain(self.rf.k_factor_db, every, rng),
                       False: small_scale_gain(self.rf.k_factor_db, ~every, rng)}
            tx.gain = None

    def _gains(self, tx: _Transmitter, crossed: np.ndarray, loss_db: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per link, its power at 1 m along the LOS line and along the NLOS line (infinite on open
        links: the LOS line alone holds there), with EIRP, penetration loss, shadowing and small-scale
        fade of its state."""
        fade_db = -loss_db
        for state, value in enumerate(tx.shadow_at[2] if tx.shadow_at else ()):
            if value is not None:
                mask = ~crossed if state == 0 else crossed
                fade_db = np.where(mask, fade_db + value, fade_db)
        gain = self.eirp_w * 10.0 ** (fade_db / 10.0)
        if tx.fade is not None:
            gain = gain * np.where(crossed, tx.fade[False], tx.fade[True])
        f = self.frequency_hz
        los_line = gain * 10.0 ** (-los_pathloss_1m_db(f) / 10.0)
        nlos_line = np.where(crossed, gain * 10.0 ** (-nlos_pathloss_1m_db(f) / 10.0), np.inf)
        return los_line, nlos_line

    def crossings(self, x: float, y: float, dx: np.ndarray, dy: np.ndarray, d: np.ndarray,
                  transmitter_body: int | None, only: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Per link (of those in `only`, when given; the others read as open), the summed loss of the
        blockers its ray crosses and whether it crosses any."""
        k = len(d)
        loss, crossed = np.zeros(k), np.zeros(k, dtype=bool)
        origin = np.array([x, y])
        near = self._near_blockers(origin, self.harvesters, transmitter_body)
        rays = np.nonzero(near if only is None else near * only)[0]
        # A ray runs from the transmitter's footprint to the harvester's surface (fractions of the link):
        # neither body is a blocker.
        own = ROBOT_RADIUS_M + 1e-3 if transmitter_body is not None else 0.0
        lo = np.minimum(own / d[rays], 1.0)
        hi = np.maximum(d[rays] - HARVESTER_RADIUS_M, 0.0) / d[rays]
        rays, lo, hi = rays[hi > lo], lo[hi > lo], hi[hi > lo]
        near = near[rays]
        if not len(rays):
            return loss, crossed
        link = np.column_stack([dx[rays], dy[rays]])
        height = np.full((len(rays), 1), self.ray_z_m)
        starts = np.hstack([origin + link * lo[:, None], height])
        stops = np.hstack([origin + link * hi[:, None], height])
        seen: list[set[int]] = [set() for _ in rays]
        todo = np.arange(len(rays))  # rays still worth asking for their next hit
        for n in range(MAX_HITS):
            hits = self.pb.rayTestBatch(starts[todo].tolist(), stops[todo].tolist(), reportHitNumber=n,
                                        fractionEpsilon=1e-6, collisionFilterMask=BLOCKER_GROUP,
                                        physicsClientId=self.client_id)
            hit_again = []
            for j, hit in zip(todo, hits, strict=True):
                body = hit[0]
                if body < 0:
                    continue
                if body != transmitter_body and body in self.blockers and body not in seen[j]:
                    seen[j].add(body)
                    loss[rays[j]] += self.blockers[body]
                    crossed[rays[j]] = True
                if len(seen[j]) < near[j]:  # a blocker it passes near may lie further along
                    hit_again.append(j)
            if not hit_again:
                break
            todo = np.array(hit_again)
        return loss, crossed

    def _near_blockers(self, origin: np.ndarray, ends: np.ndarray, transmitter_body: int | None) -> np.ndarray:
        """How many blockers' footprints each segment origin -> ends[i] comes within RAY_MARGIN_M of (an
        obstacle counts as MAX_HITS: the 2D test does not count them): only those rays are cast, and
        each is asked for no more hits than that."""
        near = np.zeros(len(ends), dtype=int)
        if self._footprints is not None:
            starts = np.broadcast_to(origin, ends.shape)
            near += MAX_HITS * (self._footprints.segment_clearance(starts, ends, RAY_MARGIN_M) <= RAY_MARGIN_M)
        others = [body for body in self.robots if body != transmitter_body]
        if others:
            centres = np.array([self.pb.getBasePositionAndOrientation(body, physicsClientId=self.client_id)[0][:2]
                                for body in others])
            near += (_point_segments2(centres, origin, ends) <= (ROBOT_RADIUS_M + RAY_MARGIN_M) ** 2).sum(axis=0)
        return near


def _point_segments2(points: np.ndarray, origin: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Squared distance from each point (P, 2) to each segment origin -> ends[i] (S, 2): (P, S)."""
    seg = ends - origin
    length2 = np.maximum(seg[:, 0] * seg[:, 0] + seg[:, 1] * seg[:, 1], 1e-18)
    rel = points - origin
    t = np.clip(rel @ seg.T / length2, 0.0, 1.0)
    gx = rel[:, :1] - t * seg[:, 0]
    gy = rel[:, 1:] - t * seg[:, 1]
    return gx * gx + gy * gy


def ray_height_m(obstacle_heights: Sequence[float]) -> float:
    """The rays' height: through a robot's body, and through the lowest obstacle too."""
    return min([RAY_Z_M, *(h / 2.0 for h in obstacle_heights)])
