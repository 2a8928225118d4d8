"""Sweeps: thousands of scene-runs on Dask, results in Parquet, statistics and figures.

* :mod:`planner.sweep.spec`: the sweep file (TOML), validated;
* :mod:`planner.sweep.scenes`: the seeded random scenes and their stable hashes;
* :mod:`planner.sweep.runs`: one scene-run as one row;
* :mod:`planner.sweep.store`: the results folder, one atomic Parquet file per finished chunk;
* :mod:`planner.sweep.runner`: the Dask runner (an embedded ``LocalCluster`` or a scheduler);
* :mod:`planner.sweep.stats`: Wilson intervals, quantiles, per-level tables;
* :mod:`planner.sweep.report`: the text report and the figures.

The runner needs ``dask[distributed]`` and the store ``pyarrow`` (``pip install
"planner[sweep]"``); both are imported only when used, so the rest imports without them.
"""

from planner.sweep.runs import columns, run_chunk, run_one
from planner.sweep.scenes import Scene, draw_scene, run_problem
from planner.sweep.spec import SweepSpec, bundled_sweeps, load_sweep, sweep_from_dict
from planner.sweep.stats import LevelStats, level_table, wilson_interval

__all__ = [
    "LevelStats",
    "Scene",
    "SweepSpec",
    "bundled_sweeps",
    "columns",
    "draw_scene",
    "level_table",
    "load_sweep",
    "run_chunk",
    "run_one",
    "run_problem",
    "sweep_from_dict",
    "wilson_interval",
]
