"""Regenerate every figure in ``figures/`` (``planner figures``): the paper's Fig. 1, 3 and 4
style plots with and without avoidance, their time series, and where J stops being a distance.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import LogNorm

from planner.describing import describing_function
from planner.errors import InputError
from planner.geometry import polygon_distance
from planner.plotting import plot_scene, plot_timeseries, save_figure
from planner.problem import bundled_problems, load
from planner.rollout import rollout

__all__ = ["fig1_describing_function", "j_versus_distance", "law_comparison", "make_figures",
           "scenario_figures"]

RECTANGLE = np.array([(30, 20), (30, 50), (60, 50), (60, 20)], dtype=float)
TRIANGLE = np.array([(10, 30), (20, 70), (30, 40)], dtype=float)


def fig1_describing_function():
    """The paper's Fig. 1 pair: J and D as the triangle moves away along -X (mm)."""
    d = np.linspace(-5, 12, 171)
    j = [describing_function(RECTANGLE, TRIANGLE - [x, 0]).value for x in d]
    jl1 = [describing_function(RECTANGLE, TRIANGLE - [x, 0], form="l1").value for x in d]
    dist = [polygon_distance(RECTANGLE, TRIANGLE - [x, 0]) for x in d]
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
    for x, c in ((0, "tab:red"), (2.5, "tab:orange"), (5, "tab:green"), (8, "tab:blue")):
        tri = TRIANGLE - [x, 0]
        a.fill(*np.vstack([tri, tri[:1]]).T, alpha=0.25, color=c,
               label=f"d = {x}: J = {describing_function(RECTANGLE, tri).value:.4g}")
    a.fill(*np.vstack([RECTANGLE, RECTANGLE[:1]]).T, color="grey", alpha=0.5)
    a.set_aspect("equal")
    a.legend(fontsize=8)
    a.set_title("Fig. 1: rectangle and triangle moved by -d along X (mm)", fontsize=10)
    b.plot(d, j, label="paper J (eq. 16-18)")
    b.plot(d, np.array(jl1) / 10, label="l1 form / 10 (mm / 10)")
    b.plot(d, np.array(dist) / 10, "--", label="Euclidean D / 10 (mm / 10)")
    b.plot([0, 2.5, 5, 8], [0, 1 / 12, 1 / 6, 2], "ko", label="paper's values")
    b.set_xlabel("d [mm]")
    b.legend(fontsize=8)
    b.set_title("J saturates at 2 with a steep ramp; D and the l1 form grow linearly",
                fontsize=10)
    return fig


def j_versus_distance():
    """Where J works: the same 5 mm gap everywhere in the workspace gives very different J."""
    xs = np.linspace(-300, 300, 61)
    ys = np.linspace(-300, 300, 61)
    seg = np.array([[-40.0, 0.0], [40.0, 0.0]])
    box = np.array([[-10.0, 5.0], [10.0, 5.0], [10.0, 25.0], [-10.0, 25.0]])
    grid = np.empty((ys.size, xs.size))
    for r, y in enumerate(ys):
        grid[r] = [describing_function(seg + [x, y], box + [x, y]).value for x in xs]
    rng = np.random.default_rng(0)
    pairs_d, pairs_j, pairs_l1 = [], [], []
    for _ in range(400):
        c = rng.uniform(-300, 300, 2)
        gap = rng.uniform(0.0, 30.0)
        ang = rng.uniform(0, 2 * np.pi)
        rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
        h = (seg @ rot.T) + c
        f = ((box - [0, 5.0] + [0, gap]) @ rot.T) + c
        pairs_d.append(polygon_distance(h, f))
        pairs_j.append(describing_function(h, f).value)
        pairs_l1.append(describing_function(h, f, form="l1").value)
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 5), layout="constrained")
    im = a.imshow(np.maximum(grid, 1e-3), origin="lower", extent=(xs[0], xs[-1], ys[0], ys[-1]),
                  cmap="magma", norm=LogNorm(1e-3, 2.0))
    fig.colorbar(im, ax=a, label="J")
    a.set_title("paper J of an 80 mm link 5 mm below a 20 mm box,\n"
                "the pair placed anywhere (D = 5 mm everywhere)", fontsize=10)
    a.set_xlabel("x [mm]")
    a.set_ylabel("y [mm]")
    b.scatter(pairs_d, pairs_j, s=8, label="paper J")
    b.scatter(pairs_d, np.array(pairs_l1) / 30, s=8, label="l1 form / 30 mm")
    b.plot([0, 30], [0, 1], "k:", lw=1, label="D / 30 mm")
    b.set_xlabel("Euclidean distance D [mm]")
    b.set_ylabel("clearance measure")
    b.set_title("random rotations and positions: J is not a function of D;\n"
                "the l1 form lies between D and sqrt(2) D", fontsize=10)
    b.legend(fontsize=8)
    return fig


