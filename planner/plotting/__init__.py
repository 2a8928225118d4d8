"""Figures of a run: the arm over its obstacles and the time series.

One interface for both kinds of arm; each function dispatches on the run:

* :mod:`planner.plotting.planar`: the planar arm over its polygons (paper Fig. 3 and 4);
* :mod:`planner.plotting.spatial`: a spatial arm in 3D (matplotlib's mplot3d), with its
  self-clearance, joint-limit margins and torques against the effort limits;
* :mod:`planner.plotting.common`: saving (atomic) and what both share.

Functions draw on matplotlib Axes and return them; :func:`save_figure` writes a figure
atomically. Nothing here runs a simulation.
"""

from __future__ import annotations

from planner.plotting import planar, spatial
from planner.plotting.common import figure_format, save_figure, snapshot_colorbar
from planner.plotting.planar import scene_aspect
from planner.rollout import Trajectory

__all__ = ["animate", "figure_format", "plot_run", "plot_scene", "plot_timeseries",
           "save_figure", "scene_aspect", "snapshot_colorbar"]


def _kind(traj: Trajectory):
    return spatial if traj.problem.spatial else planar


def plot_scene(traj: Trajectory, ax=None, **kwargs):
    """The arm at regular instants over the obstacles, the end-effector path against the
    desired line (:func:`planner.plotting.planar.plot_scene` or the 3D
    :func:`planner.plotting.spatial.plot_scene`)."""
    return _kind(traj).plot_scene(traj, ax, **kwargs)


def plot_timeseries(traj: Trajectory, axes=None, label: str | None = None, **kwargs):
    """The run's time series: J, clearance, tracking error, torques (spatial: also the
    self-clearance and the joint-limit margin)."""
    return _kind(traj).plot_timeseries(traj, axes, label, **kwargs)


def plot_run(traj: Trajectory, baseline: Trajectory | None = None):
    """One figure: the scene (and ``baseline``'s beside it) and the time series."""
    return _kind(traj).plot_run(traj, baseline)


def animate(traj: Trajectory, **kwargs):
    """A matplotlib animation of the run (save it as a GIF with ``writer="pillow"``)."""
    return _kind(traj).animate(traj, **kwargs)
