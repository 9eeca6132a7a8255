"""Figures of plans (the paper's Fig. 3b) and of scheme comparisons, rendered off-screen to PNG."""

from __future__ import annotations

from collections.abc import Sequence
from itertools import pairwise
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.artist import Artist
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Rectangle, Wedge
from matplotlib.patches import Polygon as PolygonPatch
from matplotlib.text import Text
from matplotlib.transforms import Bbox

from planner.fleet_plan import FleetPlan
from planner.floor import Obstacle
from planner.plan import Plan
from planner.problem import Problem
from testbed.log.report import planned_mission_s, tours

DPI = 120
WEDGE_RADIUS_M = 1.2
# Beams are told apart by colour; green and blue are taken by harvesters and anchors.
ROBOT_COLOURS = ("tab:blue", "tab:purple", "tab:orange", "tab:cyan", "tab:brown", "tab:olive", "tab:pink")
BEAM_COLOURS = ("tab:orange", "tab:purple", "tab:red", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
AXES_WIDTH_IN = 7.0
# Where along a beam's sector its dwell label may go: fractions of the radius and of the half-width.
LABEL_RADII = (0.72, 0.55, 0.88, 0.4, 1.0)
LABEL_TURNS = (0.0, -0.4, 0.4, -0.75, 0.75)
LABEL_BOX = {"boxstyle": "round,pad=0.15", "facecolor": "white", "edgecolor": "none", "alpha": 0.75}
HARVESTER_LABEL_OFFSETS_PT = ((5, 5), (5, -5), (-5, 5), (-5, -5), (0, 7), (0, -7), (7, 0), (-7, 0))


def _seconds(s: float) -> str:
    """A duration short enough to print on a figure."""
    return f"{s:.0f} s" if s >= 10 else f"{s:.1f} s"


class _Labels:
    """Puts each label at the first spot that covers nothing already drawn, else the least covering."""

    def __init__(self, fig: plt.Figure, ax: plt.Axes):
        """Fix the axes' layout so that display-space boxes are final."""
        ax.apply_aspect()
        self.ax = ax
        self.renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]  # Agg's canvas has it
        self.px_per_pt = fig.dpi / 72.0
        self.frame = ax.get_window_extent(self.renderer)
        self.boxes = np.zeros((0, 4))  # display x0, y0, x1, y1
        self.weights = np.zeros(0)

    def _take(self, boxes: np.ndarray, weight: float) -> None:
        """Add display-space boxes that labels should not cover, with how much covering them costs."""
        self.boxes = np.vstack([self.boxes, boxes.reshape(-1, 4)])
        self.weights = np.concatenate([self.weights, np.full(len(boxes.reshape(-1, 4)), weight)])

    def block(self, x: float, y: float, size_pt: float) -> None:
        """Mark a marker of `size_pt` points at data (x, y) as not to be covered."""
        cx, cy = self.ax.transData.transform((x, y))
        half = size_pt * self.px_per_pt / 2.0
        self._take(np.array([cx - half, cy - half, cx + half, cy + half]), 1.0)

    def block_line(self, a: np.ndarray, b: np.ndarray, step_pt: float = 4.0) -> None:
        """Mark the segment between data points a and b as better not covered."""
        pa, pb = self.ax.transData.transform(np.vstack([a, b]))
        step = step_pt * self.px_per_pt
        n = max(2, int(np.linalg.norm(pb - pa) / step) + 1)
        pts = pa + np.linspace(0.0, 1.0, n)[:, None] * (pb - pa)
        self._take(np.hstack([pts - step / 2.0, pts + step / 2.0]), 0.3)

    def _cost(self, box: Bbox) -> float:
        """Weighted display area the box covers of what is taken, plus what sticks out of the axes."""
        b = self.boxes
        w = np.clip(np.minimum(b[:, 2], box.x1) - np.maximum(b[:, 0], box.x0), 0.0, None)
        h = np.clip(np.minimum(b[:, 3], box.y1) - np.maximum(b[:, 1], box.y0), 0.0, None)
        inside = Bbox.intersection(box, self.frame)
        outside = box.width * box.height - (inside.width * inside.height if inside is not None else 0.0)
        return float(np.sum(self.weights * w * h)) + 4.0 * outside

    def place(self, text: Text, spots: list[tuple[float, float]]) -> None:
        """Move the text to the best of the data-space spots and mark its box taken."""
        best, best_cost = spots[0], float("inf")
        for spot in spots:
            text.set_position(spot)
            cost = self._cost(text.get_window_extent(self.renderer))
            if cost < best_cost:
                best, best_cost = spot, cost
            if cost <= 0.0:
                break
        text.set_position(best)
        self._take(np.array(text.get_window_extent(self.renderer).extents), 1.0)

    def near(self, x: float, y: float, offsets_pt: tuple[tuple[float, float], ...]) -> list[tuple[float, float]]:
        """Data-space spots at the given point offsets from data (x, y)."""
        cx, cy = self.ax.transData.transform((x, y))
        inverse = self.ax.transData.inverted()
        return [tuple(inverse.transform((cx + dx * self.px_per_pt, cy + dy * self.px_per_pt)))
                for dx, dy in offsets_pt]