def scenario_figures(name: str, out: Path) -> list[Path]:
    """Scene (with and without avoidance) and time series of one bundled problem."""
    problem = load(name)
    on = rollout(problem)
    off = rollout(problem, avoidance=False)
    stem = name.replace("-", "_")
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 5.5), layout="constrained")
    plot_scene(on, a)
    plot_scene(off, b)
    paths = [save_figure(fig, out / f"{stem}.png")]
    fig = plt.figure(figsize=(9, 9), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    plot_timeseries(on, axes)
    plot_timeseries(off, axes)
    fig.suptitle(f"{problem.name}: with and without avoidance", fontsize=11)
    paths.append(save_figure(fig, out / f"{stem}_timeseries.png"))
    return paths


LAW_SCENES = ("five-link-two-obstacles", "seven-link-falling-block", "paper-fig3")


def law_comparison(names=LAW_SCENES):
    """Eq. 12 as printed against the default law on the same problems: the arm over its
    obstacles with each law, the end-effector error and the measure against its threshold."""
    from dataclasses import replace

    fig = plt.figure(figsize=(15, 4.2 * len(names)), layout="constrained")
    grid = fig.add_gridspec(len(names), 4)
    for row, name in enumerate(names):
        problem = load(name)
        runs = {law: rollout(problem.replace(avoidance=replace(problem.avoidance, law=law)))
                for law in ("paper", "nullspace")}
        av, unit = problem.avoidance, problem.length_unit
        for col, (law, traj) in enumerate(runs.items()):
            s = traj.summary()
            plot_scene(traj, fig.add_subplot(grid[row, col]), frames=8,
                       title=f"{name}: law = {law!r}\nerror RMS {s.rms_error:.2g} / max "
                             f"{s.max_error:.2g} {unit}")
        err, meas = fig.add_subplot(grid[row, 2]), fig.add_subplot(grid[row, 3])
        for (law, traj), colour in zip(runs.items(), ("tab:red", "tab:blue"), strict=True):
            label = "paper (eq. 12)" if law == "paper" else "nullspace (default)"
            err.semilogy(traj.t, np.maximum(traj.error, 1e-9), color=colour, lw=1, label=label)
            meas.plot(traj.t, traj.J / av.j_min, color=colour, lw=1, label=label)
            gave = traj.yielding > 0
            if law == "nullspace" and gave.any():
                meas.fill_between(traj.t, 0, 2, where=gave, color=colour, alpha=0.12,
                                  label="nullspace: end effector gives way")
        err.set_ylabel(f"|X_d - X| [{unit}]")
        err.set_xlabel("t [s]")
        err.legend(fontsize=8)
        meas.axhline(1.0, color="grey", ls=":", lw=1, label="J_min")
        meas.axhline(1.0 - av.margin, color="k", ls="--", lw=1,
                     label=f"stated floor (margin {av.margin:g})")
        meas.set_ylim(0.0, 2.0)
        meas.set_ylabel(f"min measure / J_min ({av.metric})")
        meas.set_xlabel("t [s]")
        meas.legend(fontsize=7, loc="upper right")
    return fig


def make_figures(out: Path = Path("figures")) -> list[Path]:
    """Write every figure into ``out``; returns the paths written."""
    if not out.is_dir():
        raise InputError(f"--out: folder {str(out)!r} does not exist")
    paths = [save_figure(fig1_describing_function(), out / "fig1_describing_function.png"),
             save_figure(j_versus_distance(), out / "j_versus_distance.png")]
    for name in bundled_problems():
        paths += scenario_figures(name, out)
    paths.append(save_figure(law_comparison(), out / "laws_compared.png"))
    return paths
