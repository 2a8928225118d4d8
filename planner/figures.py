"""Regenerate every figure in ``figures/`` (``planner figures``): the paper's Fig. 1, 3 and 4
style plots with and without avoidance, their time series, and where J stops being a distance.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import LogNorm

from planner.describing import describing_function, describing_matrix
from planner.errors import InputError
from planner.geometry import polygon_distance
from planner.plotting import (
    plot_scene,
    plot_timeseries,
    save_figure,
    scene_aspect,
    snapshot_colorbar,
)
from planner.problem import bundled_problems, load
from planner.rollout import rollout

__all__ = ["clearance_map", "fig1_describing_function", "j_versus_distance", "law_comparison",
           "make_figures", "scenario_figures"]

RECTANGLE = np.array([(30, 20), (30, 50), (60, 50), (60, 20)], dtype=float)
TRIANGLE = np.array([(10, 30), (20, 70), (30, 40)], dtype=float)


def fig1_describing_function():
    """The paper's Fig. 1 pair: J and D as the triangle moves away along -X (mm)."""
    d = np.linspace(-5, 12, 171)
    j = [describing_function(RECTANGLE, TRIANGLE - [x, 0]).value for x in d]
    jl1 = [describing_function(RECTANGLE, TRIANGLE - [x, 0], form="l1").value for x in d]
    dist = [polygon_distance(RECTANGLE, TRIANGLE - [x, 0]) for x in d]
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained",
                               gridspec_kw={"width_ratios": [0.8, 1.2]})
    for x, c in ((0, "tab:red"), (2.5, "tab:orange"), (5, "tab:green"), (8, "tab:blue")):
        tri = TRIANGLE - [x, 0]
        a.fill(*np.vstack([tri, tri[:1]]).T, alpha=0.25, color=c,
               label=f"triangle at d = {x}: J = {describing_function(RECTANGLE, tri).value:.4g}")
    a.fill(*np.vstack([RECTANGLE, RECTANGLE[:1]]).T, color="grey", alpha=0.5,
           label="rectangle (the link)")
    a.set_aspect("equal")
    a.set_xlabel("x [mm]")
    a.set_ylabel("y [mm]")
    a.legend(fontsize=7, loc="upper right")
    a.set_title("Fig. 1: the triangle (obstacle) moved by d along -x", fontsize=10)
    b.plot(d, j, color="tab:blue", label="paper J (eq. 16-18), left axis")
    b.plot([0, 2.5, 5, 8], [0, 1 / 12, 1 / 6, 2], "ko", label="the paper's values")
    b.set_xlabel("displacement d of the triangle [mm]")
    b.set_ylabel("J (dimensionless)", color="tab:blue")
    right = b.twinx()
    right.plot(d, jl1, color="tab:orange", label="l1 form of the LP: L1 distance [mm]")
    right.plot(d, dist, "--", color="tab:green", label="Euclidean distance D [mm] (= L1 here)")
    right.set_ylabel("distance [mm]")
    right.set_ylim(-0.6, 12.6)
    b.set_ylim(-0.1, 2.1)
    lines = b.get_legend_handles_labels()
    more = right.get_legend_handles_labels()
    b.legend(lines[0] + more[0], lines[1] + more[1], fontsize=8, loc="center left")
    b.set_title("J ramps, then jumps to its ceiling 2 at d = 6-7 mm; the distances grow "
                "linearly", fontsize=10)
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


def clearance_map(steps: int = 100):
    """J and D of the Fig. 4 arm over its first two joint angles (q3, q4 as at its start),
    steps x steps configurations in one :func:`planner.clearance.clearance` call."""
    from planner.clearance import clearance

    problem = load("paper-fig4")
    q1 = np.linspace(-np.pi, np.pi, steps)
    q2 = np.linspace(-np.pi, np.pi, steps)
    g1, g2 = np.meshgrid(q1, q2)
    rest = np.broadcast_to(np.asarray(problem.robot.q0[2:]), (g1.size, 2))
    q = np.column_stack([g1.ravel(), g2.ravel(), rest])
    c = clearance(problem, q)
    j, d = c.value.reshape(g1.shape), c.min_distance.reshape(g1.shape)
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 5), layout="constrained")
    extent = (q1[0], q1[-1], q2[0], q2[-1])
    im = a.imshow(np.maximum(j, 1e-3), origin="lower", extent=extent, cmap="magma",
                  norm=LogNorm(1e-3, 2.0), aspect="auto")
    fig.colorbar(im, ax=a, label="min over links of the paper's J")
    im = b.imshow(d, origin="lower", extent=extent, cmap="viridis", aspect="auto")
    fig.colorbar(im, ax=b, label="min over links of D [mm]")
    for ax, what in ((a, "J (eq. 16-18, mm coordinates)"), (b, "Euclidean D (eq. 23)")):
        ax.contour(g1, g2, d, levels=[1e-9], colors="w", linewidths=1.0)
        ax.plot(problem.robot.q0[0], problem.robot.q0[1], "c*", ms=12, label="Fig. 4 start")
        ax.set_xlabel("q1 [rad]")
        ax.set_ylabel("q2 [rad]")
        ax.set_title(f"Fig. 4 arm vs its block: {what}\n(q3, q4 at the start pose; white: "
                     "contact)", fontsize=10)
    a.legend(fontsize=8, loc="lower left")
    return fig


