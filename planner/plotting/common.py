"""What the planar and the spatial figures share: saving, the colour scale of snapshots,
the name of the clearance measure."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))  # no display on CI or servers

import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from matplotlib.backend_bases import FigureCanvasBase
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from planner._io import atomic_write
from planner.errors import InputError
from planner.rollout import Trajectory

__all__ = ["figure_format", "save_figure", "snapshot_colorbar"]


def _length_label(traj: Trajectory) -> tuple[str, str]:
    """(name, unit suffix) of the controller's clearance measure: J is dimensionless."""
    av, unit = traj.problem.avoidance, traj.problem.length_unit
    return {"describing": ("J", ""), "l1": ("J_l1", f" {unit}"),
            "distance": ("D", f" {unit}")}[av.metric]


def _has_label(ax: Axes, prefix: str) -> bool:
    return any(str(a.get_label()).startswith(prefix) for a in ax.get_lines())


def snapshot_colorbar(fig: Figure, axes, norm: Normalize | Trajectory):
    """The colour scale of the arm snapshots (time, s) beside ``axes``."""
    if isinstance(norm, Trajectory):
        norm = Normalize(float(norm.t[0]), float(norm.t[-1]))
    mappable = ScalarMappable(norm=norm, cmap="viridis")
    return fig.colorbar(mappable, ax=axes, label="time of the arm snapshot [s]", shrink=0.85,
                        pad=0.02)


def figure_format(path: str | Path, where: str = "plot") -> str:
    """The image format a path's suffix names (no suffix: png), or an :class:`InputError`
    naming the supported ones and ``where`` the path came from (checked before a run, so
    that a typo loses no work)."""
    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    supported = FigureCanvasBase.get_supported_filetypes()
    if fmt not in supported:
        raise InputError(f"{where}: unsupported image format {fmt!r} in {str(path)!r}; use "
                         f"one of {', '.join(sorted(supported))}")
    return fmt


def log_scale(ax, values) -> None:
    """A log y axis where ``values`` give it something to show (two or more positive finite
    values): a run stopped after a sample or two is drawn on a linear one, without
    matplotlib's warning."""
    v = np.asarray(values, dtype=float)
    if np.count_nonzero(np.isfinite(v) & (v > 0)) >= 2:
        ax.set_yscale("log")


def save_figure(fig: Figure, path: str | Path, **kwargs) -> Path:
    """Save atomically: a temporary file in the same folder, then moved into place."""
    dpi = kwargs.pop("dpi", 110)
    try:
        fmt = figure_format(path)
        return atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format=fmt, **kwargs),
                            "plot")
    finally:
        plt.close(fig)


def time_series_column(fig: Figure, grid, column: int, rows: int, traj: Trajectory,
                       baseline: Trajectory | None, plot_timeseries) -> list[Axes]:
    """The ``rows`` time-series panels in ``column`` of ``grid``, one time axis shared:
    ``traj`` solid, ``baseline`` (the run without avoidance) dashed, drawn by the arm kind's
    ``plot_timeseries``."""
    axes = [fig.add_subplot(grid[i, column]) for i in range(rows)]
    for ax in axes[1:]:
        ax.sharex(axes[0])
    plot_timeseries(traj, axes)
    if baseline is not None:
        plot_timeseries(baseline, axes, linestyle="--")
    return axes


def scene_title(traj: Trajectory) -> str:
    """A scene panel's title: the problem, its avoidance setting and threshold (in the
    measure's unit), and whether the run collided (by the rollout's independent check)."""
    problem, av = traj.problem, traj.problem.avoidance
    name, of = _length_label(traj)
    state = f"avoidance on, {name}_min = {av.j_min:g}{of}" if av.enabled else "avoidance off"
    hit = "COLLISION" if traj.collided else "collision-free"
    return f"{problem.name} ({state}): {hit}"
