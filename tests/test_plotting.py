"""planner.plotting: what a reader of the figures needs is on them (scales, labels, names)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest

from planner.plotting import plot_run, plot_scene, plot_timeseries, save_figure, scene_aspect
from planner.problem import load
from planner.rollout import rollout


@pytest.fixture(scope="module")
def runs():
    p = load("paper-fig4")
    return rollout(p), rollout(p, avoidance=False)


def _legend(ax) -> list[str]:
    legend = ax.get_legend()
    return [] if legend is None else [t.get_text() for t in legend.get_texts()]


def test_scene_colours_mean_time_and_a_colour_bar_says_so(runs):
    on, _ = runs
    ax = plot_scene(on)
    bars = [a for a in ax.figure.axes if a is not ax]
    assert len(bars) == 1 and bars[0].get_ylabel() == "time of the arm snapshot [s]"
    assert bars[0].get_ylim() == pytest.approx((0.0, 1.7))
    plt.close(ax.figure)


def test_a_collision_is_drawn_with_the_link_from_1_the_obstacle_and_the_time(runs):
    _, off = runs
    ax = plot_scene(off, colorbar=False)
    first = off.contacts()[0]
    assert f"first contact, t = {first.first:.2f} s:\nlink 3 with block" in _legend(ax)
    assert "COLLISION" in ax.get_title() and "avoidance off" in ax.get_title()
    plt.close(ax.figure)


def test_obstacle_names_sit_above_their_obstacle_and_inside_the_limits(runs):
    on, _ = runs
    ax = plot_scene(on, colorbar=False)
    block = np.asarray(on.problem.obstacles[0].vertices)
    (name,) = [t for t in ax.texts if t.get_text() == "block"]
    _, y = name.xy
    assert y == pytest.approx(block[:, 1].max()) and name.get_va() == "bottom"
    low, high = ax.get_ylim()
    assert high >= block[:, 1].max() + 0.05 * (high - low)  # room for the name
    plt.close(ax.figure)


def test_scene_limits_hug_the_scene(runs):
    on, _ = runs
    ax = plot_scene(on, colorbar=False)
    pts = np.vstack([on.link_vertices.reshape(-1, 2), on.x_d,
                     np.asarray(on.problem.obstacles[0].vertices)])
    span = np.ptp(pts, axis=0)
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert x1 - x0 <= 1.15 * span[0] and y1 - y0 <= 1.2 * span[1]
    assert scene_aspect(on) == pytest.approx(span[1] / span[0], rel=0.1)
    plt.close(ax.figure)


def test_timeseries_name_each_run_once_and_label_the_threshold_and_contact_lines(runs):
    on, off = runs
    fig = plt.figure()
    axes = fig.subplots(4, 1, sharex=True)
    plot_timeseries(on, axes)
    plot_timeseries(off, axes, linestyle="--")
    assert _legend(axes[0]) == ["avoidance on", "J_min = 0.05 (avoidance threshold)",
                                "avoidance off"]
    assert _legend(axes[1]) == ["contact (clearance 0)"]
    assert _legend(axes[2]) == []
    assert _legend(axes[3]) == ["tau1", "tau2", "tau3", "tau4", "avoidance on",
                                "avoidance off"]
    assert axes[0].get_ylabel() == "J (paper, dimensionless)"
    plt.close(fig)


def test_a_length_metric_labels_its_unit(runs):
    import dataclasses

    p = load("paper-fig4")
    p = p.replace(avoidance=dataclasses.replace(p.avoidance, metric="distance", j_min=5.0))
    traj = rollout(p.replace(simulation=dataclasses.replace(p.simulation, duration=0.05)))
    fig = plt.figure()
    axes = fig.subplots(4, 1)
    plot_timeseries(traj, axes)
    assert axes[0].get_ylabel() == "D [mm]"
    assert _legend(axes[0])[1] == "D_min = 5 mm (avoidance threshold)"
    plt.close(fig)


def test_plot_run_writes_one_figure_with_both_runs(runs, tmp_path):
    on, off = runs
    path = save_figure(plot_run(on, off), tmp_path / "run.png")
    assert path.stat().st_size > 20_000
