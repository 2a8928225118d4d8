"""Figures of a planar arm's run: the arm over its obstacles (paper Fig. 3 and 4) and the time
series.

Functions here draw on matplotlib Axes and return them; nothing here runs a simulation.
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from planner.plotting.common import (
    _has_label,
    _length_label,
    log_scale,
    scene_title,
    snapshot_colorbar,
    time_series_column,
)
from planner.rollout import Trajectory

__all__ = ["animate", "plot_run", "plot_scene", "plot_timeseries", "scene_aspect"]


def _joints(verts: np.ndarray) -> np.ndarray:
    """Joint positions (n+1, 2) from one sample's link vertices (n, v, 2), segments or boxes."""
    if verts.shape[1] == 2:
        return np.vstack([verts[:, 0], verts[-1, 1]])
    return np.vstack([(verts[:, 0] + verts[:, 3]) / 2, (verts[-1, 1] + verts[-1, 2]) / 2])


def plot_scene(traj: Trajectory, ax: Axes | None = None, *, frames: int = 12,
               title: str | None = None, colorbar: bool = True) -> Axes:
    """The arm drawn at ``frames`` regular instants over the obstacles (paper Fig. 3/4 style),
    with the end-effector path against the desired line. Lengths in the problem's unit.

    The snapshots are coloured by time (viridis, dark = early; ``colorbar`` adds the scale);
    a run that collides also shows the arm at its first contact, dashed red, with the link
    (numbered from 1 at the base) and the obstacle named. Obstacle names sit above their
    obstacle, so that they never overflow a small one; a moving obstacle is drawn at every
    snapshot (fading in) with an arrow along its motion.
    """
    ax = ax or plt.figure(figsize=(6, 5), layout="constrained").add_subplot()
    problem = traj.problem
    unit = problem.length_unit
    idx = np.linspace(0, len(traj.t) - 1, min(frames, len(traj.t))).round().astype(int)
    cmap = plt.get_cmap("viridis")
    t0, t1 = float(traj.t[0]), float(traj.t[-1]) if traj.t.size else 0.0
    norm = Normalize(t0, t1 if t1 > t0 else t0 + 1.0)
    for obs in problem.obstacles:
        moving = any(v != 0.0 for v in obs.velocity)
        for m, k in enumerate(idx if moving else idx[:1]):
            ax.add_patch(Polygon(obs.vertices_at(float(traj.t[k])), closed=True,
                                 facecolor="tab:red", edgecolor="darkred",
                                 alpha=0.12 + (0.5 if not moving else 0.4 * m / len(idx))))
        verts = obs.vertices_at(t0)
        if moving:
            a, b = np.mean(verts, axis=0), np.mean(obs.vertices_at(t1), axis=0)
            ax.annotate("", b, a, arrowprops={"arrowstyle": "->", "color": "darkred"})
            verts = np.vstack([verts, obs.vertices_at(t1)])  # the name above its whole sweep
        ax.annotate(obs.name, (float(np.mean(verts[:, 0])), float(verts[:, 1].max())),
                    xytext=(0, 3), textcoords="offset points", ha="center", va="bottom",
                    fontsize=8, color="darkred",
                    bbox={"fc": "white", "ec": "none", "alpha": 0.7, "pad": 0.5})
    for k in idx:
        verts = traj.link_vertices[k]
        colour = cmap(norm(float(traj.t[k])))
        joints = _joints(verts)
        ax.plot(joints[:, 0], joints[:, 1], "-o", color=colour, lw=1.5, ms=3, alpha=0.85)
        if verts.shape[1] > 2:
            for link in verts:
                ax.add_patch(Polygon(link, closed=True, fill=False, edgecolor=colour, lw=1))
    contacts = traj.contacts()
    if contacts:
        first = contacts[0]
        k = int(np.searchsorted(traj.t, first.first))
        joints = _joints(traj.link_vertices[k])
        ax.plot(joints[:, 0], joints[:, 1], "--", color="red", lw=2,
                label=f"first contact, t = {first.first:.2f} s:\nlink {first.link} with "
                      f"{first.obstacle}")
    ax.plot(traj.x_d[:, 0], traj.x_d[:, 1], "k--", lw=1, label="desired $X_d$")
    ax.plot(traj.x[:, 0], traj.x[:, 1], color="tab:blue", lw=1.5, label="end effector $X$")
    ax.plot([0], [0], "ks", ms=6, label="base (origin)")
    ax.set_aspect("equal")
    ax.set_xlabel(f"x [{unit}]")
    ax.set_ylabel(f"y [{unit}]")
    ax.set_title(title or scene_title(traj), fontsize=10)
    ax.legend(loc="best", fontsize=7, framealpha=0.8)
    ax.margins(0.04)
    ax.autoscale_view()
    if problem.obstacles:  # headroom for the names above the obstacles
        low, high = ax.get_ylim()
        top = max(float(o.vertices_at(t).max(axis=0)[1]) for o in problem.obstacles
                  for t in (t0, t1))
        ax.set_ylim(low, max(high, top + 0.08 * (high - low)))
    if colorbar and traj.t.size:
        snapshot_colorbar(ax.figure, ax, norm)
    return ax


