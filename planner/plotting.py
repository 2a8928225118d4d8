"""Figures: the arm over its obstacles (paper Fig. 3 and 4) and the time series of a run.

Functions here draw on matplotlib Axes and return them; :func:`save_figure` writes a figure
atomically. Nothing here runs a simulation.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))  # no display on CI or servers

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backend_bases import FigureCanvasBase
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from planner._io import atomic_write
from planner.errors import InputError
from planner.rollout import Trajectory

__all__ = ["animate", "plot_run", "plot_scene", "plot_timeseries", "save_figure"]


def _joints(verts: np.ndarray) -> np.ndarray:
    """Joint positions (n+1, 2) from one sample's link vertices (n, v, 2), segments or boxes."""
    if verts.shape[1] == 2:
        return np.vstack([verts[:, 0], verts[-1, 1]])
    return np.vstack([(verts[:, 0] + verts[:, 3]) / 2, (verts[-1, 1] + verts[-1, 2]) / 2])


def plot_scene(traj: Trajectory, ax: Axes | None = None, *, frames: int = 12,
               title: str | None = None) -> Axes:
    """The arm drawn at ``frames`` regular instants over the obstacles (paper Fig. 3/4 style),
    with the end-effector path against the desired line. Lengths in the problem's unit."""
    ax = ax or plt.figure(figsize=(6, 5)).add_subplot()
    problem = traj.problem
    idx = np.linspace(0, len(traj.t) - 1, min(frames, len(traj.t))).round().astype(int)
    cmap = plt.get_cmap("viridis")
    for obs in problem.obstacles:
        moving = any(v != 0.0 for v in obs.velocity)
        for m, k in enumerate(idx if moving else idx[:1]):
            ax.add_patch(Polygon(obs.vertices_at(float(traj.t[k])), closed=True,
                                 facecolor="tab:red", edgecolor="darkred",
                                 alpha=0.12 + (0.5 if not moving else 0.4 * m / len(idx))))
        c = np.mean(obs.vertices, axis=0)
        ax.annotate(obs.name, c, ha="center", va="center", fontsize=8, color="darkred")
    for m, k in enumerate(idx):
        verts = traj.link_vertices[k]
        colour = cmap(m / max(len(idx) - 1, 1))
        joints = _joints(verts)
        ax.plot(joints[:, 0], joints[:, 1], "-o", color=colour, lw=1.5, ms=3, alpha=0.85)
        if verts.shape[1] > 2:
            for link in verts:
                ax.add_patch(Polygon(link, closed=True, fill=False, edgecolor=colour, lw=1))
    ax.plot(traj.x_d[:, 0], traj.x_d[:, 1], "k--", lw=1, label="desired $X_d$")
    ax.plot(traj.x[:, 0], traj.x[:, 1], color="tab:blue", lw=1.5, label="end effector $X$")
    ax.plot([0], [0], "ks", ms=6)
    ax.set_aspect("equal")
    ax.set_xlabel(f"x [{problem.length_unit}]")
    ax.set_ylabel(f"y [{problem.length_unit}]")
    state = "avoidance on" if problem.avoidance.enabled else "avoidance off"
    hit = "COLLISION" if traj.collided else "collision-free"
    ax.set_title(title or f"{problem.name} ({state}): {hit}", fontsize=10)
    ax.legend(loc="best", fontsize=8)
    ax.autoscale_view()
    return ax


