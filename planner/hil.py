"""Hardware-in-the-loop, the pure half: refit the planner's models from one round's measurements.

A round's log is read elsewhere into a `Measurements` value; from it the motion time model
learns every driven edge, a per-leg overhead and a per-metre factor (and optionally a coarse
pace grid), the channel and harvester curves are refitted by least squares, and the candidate
anchors are refined around the anchors used, so that the next plan fits the environment
instead of the ideal model (the paper's Section III, Fig. 2).
"""

from __future__ import annotations

import logging
import warnings
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import OptimizeWarning, curve_fit, least_squares

from planner.anchors import Candidates, candidate_anchors, repair_anchor
from planner.floor import crossings
from planner.models import (
    MIN_DISTANCE_M,
    Channel,
    EnergyModel,
    HarvesterCurve,
    MotionModel,
    PaceGrid,
    harvested_power_w,
    motion_times,
)
from planner.plan import Plan
from planner.problem import Problem
from planner.radio import Blockage

log = logging.getLogger(__name__)

Leg = tuple[tuple[float, float], tuple[float, float], float]

# Legs shorter than this are not motion worth modelling (the robot is already there).
MIN_LEG_M = 0.05
# The overhead is fitted from this many legs of distinct lengths on; below, only the factor.
MIN_LEGS_FOR_OVERHEAD = 4
MIN_LENGTH_RATIO = 1.5  # longest / shortest leg, for the overhead to be identifiable
SCALE_BOUNDS = (0.2, 20.0)
# Beside an overhead, the factor is not below 1: no leg is driven faster than top speed, and a fit
# that says so has let the overhead absorb part of the distance.
AFFINE_SCALE_MIN = 1.0
PACE_RIDGE = 0.05  # pulls a cell's pace towards 1 with the weight of this much squared leg fraction
PACE_BOUNDS = (0.5, 4.0)
MIN_CHANNEL_SAMPLES = 8
MIN_CHANNEL_DISTANCES = 3  # distinct distances (to 1 cm)
MIN_DISTANCE_RATIO = 1.5  # farthest / nearest sample, or the exponent is not identifiable
MIN_CURVE_SAMPLES = 20
MIN_CURVE_LEVELS = 5  # distinct input powers (to 0.1 %)
MIN_POWER_RATIO = 2.0  # highest / lowest input power
# Relative residuals for the harvester curve, floored near the sensitivity threshold.
CURVE_SIGMA_FLOOR = 0.01
DEDUP_M = 0.02


@dataclass(frozen=True)
class Measurements:
    """What one (or several) rounds measured: leg times, and received and harvested power samples.

    `legs` are (from_xy, to_xy, measured_s) between consecutive stops; `distances_m`, `p_in_w`
    and `p_dc_w` are samples taken while the harvester was inside the beam (p_in > 0), `los` each
    sample's line of sight (all true where not given), `tx_xy` and `rx_xy` the transmitter's and the
    harvester's positions (empty where not given); `paths` optionally holds the driven path of each
    leg as a (T, 2) array, in `legs` order.
    """

    legs: tuple[Leg, ...] = ()
    distances_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    p_in_w: np.ndarray = field(default_factory=lambda: np.zeros(0))
    p_dc_w: np.ndarray = field(default_factory=lambda: np.zeros(0))
    paths: tuple[np.ndarray, ...] = ()
    los: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    tx_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    rx_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    def __post_init__(self) -> None:
        legs = tuple(((float(a[0]), float(a[1])), (float(b[0]), float(b[1])), float(s)) for a, b, s in self.legs)
        object.__setattr__(self, "legs", legs)
        for name in ("distances_m", "p_in_w", "p_dc_w"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), float).ravel())
        object.__setattr__(self, "paths", tuple(np.asarray(p, float).reshape(-1, 2) for p in self.paths))
        n = len(self.distances_m)
        los = np.asarray(self.los, bool).ravel()
        object.__setattr__(self, "los", los if len(los) else np.ones(n, dtype=bool))
        for name in ("tx_xy", "rx_xy"):
            xy = np.asarray(getattr(self, name), float).reshape(-1, 2)
            object.__setattr__(self, name, xy if len(xy) else np.full((n, 2), np.nan))
        if not n == len(self.p_in_w) == len(self.p_dc_w) == len(self.los) == len(self.tx_xy) == len(self.rx_xy):
            raise ValueError("distances_m, p_in_w, p_dc_w, los, tx_xy and rx_xy must have one entry per sample")
        if self.paths and len(self.paths) != len(self.legs):
            raise ValueError("paths, when given, must have one entry per leg")


