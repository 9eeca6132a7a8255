"""Plan and comparison figures: real PNGs with something drawn, written anywhere, no figures left open."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import matplotlib.pyplot as plt
import numpy as np
import pytest

from planner.models import Channel, Codebook, EnergyModel, HarvesterCurve, MotionModel
from planner.plan import Plan, make_plan
from planner.problem import Problem
from testbed.viz.figures import plot_comparison, plot_plan

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture()
def problem() -> Problem:
    """Three harvesters in a 4 m x 3 m room."""
    return Problem(
        name="tiny",
        harvesters=np.array([[1.0, 1.0], [3.0, 1.2], [2.2, 2.5]]),
        requirement_j=np.full(3, 0.05),
        start=np.array([0.4, 0.4]),
        area_m=(4.0, 3.0),
        energy=EnergyModel(3.0, Channel(), HarvesterCurve(), Codebook()),
        motion=MotionModel(0.2),
    )


@pytest.fixture()
def plan(problem: Problem) -> Plan:
    """Two stops, one using two beams, with a few candidates drawn behind them."""
    anchors = np.array([[1.8, 1.0], [2.2, 1.8]])
    dwell = np.array([[4.0, 6.5, 0.0], [0.0, 0.0, 3.0]])
    candidates = np.array([[0.5, 0.5], [1.5, 1.5], [2.5, 0.5], [3.5, 2.5], [1.8, 1.0], [2.2, 1.8]])
    return make_plan(problem, "joint", anchors, dwell, candidates=candidates)


def assert_nontrivial_png(path: Path) -> None:
    """The file is a PNG larger than 300 x 300 pixels that is not one flat colour."""
    assert path.read_bytes()[:8] == PNG_MAGIC
    image = mpimg.imread(path)
    assert image.shape[0] > 300 and image.shape[1] > 300
    rgb = np.round(image[..., :3] * 255).astype(np.uint32)
    colours = np.unique(rgb[..., 0] << 16 | rgb[..., 1] << 8 | rgb[..., 2])
    assert len(colours) > 10


def test_plot_plan_writes_a_png(problem: Problem, plan: Plan, tmp_path: Path) -> None:
    out = plot_plan(problem, plan, tmp_path / "plan.png")
    assert out == tmp_path / "plan.png"
    assert_nontrivial_png(out)
    assert plt.get_fignums() == []


def test_plot_plan_creates_parents_and_takes_str_and_title(problem: Problem, plan: Plan, tmp_path: Path) -> None:
    target = tmp_path / "a" / "b" / "plan.png"
    out = plot_plan(problem, plan, str(target), title="tiny room")
    assert isinstance(out, Path) and out == target
    assert_nontrivial_png(out)
    assert plt.get_fignums() == []


def test_plot_plan_without_stops(problem: Problem, tmp_path: Path) -> None:
    empty = make_plan(problem, "joint", np.array([[2.0, 1.5]]), np.zeros((1, 3)))  # the stop is dropped
    assert len(empty.anchors) == 0
    assert_nontrivial_png(plot_plan(problem, empty, tmp_path / "empty.png"))
    assert plt.get_fignums() == []


def test_plot_comparison_writes_a_png(tmp_path: Path) -> None:
    rows = [("joint", 110.0, 500.0), ("visit-each", 117.0, 744.0), ("sequential", 94.0, 877.0)]
    out = plot_comparison(rows, tmp_path / "cmp" / "schemes.png")
    assert out == tmp_path / "cmp" / "schemes.png"
    assert_nontrivial_png(out)
    assert plt.get_fignums() == []