def _save(fig: plt.Figure, path: str | Path) -> Path:
    """Write the figure as PNG, creating parent directories, and close it."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        fig.savefig(out, format="png", dpi=DPI, bbox_inches="tight")
    finally:
        plt.close(fig)
    return out


OBSTACLE_COLOUR = "tan"


def _route(plan_start: np.ndarray, anchors: np.ndarray, paths: Sequence[Sequence[Sequence[float]]] | None) -> np.ndarray:
    """The planned route as points: along the plan's paths where it has them, else straight legs."""
    legs = list(paths or ())
    if not legs:
        return np.vstack([plan_start, anchors, plan_start])
    return np.array([legs[0][0]] + [p for leg in legs for p in leg[1:]], float).reshape(-1, 2)


def _obstacles(ax: plt.Axes, obstacles: tuple[Obstacle, ...]) -> None:
    """Obstacles as filled shapes on the floor."""
    for ob in obstacles:
        core = ob.core_array()
        patch = (Circle(tuple(core[0]), ob.radius_m) if ob.kind == "cylinder" else PolygonPatch(core, closed=True))
        patch.set(facecolor=OBSTACLE_COLOUR, edgecolor="saddlebrown", linewidth=0.8, zorder=2)
        ax.add_patch(patch)


def _arena(ax: plt.Axes, area_m: tuple[float, float], obstacles: tuple[Obstacle, ...] = ()) -> tuple[float, float]:
    """Axes over the floor with a little margin, metres, equal aspect, walls and obstacles drawn; (width, height)."""
    width, height = (float(v) for v in area_m)
    margin = 0.4
    ax.set_xlim(-margin, width + margin)
    ax.set_ylim(-margin, height + margin)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, linewidth=0.3, alpha=0.5)
    ax.add_patch(Rectangle((0.0, 0.0), width, height, fill=False, edgecolor="black", linewidth=2.0, zorder=1))
    _obstacles(ax, obstacles)
    return width, height