def combine(*rounds: Measurements) -> Measurements:
    """Several rounds' measurements as one (paths kept only if every round has them)."""
    paths = sum((r.paths for r in rounds), ()) if all(r.paths or not r.legs for r in rounds) else ()
    return Measurements(
        legs=sum((r.legs for r in rounds), ()),
        distances_m=np.concatenate([r.distances_m for r in rounds] or [np.zeros(0)]),
        p_in_w=np.concatenate([r.p_in_w for r in rounds] or [np.zeros(0)]),
        p_dc_w=np.concatenate([r.p_dc_w for r in rounds] or [np.zeros(0)]),
        paths=paths,
        los=np.concatenate([r.los for r in rounds] or [np.zeros(0, dtype=bool)]),
        tx_xy=np.concatenate([r.tx_xy for r in rounds] or [np.zeros((0, 2))]),
        rx_xy=np.concatenate([r.rx_xy for r in rounds] or [np.zeros((0, 2))]),
    )


# ---------------------------------------------------------------------------------------------
# Motion


def _edge_key(a: tuple[float, float], b: tuple[float, float]) -> tuple:
    # motion_times matches edges to 1e-6 m; grouping to the same resolution merges repeats.
    return (round(a[0], 6), round(a[1], 6), round(b[0], 6), round(b[1], 6))


def measured_edges(m: Measurements) -> dict[tuple, Leg]:
    """Mean measured time per directed edge (legs shorter than MIN_LEG_M left out)."""
    groups: dict[tuple, list[Leg]] = defaultdict(list)
    for a, b, s in m.legs:
        if np.hypot(b[0] - a[0], b[1] - a[1]) >= MIN_LEG_M and s > 0 and np.isfinite(s):
            groups[_edge_key(a, b)].append((a, b, s))
    return {k: (g[0][0], g[0][1], float(np.mean([s for _, _, s in g]))) for k, g in groups.items()}


def _fit_factor(x: np.ndarray, t: np.ndarray, loss: str) -> float:
    """b minimising relative error of b * x against t."""
    if loss == "linear":
        return float(np.clip(np.sum(x / t) / np.sum((x / t) ** 2), *SCALE_BOUNDS))
    res = least_squares(lambda p: (p[0] * x - t) / t, [float(np.median(t / x))], bounds=SCALE_BOUNDS,
                        loss=loss, f_scale=0.05)
    return float(res.x[0])


def _fit_affine(x: np.ndarray, t: np.ndarray, loss: str) -> tuple[float, float]:
    """(a, b) minimising relative error of a + b * x against t, a >= 0, b >= AFFINE_SCALE_MIN."""
    b0 = float(np.clip(np.median(t / x), AFFINE_SCALE_MIN, SCALE_BOUNDS[1]))
    res = least_squares(lambda p: (p[0] + p[1] * x - t) / t, [0.0, b0],
                        bounds=([0.0, AFFINE_SCALE_MIN], [np.inf, SCALE_BOUNDS[1]]), loss=loss, f_scale=0.05)
    return float(res.x[0]), float(res.x[1])


