"""Tiny sweeps for the tests: Fig. 4-like scenes simulated for a few samples."""

from __future__ import annotations

import math
from pathlib import Path

TINY = """
name = "tiny"
description = "tiny test sweep"
base = "paper-fig4"
seed = {seed}
scenes = {scenes}

[set]
"simulation.duration" = {duration}

[grid]
metric = ["describing", "l1"]

[grid.j_min]
describing = [0.05]
l1 = [5.0]

[random.obstacles]
count = [1, 1]
centre = [[140.0, 80.0], [250.0, 160.0]]
size = [[20.0, 10.0], [80.0, 50.0]]

[random.line]
start = [[270.0, -10.0], [290.0, 10.0]]
clearance = 2.0
"""


def write_tiny(folder: Path, *, seed: int = 3, scenes: int = 4, duration: float = 0.05,
               name: str = "tiny.toml") -> Path:
    path = folder / name
    path.write_text(TINY.format(seed=seed, scenes=scenes, duration=duration), encoding="utf-8")
    return path


# Columns that depend on the machine or the moment, not on the scene.
VOLATILE = {"wall", "setup", "worker", "functions"}  # functions: the process's history


def stable(row: dict) -> dict:
    """The row without its volatile columns, NaN spelt "nan" (so that NaN == NaN)."""
    return {k: "nan" if isinstance(v, float) and math.isnan(v) else v
            for k, v in row.items() if k not in VOLATILE}