def plot_plan(problem: Problem, plan: Plan, path: str | Path, *, title: str | None = None) -> Path:
    """Draw the plan's route, anchors, beams and dwell over the area and harvesters; save PNG."""
    width, height = (float(v) for v in problem.area_m)
    axes_h = float(np.clip(AXES_WIDTH_IN * height / width, 3.5, 9.0))
    fig, ax = plt.subplots(figsize=(AXES_WIDTH_IN + 2.4, axes_h + 0.9))
    sectors = problem.planning_energy.codebook.sectors_deg
    radius = WEDGE_RADIUS_M
    anchors = np.asarray(plan.anchors, float).reshape(-1, 2)
    dwell_s = np.asarray(plan.dwell_s, float)
    start = np.asarray(plan.start, float)
    harvesters = np.asarray(problem.harvesters, float).reshape(-1, 2)

    _arena(ax, problem.area_m, problem.obstacles)
    stats = (f"{plan.scheme}: {len(anchors)} stops, motion {plan.motion_s:.1f} s, "
             f"charging {plan.charging_s:.1f} s, total {plan.total_s:.1f} s")
    ax.set_title(stats if title is None else f"{title}\n{stats}", fontsize=10)

    if len(plan.candidates):
        cand = np.asarray(plan.candidates, float).reshape(-1, 2)
        ax.scatter(cand[:, 0], cand[:, 1], s=6, color="lightgrey", zorder=3)

    route = _route(start, anchors, plan.paths)
    for a, b in pairwise(route):
        if np.allclose(a, b):
            continue
        ax.annotate("", xy=tuple(b), xytext=tuple(a), zorder=4,
                    arrowprops={"arrowstyle": "-|>", "color": "dimgrey", "linewidth": 1.2, "alpha": 0.85,
                                "shrinkA": 7, "shrinkB": 7, "mutation_scale": 12})

    ax.scatter(harvesters[:, 0], harvesters[:, 1], s=22, color="tab:green", edgecolor="darkgreen",
               linewidth=0.5, zorder=5)
    for s, (x, y) in enumerate(anchors, start=1):
        ax.plot(x, y, marker="s", markersize=11, color="tab:blue", markeredgecolor="navy", zorder=7)
        ax.text(x, y, str(s), fontsize=7, color="white", fontweight="bold", ha="center", va="center",
                zorder=8)
    ax.plot(start[0], start[1], marker="*", markersize=15, color="black", zorder=8)

    labels = _Labels(fig, ax)
    for x, y in anchors:
        labels.block(x, y, 13)
    labels.block(start[0], start[1], 15)
    for x, y in harvesters:
        labels.block(x, y, 6)
    for a, b in pairwise(route):
        labels.block_line(a, b)

    used_beams: set[int] = set()
    for anchor, dwell in zip(anchors, dwell_s, strict=True):
        for n, seconds in enumerate(dwell):
            if seconds <= 0:
                continue
            lo, hi = sectors[n]
            colour = BEAM_COLOURS[n % len(BEAM_COLOURS)]
            used_beams.add(n)
            ax.add_patch(Wedge(tuple(anchor), radius, lo, hi, facecolor=colour, edgecolor=colour,
                               alpha=0.22, linewidth=0.8, zorder=2))
            mid, half = (lo + hi) / 2.0, (hi - lo) / 2.0
            spots = []
            for rf in LABEL_RADII:
                for tf in LABEL_TURNS:
                    angle = np.radians(mid + tf * half)
                    spots.append(tuple(anchor + rf * radius * np.array([np.cos(angle), np.sin(angle)])))
            text = ax.text(spots[0][0], spots[0][1], _seconds(float(seconds)), fontsize=7, color=colour, ha="center",
                           va="center", zorder=6, fontweight="bold",
                           bbox=LABEL_BOX)
            labels.place(text, spots)

    for k, (x, y) in enumerate(harvesters):
        spots = labels.near(x, y, HARVESTER_LABEL_OFFSETS_PT)
        text = ax.text(spots[0][0], spots[0][1], str(k), fontsize=6, color="darkgreen", ha="center", va="center", zorder=6)
        labels.place(text, spots)

    handles: list[Artist] = [
        Line2D([], [], color="black", linewidth=2.0, label="walls"),
        Line2D([], [], linestyle="", marker="o", color="tab:green", label="harvester"),
        Line2D([], [], linestyle="", marker="o", markersize=4, color="lightgrey", label="candidate anchor"),
        Line2D([], [], linestyle="", marker="s", color="tab:blue", label="chosen anchor (visit order)"),
        Line2D([], [], linestyle="", marker="*", markersize=12, color="black", label="start"),
        Line2D([], [], color="dimgrey", marker=">", markersize=5, label="route"),
    ]
    handles += [Patch(facecolor=BEAM_COLOURS[n % len(BEAM_COLOURS)], alpha=0.35, label=f"beam {n} (dwell s)")
                for n in sorted(used_beams)]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False)
    return _save(fig, path)