def fit_leg_times(
    straight_s: np.ndarray, measured_s: np.ndarray, *, overhead: bool | None = None, loss: str = "linear"
) -> tuple[float, float]:
    """(overhead_s, factor) of measured = overhead + factor * straight-line time.

    Relative residuals (noise grows with leg time, and short edges matter to the planner as much
    as long ones). `overhead` None fits the overhead whenever there are enough legs of distinct
    lengths to tell it from the factor: a robot that stops at every anchor pays a fixed time per leg
    (braking, turning to the beam, accelerating), which the factor alone spreads over the metres
    and so prices long legs too high and extra stops too low.
    """
    x = np.asarray(straight_s, float)
    t = np.asarray(measured_s, float)
    if not len(x):
        raise ValueError("no legs to fit")
    if overhead is None:
        overhead = len(x) >= MIN_LEGS_FOR_OVERHEAD and x.max() >= MIN_LENGTH_RATIO * x.min()
    if overhead and len(x) >= 2:
        return _fit_affine(x, t, loss)
    return 0.0, _fit_factor(x, t, loss)


def _segment_fractions(grid: PaceGrid, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Fraction of the segment a -> b inside each cell: shape (nx * ny,)."""
    ix, iy, w = grid.pieces(a, b - a)
    return np.bincount(ix * grid.shape[1] + iy, weights=w, minlength=grid.shape[0] * grid.shape[1])


def _pace_solve(x: np.ndarray, t: np.ndarray, frac: np.ndarray, with_a: bool) -> tuple[float, float, np.ndarray]:
    """(a, b, delta) minimising relative error of a + x * (b + frac . delta) against t, ridge on delta."""
    n = len(x)
    cols = [np.ones(n)] if with_a else []
    design = np.column_stack([*cols, x, x[:, None] * frac]) / t[:, None]
    ridge = np.zeros(design.shape[1])
    ridge[len(cols) + 1:] = PACE_RIDGE
    sol = np.linalg.solve(design.T @ design + np.diag(ridge), design.T @ np.ones(n))
    if with_a and sol[0] < 0:
        return _pace_solve(x, t, frac, False)
    a = float(sol[0]) if with_a else 0.0
    return a, float(sol[len(cols)]), sol[len(cols) + 1:]


def _distance_m(motion: MotionModel, a: Sequence[float], b: Sequence[float]) -> float:
    """The leg's length as the motion model measures it: round the floor's obstacles, or straight."""
    if motion.floor is not None:
        return float(motion.floor.lengths(np.asarray([a], float), np.asarray([b], float))[0, 0])
    return float(np.hypot(b[0] - a[0], b[1] - a[1]))


def fit_pace(
    legs: list[Leg], velocity_mps: float, cell_m: float, extent_m: tuple[float, float],
    overhead: bool | None = None, distances_m: np.ndarray | None = None,
) -> tuple[float, float, PaceGrid]:
    """(overhead_s, factor, pace grid) fitted jointly: measured = a + x * factor * (mean pace along).

    One linear least-squares solve in relative residuals, a ridge pulling each cell's pace
    towards 1 (cells no leg crosses stay at 1, so undriven regions take the common factor).
    `overhead` None fits the overhead whenever the legs can tell it from the factor (as
    `fit_leg_times`).
    """
    shape = (max(1, int(np.ceil(extent_m[0] / cell_m))), max(1, int(np.ceil(extent_m[1] / cell_m))))
    flat = PaceGrid(cell_m, tuple(tuple(1.0 for _ in range(shape[1])) for _ in range(shape[0])))
    ends = [(np.asarray(a), np.asarray(b)) for a, b, _ in legs]
    x = (np.array([np.linalg.norm(b - a) for a, b in ends]) if distances_m is None
         else np.asarray(distances_m, float)) / velocity_mps
    t = np.array([s for _, _, s in legs])
    frac = np.array([_segment_fractions(flat, a, b) for a, b in ends])
    if overhead is None:
        overhead = len(x) >= MIN_LEGS_FOR_OVERHEAD and x.max() >= MIN_LENGTH_RATIO * x.min()
    a, b, delta = _pace_solve(x, t, frac, bool(overhead))
    b = float(np.clip(b, *SCALE_BOUNDS))
    pace = np.clip(1.0 + delta / b, *PACE_BOUNDS).reshape(shape)
    return a, b, PaceGrid(cell_m, tuple(tuple(float(v) for v in row) for row in pace))


def refit_motion(
    motion: MotionModel,
    m: Measurements,
    *,
    overhead: bool | None = None,
    loss: str = "linear",
    mirror: bool = True,
    keep_edges: bool = True,
    pace_cell_m: float | None = None,
    extent_m: tuple[float, float] | None = None,
) -> MotionModel:
    """The motion model refitted to measured legs: driven edges exact, the rest overhead + factor.

    The old measured edges (earlier rounds) are kept and count as data unless `keep_edges` is
    False; a leg driven again replaces its edge. With `mirror`, the reverse of an edge driven
    this round, unless itself driven, takes the driven time (replacing an older one), so a tour
    and its reverse cost the same. `loss` is
    scipy's least_squares loss ("soft_l1" or "huber" resist a one-off collision detour). With
    `pace_cell_m` (and the floor's `extent_m`), a coarse pace grid is fitted jointly with the
    overhead and factor instead (plain least squares, `loss` unused). Without legs
    the model is returned unchanged.
    """
    new = measured_edges(m)
    if not new:
        log.info("no legs measured: motion model kept")
        return motion
    edges: dict[tuple, Leg] = {}
    if keep_edges:
        edges.update({_edge_key(a, b): (a, b, s) for a, b, s in motion.edges})
    edges.update(new)
    if mirror:
        for a, b, s in new.values():
            if _edge_key(b, a) not in new:
                edges[_edge_key(b, a)] = (b, a, s)
    # A mirrored pair is one measurement, not two.
    unique = {(min(_edge_key(a, b), _edge_key(b, a)), s): (a, b, s) for a, b, s in edges.values()}
    data = list(unique.values())
    # The model's own distance: round the obstacles when the floor has them (straight otherwise).
    straight = np.array([_distance_m(motion, a, b) / motion.velocity_mps for a, b, _ in data])
    measured = np.array([s for _, _, s in data])
    pace = None
    if pace_cell_m is None:
        overhead_s, factor = fit_leg_times(straight, measured, overhead=overhead, loss=loss)
    else:
        if extent_m is None:
            ends = np.array([p for a, b, _ in data for p in (a, b)])
            extent_m = (float(ends[:, 0].max()), float(ends[:, 1].max()))
        overhead_s, factor, pace = fit_pace(data, motion.velocity_mps, pace_cell_m, extent_m, overhead,
                                            distances_m=straight * motion.velocity_mps)
    # What the rounds measured replaces what the kinematic model predicted.
    return replace(motion, scale=factor, overhead_s=overhead_s, pace=pace, edges=tuple(edges.values()),
                   kinematics=None)


# ---------------------------------------------------------------------------------------------
# Energy


def _distinct(values: np.ndarray, resolution: float) -> int:
    return len(np.unique(np.round(values / resolution)))


def refit_channel(energy: EnergyModel, distances_m: np.ndarray, p_in_w: np.ndarray) -> Channel:
    """Pathloss at 1 m and exponent fitted to (distance, P_in) in dB; rx_gain held.

    Keeps the old channel with fewer than MIN_CHANNEL_SAMPLES samples, fewer than
    MIN_CHANNEL_DISTANCES distinct distances, a farthest / nearest ratio under
    MIN_DISTANCE_RATIO, or a fit that fails or is no better than the old channel.
    """
    ch = energy.channel
    d = np.asarray(distances_m, float)
    p = np.asarray(p_in_w, float)
    ok = np.isfinite(d) & np.isfinite(p) & (p > 0) & (d >= MIN_DISTANCE_M)
    d, p = d[ok], p[ok]
    if (len(d) < MIN_CHANNEL_SAMPLES or _distinct(d, 0.01) < MIN_CHANNEL_DISTANCES
            or d.max() < MIN_DISTANCE_RATIO * d.min()):
        log.info("channel kept: %d usable samples over %s m", len(d),
                 f"{d.min():.2f}..{d.max():.2f}" if len(d) else "no distances")
        return ch
    y = 10.0 * np.log10(p)
    base = 10.0 * np.log10(energy.power_w) + ch.rx_gain_dbi

    def model(dist: np.ndarray, pathloss_1m_db: float, exponent: float) -> np.ndarray:
        return base - pathloss_1m_db - 10.0 * exponent * np.log10(dist)

    try:
        (pl, n), _ = curve_fit(model, d, y, p0=(ch.pathloss_1m_db, ch.exponent),
                               bounds=([-50.0, 0.5], [150.0, 8.0]))
    except (RuntimeError, ValueError) as err:
        log.info("channel kept: fit failed (%s)", err)
        return ch
    if np.sum((model(d, pl, n) - y) ** 2) >= np.sum((model(d, ch.pathloss_1m_db, ch.exponent) - y) ** 2):
        return ch
    return replace(ch, pathloss_1m_db=float(pl), exponent=float(n))


def refit_curve(curve: HarvesterCurve, p_in_w: np.ndarray, p_dc_w: np.ndarray) -> HarvesterCurve:
    """The logistic harvester curve fitted to (P_in, P_dc), starting from and bounded around `curve`.

    Parameters are fitted relative to the current ones (so all are of order one), residuals
    relative to P_dc. Keeps the old curve with fewer than MIN_CURVE_SAMPLES samples, fewer than
    MIN_CURVE_LEVELS distinct input powers, a highest / lowest ratio under MIN_POWER_RATIO, or a
    fit that fails or is no better than the old curve.
    """
    p = np.asarray(p_in_w, float)
    y = np.asarray(p_dc_w, float)
    ok = np.isfinite(p) & np.isfinite(y) & (p > 0) & (y >= 0)
    p, y = p[ok], y[ok]
    if (len(p) < MIN_CURVE_SAMPLES or _distinct(np.log(p), 1e-3) < MIN_CURVE_LEVELS
            or p.max() < MIN_POWER_RATIO * p.min() or y.max() <= 0):
        log.info("harvester curve kept: %d usable samples", len(p))
        return curve
    sigma = y + CURVE_SIGMA_FLOOR * y.max()

    def make(r_max: float, r0: float, r_tau: float, nu: float) -> HarvesterCurve:
        return HarvesterCurve(float(curve.p_max_w * r_max), float(curve.p0_w * r0), float(curve.tau * r_tau),
                              float(nu))

    def model(x: np.ndarray, r_max: float, r0: float, r_tau: float, nu: float) -> np.ndarray:
        return harvested_power_w(make(r_max, r0, r_tau, nu), x)

    lo = [0.1, 0.0, 0.05, min(-10.0, curve.nu - 1.0)]
    hi = [10.0, 20.0, 20.0, max(10.0, curve.nu + 1.0)]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OptimizeWarning)
            popt, _ = curve_fit(model, p, y, p0=[1.0, 1.0, 1.0, curve.nu], sigma=sigma, bounds=(lo, hi),
                                max_nfev=2000)
    except (RuntimeError, ValueError) as err:
        log.info("harvester curve kept: fit failed (%s)", err)
        return curve
    fitted = make(*popt)

    def cost(c: HarvesterCurve) -> float:
        return float(np.sum(((harvested_power_w(c, p) - y) / sigma) ** 2))

    if not all(np.isfinite((fitted.p_max_w, fitted.p0_w, fitted.tau, fitted.nu))) or cost(fitted) >= cost(curve):
        return curve
    return fitted


def refit_energy(energy: EnergyModel, m: Measurements) -> EnergyModel:
    """The energy model with the channel refitted to the open links' samples, the harvester curve to
    every sample, and (where the planner believes obstacles block) each material's loss to the samples
    through them."""
    inside = m.p_in_w > 0
    open_link = inside & m.los
    channel = refit_channel(energy, m.distances_m[open_link], m.p_in_w[open_link])
    curve = refit_curve(energy.curve, m.p_in_w[inside], m.p_dc_w[inside])
    fitted = replace(energy, channel=channel, curve=curve)
    if energy.blockage is None or not energy.blockage.obstacles:
        return fitted
    return replace(fitted, blockage=refit_blockage(fitted, m))


def _loss_groups(blockage: Blockage) -> list[str]:
    """Each obstacle's fitting group: its material, or the obstacle itself where it has its own loss."""
    names = blockage.materials or ("concrete",) * len(blockage.obstacles)
    return [f"obstacles[{i}]" if name == "loss_db" else name for i, name in enumerate(names)]


def blocked_samples(energy: EnergyModel, m: Measurements) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Samples through static obstacles: their indices, the obstacles each crosses (a (S, O) count
    matrix) and the loss each shows beyond the planner's NLOS line, dB."""
    assert energy.blockage is not None
    known = (m.p_in_w > 0) & ~m.los & np.all(np.isfinite(m.tx_xy), axis=1) & np.all(np.isfinite(m.rx_xy), axis=1)
    idx = np.nonzero(known)[0]
    seg, ob = crossings(m.rx_xy[idx], m.tx_xy[idx], energy.blockage.obstacles)
    counts = np.zeros((len(idx), len(energy.blockage.obstacles)))
    np.add.at(counts, (seg, ob), 1.0)
    through = counts.sum(axis=1) > 0  # the others were blocked by a robot alone, which no plan foresees
    idx, counts = idx[through], counts[through]
    d = np.maximum(m.distances_m[idx], MIN_DISTANCE_M)
    b, ch = energy.blockage, energy.channel
    line = np.maximum(ch.pathloss_1m_db + 10 * ch.exponent * np.log10(d),
                      b.nlos_pathloss_1m_db + 10 * b.nlos_exponent * np.log10(d))
    base = 10 * np.log10(energy.power_w) + ch.rx_gain_dbi - energy.fade_margin_db
    return idx, counts, base - line - 10 * np.log10(m.p_in_w[idx])


def refit_blockage(energy: EnergyModel, m: Measurements) -> Blockage:
    """Each material's penetration loss fitted (least squares, robust to links a robot also blocked)
    to the samples through the obstacles; a material with fewer than MIN_CHANNEL_SAMPLES keeps its loss."""
    b = energy.blockage
    assert b is not None
    _, counts, loss = blocked_samples(energy, m)
    groups = _loss_groups(b)
    names = sorted(set(groups))
    member = np.array([[g == name for name in names] for g in groups], float)  # (O, G)
    design = counts @ member  # (S, G): bodies of each group each sample crosses
    fit = [j for j in range(len(names)) if np.count_nonzero(design[:, j]) >= MIN_CHANNEL_SAMPLES]
    if not fit:
        log.info("penetration losses kept: %d samples through obstacles", len(loss))
        return b
    old = np.array([np.mean([b.loss_db[i] for i, g in enumerate(groups) if g == name]) for name in names])
    rest = [j for j in range(len(names)) if j not in fit]
    target = loss - design[:, rest] @ old[rest]
    rows = np.any(design[:, fit] > 0, axis=1)
    result = least_squares(lambda x: design[rows][:, fit] @ x - target[rows], old[fit], bounds=(0.0, 80.0),
                           loss="soft_l1", f_scale=3.0)
    new = old.copy()
    new[fit] = result.x
    per = {name: float(v) for name, v in zip(names, new, strict=True)}
    log.info("penetration losses refitted: %s", ", ".join(f"{k} {v:.2f} dB" for k, v in per.items()))
    return replace(b, loss_db=tuple(per[g] for g in groups))


def material_losses_db(blockage: Blockage) -> dict[str, float]:
    """Each fitting group's loss (a material, or an obstacle of its own loss), dB."""
    return {g: float(v) for g, v in zip(_loss_groups(blockage), blockage.loss_db, strict=True)}


def radio_models(energy: EnergyModel, m: Measurements) -> dict:
    """The refitted radio as plain data (the HIL rounds' models file): the open links' channel, the
    harvester curve, each material's loss (where obstacles block) and the spread left unexplained."""
    open_sigma, blocked_sigma = shadowing_spread_db(energy, m)
    ch, c = energy.channel, energy.curve
    out: dict = {"channel": {"pathloss_1m_db": ch.pathloss_1m_db, "exponent": ch.exponent, "rx_gain_dbi": ch.rx_gain_dbi},
                 "harvester_model": {"p_max_w": c.p_max_w, "p0_w": c.p0_w, "tau": c.tau, "nu": c.nu},
                 "shadowing_sigma_db": [None if np.isnan(v) else v for v in (open_sigma, blocked_sigma)]}
    if energy.blockage is not None:
        out["material_loss_db"] = material_losses_db(energy.blockage)
    return out


def with_radio_models(energy: EnergyModel, data: dict) -> EnergyModel:
    """The energy model with a models file's channel, curve and material losses (radio_models)."""
    fitted = replace(energy, channel=Channel(**data["channel"]), curve=HarvesterCurve(**data["harvester_model"]))
    if energy.blockage is None or "material_loss_db" not in data:
        return fitted
    losses = data["material_loss_db"]
    groups = _loss_groups(energy.blockage)
    return replace(fitted, blockage=replace(energy.blockage, loss_db=tuple(float(losses[g]) for g in groups)))


def shadowing_spread_db(energy: EnergyModel, m: Measurements) -> tuple[float, float]:
    """The spread of the samples about the model, dB: on open links, and through obstacles (NaN
    without samples) -- what shadow fading (and small-scale fading) leave unexplained."""
    inside = (m.p_in_w > 0) & m.los
    d = np.maximum(m.distances_m[inside], MIN_DISTANCE_M)
    ch = energy.channel
    predicted = 10 * np.log10(energy.power_w) + ch.rx_gain_dbi - ch.pathloss_1m_db - 10 * ch.exponent * np.log10(d)
    open_sigma = float(np.std(10 * np.log10(m.p_in_w[inside]) - predicted)) if inside.sum() > 1 else float("nan")
    if energy.blockage is None or not energy.blockage.obstacles:
        return open_sigma, float("nan")
    _, counts, loss = blocked_samples(energy, m)
    if len(loss) < 2:
        return open_sigma, float("nan")
    return open_sigma, float(np.std(loss - counts @ np.asarray(energy.blockage.loss_db, float)))


def refit(
    problem: Problem, m: Measurements, *, overhead: bool | None = None, loss: str = "linear",
    pace_cell_m: float | None = None,
) -> Problem:
    """The next round's problem: motion and energy models refitted to this round's measurements."""
    motion = refit_motion(problem.motion, m, overhead=overhead, loss=loss, pace_cell_m=pace_cell_m,
                          extent_m=problem.area_m)
    return replace(problem, motion=motion, energy=refit_energy(problem.energy, m))


# ---------------------------------------------------------------------------------------------
# Anchors


def _congestion_side(a: np.ndarray, b: np.ndarray, path: np.ndarray | None) -> float:
    """Which side of a -> b the driven path bulged to (+1 left, -1 right), 0 when unknown."""
    if path is None or len(path) < 2:
        return 0.0
    u = (b - a) / np.linalg.norm(b - a)
    offset = (path[:, 0] - a[0]) * -u[1] + (path[:, 1] - a[1]) * u[0]
    i = int(np.argmax(np.abs(offset)))
    return float(np.sign(offset[i])) if abs(offset[i]) > 0.05 else 0.0


def slow_legs(motion: MotionModel, m: Measurements, slow_factor: float = 1.15) -> list[int]:
    """Indices of legs slower than `slow_factor` times the model's prediction without measured edges."""
    base = replace(motion, edges=(), pace=None)
    out = []
    for i, (a, b, s) in enumerate(m.legs):
        if np.hypot(b[0] - a[0], b[1] - a[1]) < MIN_LEG_M:
            continue
        if s > slow_factor * motion_times(base, np.array([a]), np.array([b]))[0, 0]:
            out.append(i)
    return out


def refine_candidates(
    problem: Problem,
    plan: Plan,
    m: Measurements,
    candidates: Candidates | None = None,
    *,
    ring_m: float = 0.3,
    shift_m: tuple[float, ...] = (0.3, 0.6),
    slow_factor: float = 1.15,
) -> Candidates:
    """Candidates for the next round: the old ones, the plan's anchors as a warm start, a ring
    around each, and slow legs' anchors shifted sideways off the leg's line.

    Old points keep their indices. The plan's anchors (relocated off the list by the search) are
    added and form one more `initial` selection, so the next search starts from last round's
    plan. A leg is slow when it took `slow_factor` times what `problem.motion` predicts without
    its measured edges; its anchors are shifted perpendicular to it by each of `shift_m`, to the
    side the driven path bulged to (where there was room) or to both sides without a path, so
    the planner may route around the slow stretch. Every point kept satisfies the clearances.
    """
    base = candidates if candidates is not None else candidate_anchors(problem)
    points = list(base.points)
    kinds = list(base.kinds)
    keys = {tuple(np.round(p / DEDUP_M).astype(np.int64)) for p in points}

    def add(point: np.ndarray, kind: str) -> int | None:
        q = repair_anchor(problem, point)
        if q is None:
            return None
        key = tuple(np.round(q / DEDUP_M).astype(np.int64))
        if key in keys:
            # Already on offer: reuse the nearest existing point.
            return int(np.argmin(np.linalg.norm(np.asarray(points) - q, axis=1)))
        keys.add(key)
        points.append(q)
        kinds.append(kind)
        return len(points) - 1

    warm = [add(a, "previous") for a in plan.anchors]
    angles = np.linspace(0.0, 2 * np.pi, 6, endpoint=False)
    ring = ring_m * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    for a in plan.anchors:
        for offset in ring:
            add(a + offset, "refined")
    start = np.asarray(problem.start, float)
    for i in slow_legs(problem.motion, m, slow_factor):
        a, b, _ = m.legs[i]
        a_, b_ = np.asarray(a), np.asarray(b)
        u = (b_ - a_) / np.linalg.norm(b_ - a_)
        normal = np.array([-u[1], u[0]])
        side = _congestion_side(a_, b_, m.paths[i] if m.paths else None)
        sides = (side,) if side else (1.0, -1.0)
        for end in (a_, b_):
            if np.linalg.norm(end - start) < 1e-6:
                continue
            for sgn in sides:
                for s in shift_m:
                    add(end + sgn * s * normal, "detour")
    initial = base.initial
    chosen = tuple(sorted({i for i in warm if i is not None}))
    if chosen and chosen not in initial:
        initial = (*initial, chosen)
    return Candidates(np.array(points).reshape(-1, 2), tuple(kinds), initial)


# ---------------------------------------------------------------------------------------------
# Convergence


def plan_changed(a: Plan, b: Plan, tol_m: float = 0.05, tol_s: float = 0.5, rtol: float = 0.02) -> bool:
    """Whether two plans differ: another stop count or order, an anchor moved beyond `tol_m`, or a
    dwell (per stop and beam) differing by more than tol_s + rtol * |dwell|."""
    if a.anchors.shape != b.anchors.shape or a.dwell_s.shape != b.dwell_s.shape:
        return True
    if len(a.anchors) and np.max(np.linalg.norm(a.anchors - b.anchors, axis=1)) > tol_m:
        return True
    return bool(np.any(np.abs(a.dwell_s - b.dwell_s) > tol_s + rtol * np.abs(b.dwell_s)))