def _j_jump_note(traj) -> tuple[float, float, str] | None:
    """Where the paper's J(t) falls fastest, if it falls by more than a third within 20 ms:
    (t, J, a sentence naming the links, from 1, whose J takes over and from where)."""
    if traj.problem.avoidance.metric != "describing" or traj.J.size < 40:
        return None
    dt = float(traj.t[1] - traj.t[0])
    w = max(1, round(0.02 / dt))
    drop = traj.J[:-w] - traj.J[w:]
    k = int(np.argmax(drop))
    if drop[k] < max(traj.J[k], 1e-9) / 3:
        return None
    obstacles = [o.vertices_at(float(traj.t[k])) for o in traj.problem.obstacles]
    before = describing_matrix(list(traj.link_vertices[k]), obstacles).values.min(axis=1)
    after = describing_matrix(list(traj.link_vertices[k + w]), obstacles).values.min(axis=1)
    new = int(np.argmin(after))
    old = int(np.argmin(before))
    ceiling = describing_matrix(list(traj.link_vertices[max(k - 10 * w, 0)]),
                                obstacles).values.min(axis=1)[new]
    came = "from its ceiling J = 2 (no interaction)" if ceiling > 1.9 else \
        f"from {ceiling:.2f}"
    text = (f"t = {traj.t[k]:.2f} s: J falls {traj.J[k]:.2f} -> {traj.J[k + w]:.2f} in "
            f"{w * dt * 1e3:.0f} ms while the clearance falls smoothly: link {new + 1}'s J "
            f"comes down {came} along the LP's steep ramp (Fig. 1 at d = 6-7 mm) and "
            f"undercuts link {old + 1}'s. J is not a distance (README).")
    if new == old:
        text = (f"t = {traj.t[k]:.2f} s: J falls {traj.J[k]:.2f} -> {traj.J[k + w]:.2f} in "
                f"{w * dt * 1e3:.0f} ms while the clearance falls smoothly: link {new + 1}'s J "
                "crosses the LP's steep ramp (Fig. 1 at d = 6-7 mm). J is not a distance "
                "(README).")
    return float(traj.t[k]), float(traj.J[k]), text


def scenario_figures(name: str, out: Path) -> list[Path]:
    """Scene (with and without avoidance) and time series of one bundled problem."""
    problem = load(name)
    if problem.spatial:
        return spatial_scenario_figures(name, out)
    on = rollout(problem)
    off = rollout(problem, avoidance=False)
    stem = name.replace("-", "_")
    aspect = scene_aspect(on)
    width = 13.0
    fig, (a, b) = plt.subplots(1, 2, figsize=(width, min(7.5, max(3.2, 5.6 * aspect + 1.3))),
                               layout="constrained")
    plot_scene(on, a, colorbar=False)
    plot_scene(off, b, colorbar=False)
    snapshot_colorbar(fig, [a, b], on)
    paths = [save_figure(fig, out / f"{stem}.png")]
    fig = plt.figure(figsize=(9, 9.5), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    plot_timeseries(on, axes)
    plot_timeseries(off, axes, linestyle="--")
    note = _j_jump_note(on)
    if note is not None:  # the jump, marked, and explained in the caption
        t, value, text = note
        axes[0].annotate("J jumps: see below", (t, value), xytext=(12, -4),
                         textcoords="offset points", va="top", fontsize=8,
                         arrowprops={"arrowstyle": "->", "lw": 0.8})
        fig.supxlabel(textwrap.fill(text, 125), fontsize=8, x=0.02, ha="left")
    fig.suptitle(f"{problem.name}: with avoidance (solid) and without (dashed); "
                 f"lengths in {problem.length_unit}", fontsize=11)
    paths.append(save_figure(fig, out / f"{stem}_timeseries.png"))
    return paths


def spatial_scenario_figures(name: str, out: Path) -> list[Path]:
    """A spatial problem's figure: the arm in 3D with avoidance and without, beside the time
    series of both runs (:func:`planner.plotting.plot_run`), and a GIF of the run with
    avoidance."""
    from planner.plotting import animate, plot_run

    problem = load(name)
    on, off = rollout(problem), rollout(problem, avoidance=False)
    stem = name.replace("-", "_")
    fig = plot_run(on, off)
    fig.suptitle(f"{problem.name}: with avoidance (left, solid) and without (middle, dashed); "
                 f"lengths in {problem.length_unit}", fontsize=11)
    paths = [save_figure(fig, out / f"{stem}.png", dpi=90)]
    gif = out / f"{stem}.gif"
    movie = animate(on, frames=40, interval=80)
    atomic = gif.with_name(f".{gif.stem}.tmp.gif")
    movie.save(atomic, writer="pillow", dpi=60)
    plt.close(movie._fig)
    atomic.replace(gif)
    return [*paths, gif]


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
    """Write every figure into ``out`` (created, with its parents); returns the paths."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"out: {str(out)!r} is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    paths = [save_figure(fig1_describing_function(), out / "fig1_describing_function.png"),
             save_figure(j_versus_distance(), out / "j_versus_distance.png"),
             save_figure(clearance_map(), out / "clearance_map.png")]
    for name in bundled_problems():
        paths += scenario_figures(name, out)
    paths.append(save_figure(law_comparison(), out / "laws_compared.png"))
    return paths