def plot_fleet(problem: Problem, plan: FleetPlan, path: str | Path, *, title: str | None = None) -> Path:
    """Draw a fleet's tours, one colour per robot, with their anchors and beams' dwell; save PNG."""
    width, height = (float(v) for v in problem.area_m)
    axes_h = float(np.clip(AXES_WIDTH_IN * height / width, 3.5, 9.0))
    fig, ax = plt.subplots(figsize=(AXES_WIDTH_IN + 2.4, axes_h + 0.9))
    _arena(ax, problem.area_m, problem.obstacles)
    stats = f"{plan.scheme}: {len(plan.tours)} robots, makespan {plan.makespan_s:.1f} s"
    ax.set_title(stats if title is None else f"{title}\n{stats}", fontsize=10)
    harvesters = np.asarray(problem.harvesters, float).reshape(-1, 2)
    ax.scatter(harvesters[:, 0], harvesters[:, 1], s=22, color="tab:green", edgecolor="darkgreen",
               linewidth=0.5, zorder=5)
    sectors = problem.planning_energy.codebook.sectors_deg
    handles: list[Artist] = [Line2D([], [], linestyle="", marker="o", color="tab:green", label="harvester")]
    for r, (robot, tour) in enumerate(zip(plan.robots, plan.tours, strict=True)):
        colour = ROBOT_COLOURS[r % len(ROBOT_COLOURS)]
        route = _route(np.asarray(tour.start, float), tour.anchors, tour.paths)
        for a, b in pairwise(route):
            if not np.allclose(a, b):
                ax.annotate("", xy=tuple(b), xytext=tuple(a), zorder=4,
                            arrowprops={"arrowstyle": "-|>", "color": colour, "linewidth": 1.2, "alpha": 0.85,
                                        "shrinkA": 7, "shrinkB": 7, "mutation_scale": 12})
        for s, (anchor, dwell) in enumerate(zip(tour.anchors, tour.dwell_s, strict=True), start=1):
            for n, seconds in enumerate(dwell):
                if seconds > 0:
                    lo, hi = sectors[n]
                    ax.add_patch(Wedge(tuple(anchor), WEDGE_RADIUS_M, lo, hi, facecolor=colour, edgecolor=colour,
                                       alpha=0.15, linewidth=0.8, zorder=2))
            ax.plot(anchor[0], anchor[1], marker="s", markersize=11, color=colour, markeredgecolor="black", zorder=7)
            ax.text(anchor[0], anchor[1], str(s), fontsize=7, color="white", fontweight="bold", ha="center",
                    va="center", zorder=8)
        ax.plot(tour.start[0], tour.start[1], marker="*", markersize=15, color=colour, markeredgecolor="black",
                zorder=8)
        handles.append(Line2D([], [], color=colour, marker="s", markersize=6,
                              label=f"{robot}: {len(tour.anchors)} stops, {tour.total_s:.0f} s"))
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False)
    return _save(fig, path)


def plot_comparison(rows: list[tuple[str, float, float]], path: str | Path) -> Path:
    """Stacked bars of motion and charging seconds per (scheme, motion_s, charging_s) row; save PNG."""
    names = [str(r[0]) for r in rows]
    motion = np.array([float(r[1]) for r in rows])
    charging = np.array([float(r[2]) for r in rows])
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(max(4.5, 1.2 * len(rows) + 2.0), 4.5))
    ax.bar(x, motion, width=0.6, color="tab:blue", label="motion")
    ax.bar(x, charging, width=0.6, bottom=motion, color="tab:orange", label="charging")
    totals = motion + charging
    for xi, total in zip(x, totals, strict=True):
        ax.annotate(f"{total:.0f} s", (xi, total), xytext=(0, 3), textcoords="offset points",
                    ha="center", va="bottom", fontsize=8)
    ax.set_xticks(x, names, rotation=20 if len(rows) > 4 else 0)
    ax.set_ylabel("mission time (s)")
    ax.set_ylim(0, (totals.max() if len(rows) else 1.0) * 1.12 or 1.0)
    ax.set_title("Mission time by scheme", fontsize=10)
    ax.legend(fontsize=8, frameon=False)
    ax.grid(True, axis="y", linewidth=0.3, alpha=0.5)
    return _save(fig, path)


