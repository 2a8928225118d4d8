"""Problem dicts shared by the tests: the Fig. 4 scene in the problem files' layout."""

from __future__ import annotations

import copy

FIG4 = {
    "name": "t",
    "length_unit": "mm",
    "robot": {"lengths": [100.0] * 4, "masses": [1.0] * 4,
              "q0": ["pi/4", "-pi/2", "pi/2", "-pi/2"]},
    "trajectory": {"start": [282.8, 0.0], "end": [282.8, 85.0], "duration": 1.7},
    "obstacles": [{"vertices": [[175.0, 105.0], [235.0, 105.0], [235.0, 135.0],
                                [175.0, 135.0]]}],
    "avoidance": {"j_min": 0.05},
}


def fig4(**changes) -> dict:
    """A fresh copy of :data:`FIG4` with top-level keys replaced or added."""
    return {**copy.deepcopy(FIG4), **changes}
