"""Figures of a spatial arm's run: the arm in 3D over its obstacles, and the time series.

The arm is drawn as the polyline through its joint origins and end effector (from the
recorded q, by the arm's kinematics) at regular instants, coloured by time; its convex
collision sets (the controller's) optionally at the first contact or the last instant; the
obstacles as their convex polyhedra. The time series add what a spatial arm has: the
clearance between its own bodies, the margin to the joint limits, and the torques as
fractions of the URDF's effort limits (+-1: saturated). Lengths in the problem's unit.
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from planner.geometry import convex_hull
from planner.plotting.common import (
    _has_label,
    _length_label,
    log_scale,
    scene_title,
    snapshot_colorbar,
    time_series_column,
)
from planner.problem import build_arm
from planner.rollout import Trajectory

__all__ = ["animate", "plot_run", "plot_scene", "plot_timeseries"]


def _faces(vertices: np.ndarray) -> list[np.ndarray]:
    """The boundary triangles of a convex vertex set (3D), for Poly3DCollection."""
    hull = convex_hull(np.asarray(vertices, dtype=float))
    if hull.dim < 3:
        return [hull.vertices]
    return [hull.vertices[t] for t in hull.triangles]


def _obstacle_collection(obs, t: float, alpha: float) -> Poly3DCollection:
    return Poly3DCollection(_faces(obs.vertices_at(t)), facecolor="tab:red", edgecolor="darkred",
                            linewidths=0.3, alpha=alpha)


def _bodies_collection(arm, q: np.ndarray, scale: float, colour, alpha: float
                       ) -> Poly3DCollection:
    faces = [f for body in arm.link_vertices(q) for f in _faces(body / scale)]
    return Poly3DCollection(faces, facecolor=colour, edgecolor="none", alpha=alpha)


def _equal_box(ax, points: np.ndarray) -> None:
    """Equal scales on the three axes around ``points`` (mplot3d has no equal aspect)."""
    low, high = points.min(axis=0), points.max(axis=0)
    centre, half = (low + high) / 2, max(float(np.max(high - low)) / 2, 1e-9) * 1.05
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(max(centre[2] - half, min(0.0, float(low[2]))), centre[2] + half)
    ax.set_box_aspect((1, 1, 1))


def plot_scene(traj: Trajectory, ax: Axes | None = None, *, frames: int = 10,
               title: str | None = None, colorbar: bool = True, hulls: bool = True) -> Axes:
    """The arm at ``frames`` regular instants in 3D over the obstacles, the end-effector path
    against the desired line; ``hulls`` draws the bodies' convex sets at the first contact
    (red) or, without one, at the last instant (grey)."""
    if ax is None:
        ax = plt.figure(figsize=(6.5, 6), layout="constrained").add_subplot(projection="3d")
    problem = traj.problem
    unit, scale = problem.length_unit, problem.scale
    arm = build_arm(problem)
    idx = np.linspace(0, len(traj.t) - 1, min(frames, len(traj.t))).round().astype(int)
    cmap = plt.get_cmap("viridis")
    t0, t1 = (float(traj.t[0]), float(traj.t[-1])) if traj.t.size else (0.0, 0.0)
    norm = Normalize(t0, t1 if t1 > t0 else t0 + 1.0)
    points = [traj.x, traj.x_d]
    for obs in problem.obstacles:
        moving = any(v != 0.0 for v in obs.velocity)
        for m, k in enumerate(idx if moving else idx[:1]):
            ax.add_collection3d(_obstacle_collection(
                obs, float(traj.t[k]), 0.25 if not moving else 0.08 + 0.3 * m / len(idx)))
        top = obs.vertices_at(t0)
        points += [top, obs.vertices_at(t1)]
        ax.text(*top.mean(axis=0) + [0, 0, np.ptp(top[:, 2]) / 2], obs.name, fontsize=7,
                color="darkred")
    for k in idx:
        joints = arm.joint_positions(traj.q[k]) / scale
        points.append(joints)
        ax.plot(*joints.T, "-o", color=cmap(norm(float(traj.t[k]))), lw=1.6, ms=2.5,
                alpha=0.85)
    contacts = traj.contacts()
    if hulls and traj.t.size:
        k = int(np.searchsorted(traj.t, contacts[0].first)) if contacts else len(traj.t) - 1
        colour = "red" if contacts else "0.5"
        ax.add_collection3d(_bodies_collection(arm, traj.q[k], scale, colour, 0.12))
    if contacts:
        c = contacts[0]
        k = int(np.searchsorted(traj.t, c.first))
        joints = arm.joint_positions(traj.q[k]) / scale
        ax.plot(*joints.T, "--", color="red", lw=2,
                label=f"first contact, t = {c.first:.2f} s:\n{arm.bodies[c.link - 1]} with "
                      f"{c.obstacle}")
    ax.plot(*traj.x_d.T, "k--", lw=1, label="desired $X_d$")
    ax.plot(*traj.x.T, color="tab:blue", lw=1.5, label="end effector $X$")
    base = arm.joint_positions(traj.q[0])[0] / scale if traj.t.size else np.zeros(3)
    ax.plot([0, base[0]], [0, base[1]], [0, base[2]], color="k", lw=3, label="base")
    points.append(np.zeros((1, 3)))
    _equal_box(ax, np.vstack(points))
    ax.set_xlabel(f"x [{unit}]")
    ax.set_ylabel(f"y [{unit}]")
    ax.set_zlabel(f"z [{unit}]")
    ax.set_title(title or scene_title(traj), fontsize=10)
    ax.legend(loc="upper left", fontsize=7, framealpha=0.8)
    if colorbar and traj.t.size:
        snapshot_colorbar(ax.figure, ax, norm)
    return ax


def plot_timeseries(traj: Trajectory, axes: Sequence[Axes] | None = None,
                    label: str | None = None, *, linestyle: str = "-") -> Sequence[Axes]:
    """J(t), the mesh clearances (to the obstacles, solid; between the arm's own bodies,
    dotted), the joint-limit margin, the tracking error and torque / effort limit, on five
    axes; call it once per run on the same axes to compare runs."""
    if axes is None:
        axes = plt.figure(figsize=(8, 10), layout="constrained").subplots(5, 1, sharex=True)
    problem = traj.problem
    unit, av = problem.length_unit, problem.avoidance
    name, of = _length_label(traj)
    label = label or ("avoidance on" if av.enabled else "avoidance off")
    finite = np.isfinite(traj.J)
    (line,) = axes[0].plot(traj.t[finite], traj.J[finite], ls=linestyle, label=label)
    colour = line.get_color()
    if av.enabled and not _has_label(axes[0], f"{name}_min"):
        axes[0].axhline(av.j_min, color="grey", ls=":", lw=1,
                        label=f"{name}_min = {av.j_min:g}{of} (avoidance threshold)")
    axes[0].set_ylabel(f"{name} [{unit}]" if of else name)
    # The measured samples only (between them the record holds certified lower bounds).
    seen = traj.measured if traj.measured.size else np.ones(traj.t.shape, dtype=bool)
    if problem.obstacles:
        axes[1].plot(traj.t[seen], traj.clearance[seen], color=colour, ls=linestyle,
                     label=None if _has_label(axes[1], "to obstacles") else "to obstacles")
    if traj.self_clearance.size:
        axes[1].plot(traj.t[seen], traj.self_clearance[seen], color=colour, ls=":",
                     label=None if _has_label(axes[1], "own bodies") else "own bodies")
    if not _has_label(axes[1], "contact"):
        axes[1].axhline(0.0, color="darkred", lw=1, label="contact")
    axes[1].set_ylabel(f"mesh clearance [{unit}]")
    axes[2].plot(traj.t, traj.joint_margin, color=colour, ls=linestyle)
    limits = problem.joint_limits
    if limits.enabled and not _has_label(axes[2], "channel"):
        axes[2].axhline(limits.threshold, color="grey", ls=":", lw=1,
                        label=f"channel threshold {limits.threshold:g} rad")
    if not _has_label(axes[2], "limit"):
        axes[2].axhline(0.0, color="darkred", lw=1, label="limit")
    axes[2].set_ylabel("joint-limit margin [rad]")
    err = traj.error.copy()
    err[err < 1e-5 * (err.max() if err.size else 0.0)] = np.nan
    axes[3].plot(traj.t, err, color=colour, ls=linestyle)
    axes[3].set_ylabel(f"|X_d - X| [{unit}]")
    log_scale(axes[3], err)
    effort = build_arm(problem).limits.effort
    joints = plt.get_cmap("tab10")
    for i in range(traj.n):
        tau_label = f"tau{i + 1}" if not _has_label(axes[4], f"tau{i + 1}") else None
        axes[4].plot(traj.t, traj.tau[:, i] / effort[i], lw=1, ls=linestyle,
                     color=joints(i % 10), label=tau_label)
    axes[4].axhline(1.0, color="darkred", lw=0.8)
    axes[4].axhline(-1.0, color="darkred", lw=0.8)
    axes[4].set_ylabel("torque / effort limit")
    axes[4].set_xlabel("t [s]")
    for ax in axes[:3]:
        ax.legend(fontsize=7, loc="best")
    axes[4].legend(fontsize=6, ncol=4, loc="best")
    return axes


def plot_run(traj: Trajectory, baseline: Trajectory | None = None) -> Figure:
    """One figure: the 3D scene (and the run without avoidance beside it) and the time
    series."""
    scenes = 1 if baseline is None else 2
    fig = plt.figure(figsize=(6.5 * scenes + 6, 9), layout="constrained")
    grid = fig.add_gridspec(5, scenes + 1, width_ratios=[1.3] * scenes + [1.0])
    plot_scene(traj, fig.add_subplot(grid[:, 0], projection="3d"), colorbar=baseline is None)
    if baseline is not None:
        plot_scene(baseline, fig.add_subplot(grid[:, 1], projection="3d"), colorbar=False)
    time_series_column(fig, grid, scenes, 5, traj, baseline, plot_timeseries)
    return fig


def animate(traj: Trajectory, *, frames: int = 60, interval: int = 50):
    """A matplotlib animation of the run in 3D (the arm, the obstacles, the path so far);
    ``.save("run.gif", writer="pillow")`` writes a GIF."""
    from matplotlib.animation import FuncAnimation

    problem = traj.problem
    arm, scale = build_arm(problem), problem.scale
    fig = plt.figure(figsize=(5.5, 5))
    ax = fig.add_subplot(projection="3d")
    plot_scene(traj, ax, frames=1, colorbar=False, hulls=False)  # frame, labels, limits
    for artist in list(ax.lines) + list(ax.collections):
        artist.remove()
    if ax.get_legend() is not None:
        ax.get_legend().remove()
    (arm_line,) = ax.plot([], [], [], "-o", color="tab:blue", lw=2, ms=3)
    (path_line,) = ax.plot([], [], [], color="tab:blue", lw=1)
    ax.plot(*traj.x_d.T, "k--", lw=1)
    idx = np.linspace(0, len(traj.t) - 1, frames).round().astype(int)
    shapes: list = []

    def draw(m: int):
        k = idx[m]
        for s in shapes:
            s.remove()
        shapes.clear()
        t = float(traj.t[k])
        for obs in problem.obstacles:
            shapes.append(ax.add_collection3d(_obstacle_collection(obs, t, 0.35)))
        shapes.append(ax.add_collection3d(_bodies_collection(arm, traj.q[k], scale, "tab:blue",
                                                             0.1)))
        joints = arm.joint_positions(traj.q[k]) / scale
        arm_line.set_data_3d(*joints.T)
        path_line.set_data_3d(*traj.x[: k + 1].T)
        ax.set_title(f"{problem.name}  t = {t:.2f} s", fontsize=10)
        return [arm_line, path_line, *shapes]

    return FuncAnimation(fig, draw, frames=len(idx), interval=interval, blit=False)