def plot_run(area_m: tuple[float, float], harvesters: np.ndarray, plan: dict,
             trajectories: dict[str, np.ndarray], path: str | Path, *, title: str | None = None,
             energy_ratio: np.ndarray | None = None, obstacles: tuple[Obstacle, ...] = ()) -> Path:
    """The driven routes of every robot over the planned one (the paper's Fig. 4a); save PNG.

    `trajectories` maps robot id to rows of (t, x, y, yaw); `energy_ratio` (received over
    required) colours the harvesters when given.
    """
    width, height = (float(v) for v in area_m)
    axes_h = float(np.clip(AXES_WIDTH_IN * height / width, 3.5, 9.0))
    fig, ax = plt.subplots(figsize=(AXES_WIDTH_IN + 2.4, axes_h + 0.9))
    _draw_run(ax, area_m, harvesters, plan, trajectories, title, energy_ratio, obstacles=obstacles)
    return _save(fig, path)


def plot_replay(log, entry: dict, path: str | Path, *, area_m: tuple[float, float] | None = None,
                harvesters: np.ndarray | None = None, obstacles: tuple[Obstacle, ...] = ()) -> Path:
    """From a log alone: every robot's trajectory over the arena, and each harvester's energy over time."""
    plan = entry["plan"]
    trajectories = {i: log.poses(i) for i in log.robot_ids()}
    if area_m is None:
        every = np.vstack([p[:, 1:3] for p in trajectories.values() if len(p)] + [np.zeros((1, 2))])
        top = np.ceil(every.max(axis=0))
        area_m = (float(top[0]), float(top[1]))
    if harvesters is None:
        harvesters = np.zeros((0, 2))
    requirement = np.zeros(0)
    fig, (ax, ax_e) = plt.subplots(1, 2, figsize=(15.0, 6.5), gridspec_kw={"width_ratios": [1.25, 1.0]})
    ratio = None
    energies = log.topic("/harvesters/energy")
    summaries = log.topic("/round/summary")
    if summaries:
        requirement = np.asarray(summaries[-1][1]["requirement_j"], float)
    if energies and len(requirement):
        ratio = np.asarray(energies[-1][1]["energy_j"], float) / np.maximum(requirement, 1e-12)
    title = (f"{plan.get('scenario', '')}: mission {entry['mission_s']:.1f} s (planned "
             f"{planned_mission_s(plan):.1f} s)" + ("" if entry["completed"] else " - INCOMPLETE"))
    _draw_run(ax, area_m, harvesters, plan, trajectories, title, ratio, legend_outside=False, obstacles=obstacles)
    if energies:
        t = np.array([ts for ts, _ in energies])
        e = np.array([m["energy_j"] for _, m in energies]) * 1e3
        for k in range(e.shape[1]):
            ax_e.plot(t, e[:, k], linewidth=1.0)
        if len(requirement):
            ax_e.axhline(float(np.max(requirement)) * 1e3, color="black", linestyle="--", linewidth=1.0,
                         label="requirement")
            ax_e.legend(loc="upper left", fontsize=8, frameon=False)
    for t_s, m in log.topic("/round"):
        if m["event"] == "dwell_start":
            ax_e.axvline(t_s, color="lightgrey", linewidth=0.6, zorder=0)
    ax_e.set_xlabel("simulated time (s)")
    ax_e.set_ylabel("harvested energy (mJ)")
    ax_e.set_title("energy per harvester (grey: a dwell starts)", fontsize=10)
    ax_e.grid(True, linewidth=0.3, alpha=0.5)
    return _save(fig, path)