def scene_aspect(traj: Trajectory) -> float:
    """Height / width of the scene :func:`plot_scene` draws (arm, obstacles, paths), so that a
    figure can be sized to it instead of leaving empty bands around an equal-aspect plot."""
    pts = [traj.link_vertices.reshape(-1, 2), traj.x, traj.x_d, np.zeros((1, 2))]
    pts += [o.vertices_at(float(t)) for o in traj.problem.obstacles
            for t in (traj.t[0], traj.t[-1])]
    allp = np.vstack(pts)
    span = np.ptp(allp, axis=0) * 1.08 + 1e-12
    return float(span[1] / span[0])


def plot_timeseries(traj: Trajectory, axes: Sequence[Axes] | None = None,
                    label: str | None = None, *, linestyle: str = "-") -> Sequence[Axes]:
    """J(t), clearance(t), tracking error(t) and the torques(t) on four axes.

    Call it once per run on the same axes to compare runs: each run gets one colour in the
    first three panels and ``linestyle`` for its torques (whose colours are the joints').
    The legend of the top panel names the runs and the J_min line; the clearance panel
    marks contact (clearance 0); the torque panel names the joints and the runs' line styles.
    """
    if axes is None:
        axes = plt.figure(figsize=(8, 8), layout="constrained").subplots(4, 1, sharex=True)
    unit = traj.problem.length_unit
    av = traj.problem.avoidance
    name, of = _length_label(traj)
    label = label or ("avoidance on" if av.enabled else "avoidance off")
    finite = np.isfinite(traj.J)
    (line,) = axes[0].plot(traj.t[finite], traj.J[finite], ls=linestyle, label=label)
    colour = line.get_color()
    if av.enabled and not _has_label(axes[0], "J_min"):
        axes[0].axhline(av.j_min, color="grey", ls=":", lw=1,
                        label=f"{name}_min = {av.j_min:g}{of} (avoidance threshold)")
    axes[0].set_ylabel(f"{name} (paper, dimensionless)" if name == "J" else f"{name} [{unit}]")
    axes[1].plot(traj.t, traj.clearance, color=colour, ls=linestyle)
    if not _has_label(axes[1], "contact"):
        axes[1].axhline(0.0, color="darkred", lw=1, label="contact (clearance 0)")
    axes[1].set_ylabel(f"clearance [{unit}]")
    err = traj.error.copy()  # on a log scale: the cusps at exact zeros (t = 0) left out
    err[err < 1e-5 * (err.max() if err.size else 0.0)] = np.nan
    axes[2].plot(traj.t, err, color=colour, ls=linestyle)
    axes[2].set_ylabel(f"|X_d - X| [{unit}]")
    log_scale(axes[2], err)
    joints = plt.get_cmap("tab10")
    for i in range(traj.n):
        tau_label = f"tau{i + 1}" if not _has_label(axes[3], f"tau{i + 1}") else None
        axes[3].plot(traj.t, traj.tau[:, i], lw=1, ls=linestyle,
                     color=joints((i + 2) % 10), label=tau_label)
    axes[3].plot([], [], color="grey", ls=linestyle, lw=1, label=label)
    axes[3].set_ylabel("torque [N m]")
    axes[3].set_xlabel("t [s]")
    axes[0].legend(fontsize=8, loc="best")
    axes[1].legend(fontsize=8, loc="best")
    axes[3].legend(fontsize=7, ncol=min(traj.n + 2, 4), loc="best")
    return axes


def plot_run(traj: Trajectory, baseline: Trajectory | None = None) -> Figure:
    """One figure: the scene (and the run without avoidance beside it) over the time series."""
    scenes = 1 if baseline is None else 2
    aspect = max(scene_aspect(traj), 0.45)
    fig = plt.figure(figsize=(5.5 * scenes + 6, max(7.5, 5.5 * aspect + 2)),
                     layout="constrained")
    grid = fig.add_gridspec(4, scenes + 1, width_ratios=[1.0] * scenes + [1.1])
    plot_scene(traj, fig.add_subplot(grid[:, 0]), colorbar=baseline is None)
    if baseline is not None:
        ax = fig.add_subplot(grid[:, 1])
        plot_scene(baseline, ax, colorbar=False)
        snapshot_colorbar(fig, ax, traj)
    time_series_column(fig, grid, scenes, 4, traj, baseline, plot_timeseries)
    return fig


def animate(traj: Trajectory, *, frames: int = 60, interval: int = 50):
    """A matplotlib animation of the run (the arm, the obstacles, the path so far)."""
    from matplotlib.animation import FuncAnimation

    fig, ax = plt.subplots(figsize=(5, 4.5))
    plot_scene(traj, ax, frames=1, colorbar=False)  # the frame, labels and limits
    for artist in list(ax.lines) + list(ax.patches):
        artist.remove()
    if ax.get_legend() is not None:
        ax.get_legend().remove()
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