def plot_timeseries(traj: Trajectory, axes: Sequence[Axes] | None = None,
                    label: str | None = None) -> Sequence[Axes]:
    """J(t), clearance(t), tracking error(t) and the torques(t) on four axes."""
    if axes is None:
        axes = plt.figure(figsize=(8, 8)).subplots(4, 1, sharex=True)
    unit = traj.problem.length_unit
    av = traj.problem.avoidance
    label = label or ("avoidance on" if av.enabled else "avoidance off")
    finite = np.isfinite(traj.J)
    axes[0].plot(traj.t[finite], traj.J[finite], label=label)
    axes[0].axhline(av.j_min, color="grey", ls=":", lw=1)
    axes[0].set_ylabel("J" if av.metric == "describing" else f"{av.metric} [{unit}]")
    axes[1].plot(traj.t, traj.clearance, label=label)
    axes[1].axhline(0.0, color="darkred", lw=1)
    axes[1].set_ylabel(f"clearance [{unit}]")
    axes[2].plot(traj.t, traj.error, label=label)
    axes[2].set_ylabel(f"|X_d - X| [{unit}]")
    axes[2].set_yscale("log")
    for i in range(traj.n):
        axes[3].plot(traj.t, traj.tau[:, i], lw=1, label=f"tau{i + 1} ({label})")
    axes[3].set_ylabel("torque [N m]")
    axes[3].set_xlabel("t [s]")
    for ax in axes[:3]:
        ax.legend(fontsize=8, loc="best")
    axes[3].legend(fontsize=6, ncol=2, loc="best")
    return axes


def plot_run(traj: Trajectory, baseline: Trajectory | None = None) -> Figure:
    """One figure: the scene (and the run without avoidance beside it) over the time series."""
    fig = plt.figure(figsize=(12, 9), layout="constrained")
    grid = fig.add_gridspec(4, 2 if baseline is None else 3)
    plot_scene(traj, fig.add_subplot(grid[:, 0]))
    col = 1
    if baseline is not None:
        plot_scene(baseline, fig.add_subplot(grid[:, 1]))
        col = 2
    axes = [fig.add_subplot(grid[i, col]) for i in range(4)]
    plot_timeseries(traj, axes)
    if baseline is not None:
        plot_timeseries(baseline, axes)
    return fig


def animate(traj: Trajectory, *, frames: int = 60, interval: int = 50):
    """A matplotlib animation of the run (the arm, the obstacles, the path so far)."""
    from matplotlib.animation import FuncAnimation

    fig, ax = plt.subplots(figsize=(5, 4.5))
    plot_scene(traj, ax, frames=1)
    for artist in list(ax.lines) + list(ax.patches):
        artist.remove()
    (arm_line,) = ax.plot([], [], "-o", color="tab:blue", lw=2, ms=4)
    (path_line,) = ax.plot([], [], color="tab:blue", lw=1)
    ax.plot(traj.x_d[:, 0], traj.x_d[:, 1], "k--", lw=1)
    patches = [ax.add_patch(Polygon(o.vertices_at(0.0), closed=True, facecolor="tab:red",
                                    alpha=0.5)) for o in traj.problem.obstacles]
    idx = np.linspace(0, len(traj.t) - 1, frames).round().astype(int)

    def draw(m: int):
        k = idx[m]
        joints = _joints(traj.link_vertices[k])
        arm_line.set_data(joints[:, 0], joints[:, 1])
        path_line.set_data(traj.x[: k + 1, 0], traj.x[: k + 1, 1])
        for patch, obs in zip(patches, traj.problem.obstacles, strict=True):
            patch.set_xy(obs.vertices_at(float(traj.t[k])))
        ax.set_title(f"{traj.problem.name}  t = {traj.t[k]:.2f} s", fontsize=10)
        return [arm_line, path_line, *patches]

    return FuncAnimation(fig, draw, frames=len(idx), interval=interval, blit=False)


def figure_format(path: str | Path) -> str:
    """The image format a path's suffix names (no suffix: png), or an :class:`InputError`
    naming the supported ones (checked before a run, so that a typo loses no work)."""
    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    supported = FigureCanvasBase.get_supported_filetypes()
    if fmt not in supported:
        raise InputError(f"plot: unsupported image format {fmt!r} in {str(path)!r}; use one of "
                         f"{', '.join(sorted(supported))}")
    return fmt


def save_figure(fig: Figure, path: str | Path, **kwargs) -> Path:
    """Save atomically: a temporary file in the same folder, then moved into place."""
    dpi = kwargs.pop("dpi", 110)
    try:
        fmt = figure_format(path)
        return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format=fmt, **kwargs),
                            "plot")
    finally:
        plt.close(fig)