def _draw_run(ax: plt.Axes, area_m: tuple[float, float], harvesters: np.ndarray, plan: dict,
              trajectories: dict[str, np.ndarray], title: str | None, energy_ratio: np.ndarray | None,
              legend_outside: bool = True, obstacles: tuple[Obstacle, ...] = ()) -> None:
    """Arena, obstacles, planned route and anchors, driven paths and harvesters on one axes."""
    _arena(ax, area_m, obstacles)
    if title:
        ax.set_title(title, fontsize=10)
    fleet = tours(plan)
    # One WET robot keeps the single-robot colours; a fleet's robots each get one of their own.
    colour = {robot: "tab:blue" if len(fleet) == 1 else ROBOT_COLOURS[n % len(ROBOT_COLOURS)]
              for n, (robot, _) in enumerate(fleet)}
    for robot, tour in fleet:
        start = np.asarray(tour["start"], float)
        anchors = np.array([s["anchor"] for s in tour["stops"]], float).reshape(-1, 2)
        route = _route(start, anchors, tour.get("paths"))
        ax.plot(route[:, 0], route[:, 1], linestyle="--", color="dimgrey", linewidth=1.2, zorder=3)
        for s, (x, y) in enumerate(anchors, start=1):
            ax.plot(x, y, marker="s", markersize=11, color=colour[robot], markeredgecolor="navy", alpha=0.6, zorder=7)
            ax.text(x, y, str(s), fontsize=7, color="white", fontweight="bold", ha="center", va="center", zorder=8)
        ax.plot(start[0], start[1], marker="*", markersize=15, color="black", zorder=8)
    for robot_id, poses in sorted(trajectories.items()):
        poses = np.asarray(poses, float).reshape(-1, 4)
        if robot_id in colour:
            ax.plot(poses[:, 1], poses[:, 2], color=colour[robot_id], linewidth=1.8, zorder=5)
        else:
            ax.plot(poses[:, 1], poses[:, 2], color="tab:red", linewidth=0.7, alpha=0.45, zorder=4)
    h = np.asarray(harvesters, float).reshape(-1, 2)
    if energy_ratio is None:
        ax.scatter(h[:, 0], h[:, 1], s=22, color="tab:green", edgecolor="darkgreen", linewidth=0.5, zorder=6)
    else:
        met = np.asarray(energy_ratio) >= 1.0 - 1e-6
        ax.scatter(h[met, 0], h[met, 1], s=22, color="tab:green", edgecolor="darkgreen", linewidth=0.5,
                   zorder=6)
        ax.scatter(h[~met, 0], h[~met, 1], s=40, color="white", edgecolor="tab:red", linewidth=1.5,
                   marker="X", zorder=6)
    handles = [
        Line2D([], [], color="black", linewidth=2.0, label="walls"),
        Line2D([], [], linestyle="", marker="o", color="tab:green", label="harvester (requirement met)"),
        Line2D([], [], linestyle="", marker="s", color="tab:blue", alpha=0.6, label="planned anchor"),
        Line2D([], [], linestyle="--", color="dimgrey", label="planned route"),
        *[Line2D([], [], color=c, linewidth=1.8, label=f"driven: {'WET robot' if len(fleet) == 1 else robot}")
          for robot, c in colour.items()],
        Line2D([], [], color="tab:red", alpha=0.45, label="driven: other robots"),
        Line2D([], [], linestyle="", marker="*", markersize=12, color="black", label="start"),
    ]
    if energy_ratio is not None and not np.all(np.asarray(energy_ratio) >= 1.0 - 1e-6):
        handles.insert(2, Line2D([], [], linestyle="", marker="X", color="tab:red", label="harvester short"))
    if legend_outside:
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    else:
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3, fontsize=8,
                  frameon=False)


def plot_hil(area_m: tuple[float, float], harvesters: np.ndarray, entries: list[dict], path: str | Path,
             *, title: str | None = None, obstacles: tuple[Obstacle, ...] = ()) -> Path:
    """HIL rounds: the planned route of each round over the floor, and mission time per round
    (planned against measured), as the paper's Fig. 4b and its round-by-round comparison."""
    fig, (ax, ax_t) = plt.subplots(1, 2, figsize=(14.0, 6.0), gridspec_kw={"width_ratios": [1.2, 1.0]})
    _arena(ax, area_m, obstacles)
    h = np.asarray(harvesters, float).reshape(-1, 2)
    ax.scatter(h[:, 0], h[:, 1], s=22, color="tab:green", edgecolor="darkgreen", linewidth=0.5, zorder=5,
               label="harvester")
    colours = plt.cm.viridis(np.linspace(0.0, 0.85, max(len(entries), 1)))
    for entry, colour in zip(entries, colours, strict=False):
        stops = 0
        for n, (_, tour) in enumerate(tours(entry["plan"])):  # a fleet's every tour, in the round's colour
            start = np.asarray(tour["start"], float)
            anchors = np.array([s["anchor"] for s in tour["stops"]], float).reshape(-1, 2)
            route = _route(start, anchors, tour.get("paths"))
            stops += len(anchors)
            ax.plot(anchors[:, 0], anchors[:, 1], "o", color=colour, markersize=5)
            ax.plot(route[:, 0], route[:, 1], "-", color=colour, linewidth=1.5,
                    label=f"round {entry['round']}: {sum(len(t['stops']) for _, t in tours(entry['plan']))} stops"
                    if n == 0 else None)
    for _, tour in tours(entries[0]["plan"]) if entries else ():
        ax.plot(tour["start"][0], tour["start"][1], marker="*", markersize=15, color="black", zorder=8)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    ax.set_title("planned route per round", fontsize=10)
    rounds = np.arange(1, len(entries) + 1)
    planned = [planned_mission_s(e["plan"]) for e in entries]
    measured = [e["mission_s"] for e in entries]
    ax_t.bar(rounds - 0.18, planned, width=0.36, color="lightgrey", edgecolor="grey", label="planned")
    ax_t.bar(rounds + 0.18, measured, width=0.36, color="tab:blue", label="measured")
    for x, v in zip(rounds, measured, strict=True):
        ax_t.text(x + 0.18, v, f"{v:.1f}", ha="center", va="bottom", fontsize=8)
    ax_t.set_xticks(rounds)
    ax_t.set_xlabel("round")
    ax_t.set_ylabel("mission time (s)")
    ax_t.legend(loc="lower right", fontsize=8, frameon=True)
    ax_t.grid(True, axis="y", linewidth=0.3, alpha=0.5)
    ax_t.set_title("mission time per round", fontsize=10)
    if title:
        fig.suptitle(title, fontsize=11)
    return _save(fig, path)


def plot_sweep(cells: Sequence[dict], modes: list[str], path: str | Path, *, vary: Sequence[str] = (),
               title: str | None = None) -> Path:
    """A sweep's mission time by cell: one group per scheme (and scenario, fleet size, varied values),
    one bar per mode, with the spread over seeds."""
    scenarios = {c["scenario"] for c in cells}
    summary: dict[str, dict] = {}
    for c in cells:
        label = c["scheme"] if not c["robots"] else f"{c['scheme']} x{c['robots']}"
        label += "".join(f"\n{key.rsplit('.', 1)[-1]}={c['vary'][key]}" for key in vary)
        label = f"{c['scenario']}\n{label}" if len(scenarios) > 1 else label
        summary.setdefault(label, {})[c["mode"]] = {"mission_s": {"mean": c["mission_s"], "sd": c["sd_s"]}}
    return plot_compare(summary, modes, path, title=title)


def plot_compare(summary: dict, modes: list[str], path: str | Path, *, title: str | None = None) -> Path:
    """Mission time by scheme, one bar per mode with the spread over seeds (the paper's Fig. 5)."""
    schemes = list(summary)
    x = np.arange(len(schemes))
    width = 0.8 / max(len(modes), 1)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.3 * len(schemes) + 2.0), 4.8))
    colours = {"perfect": "lightgrey", "centralized": "tab:blue", "distributed": "tab:orange"}
    top = 1.0
    for j, mode in enumerate(modes):
        means, sds, xs = [], [], []
        for i, scheme in enumerate(schemes):
            cell = summary[scheme].get(mode)
            if cell is None or cell["mission_s"]["mean"] is None:
                continue
            xs.append(x[i] + (j - (len(modes) - 1) / 2) * width)
            means.append(cell["mission_s"]["mean"])
            sds.append(cell["mission_s"]["sd"] or 0.0)
        if not xs:
            continue
        ax.bar(xs, means, width=width * 0.95, yerr=sds, capsize=3, color=colours.get(mode, "tab:green"),
               edgecolor="grey", linewidth=0.5, label=mode)
        for xi, m in zip(xs, means, strict=True):
            ax.annotate(f"{m:.0f}", (xi, m), xytext=(0, 3), textcoords="offset points", ha="center",
                        va="bottom", fontsize=7)
        top = max(top, *(a + b for a, b in zip(means, sds, strict=True)))
    ax.set_xticks(x, schemes, rotation=15)
    ax.set_ylabel("mission time (s)")
    ax.set_ylim(0, top * 1.15)
    ax.set_title(title or "Mission time by scheme", fontsize=10)
    ax.legend(fontsize=8, frameon=False)
    ax.grid(True, axis="y", linewidth=0.3, alpha=0.5)
    return _save(fig, path)
