"""Statistics of a sweep's rows: Wilson intervals for rates, quantiles, tables per factor level.

Rows are given as columns (a mapping of column name to a 1-D array, as
:meth:`planner.sweep.store.Results.columns` returns them). A collision rate counts completed
runs only (a failed run has no verdict; a diverged one stopped early): ``n`` is their number,
``failed`` the others'.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.stats import norm

from planner.errors import InputError

__all__ = ["QUANTILES", "LevelStats", "level_table", "quantiles", "wilson_interval"]

QUANTILES = (0.05, 0.5, 0.95)


def wilson_interval(successes: int, trials: int, confidence: float = 0.95
                    ) -> tuple[float, float, float]:
    """(rate, low, high): the Wilson score interval for a binomial proportion.

    Unlike the normal (Wald) interval it stays inside [0, 1] and is not empty at 0 or n
    successes, which matters for collision rates near 0. ``trials = 0`` gives (nan, 0, 1).
    """
    if trials < 0 or not 0 <= successes <= trials:
        raise InputError(f"successes: need 0 <= successes <= trials, got {successes}, {trials}")
    if not 0 < confidence < 1:
        raise InputError(f"confidence: must be in (0, 1), got {confidence}")
    if trials == 0:
        return math.nan, 0.0, 1.0
    z = float(norm.ppf(0.5 + confidence / 2))
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    # Exactly 0 and 1 at the ends (the formula gives them up to rounding).
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return p, low, high


def quantiles(values: Any, qs: Sequence[float] = QUANTILES) -> tuple[float, ...]:
    """Quantiles of the finite values (NaN where there are none)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return tuple(math.nan for _ in qs)
    return tuple(float(x) for x in np.quantile(v, qs))


@dataclass(frozen=True)
class LevelStats:
    """The runs at one level of some factors.

    ``rate, low, high``: collision rate of the completed runs and its Wilson 95% interval;
    ``clearance``, ``rms``, ``wall``: the 5%, 50% and 95% quantiles of min clearance and
    tracking RMS (length_unit) and wall time (s) of the completed runs.
    """

    level: tuple[tuple[str, Any], ...]
    runs: int
    n: int
    failed: int
    collisions: int
    rate: float
    low: float
    high: float
    clearance: tuple[float, float, float]
    rms: tuple[float, float, float]
    wall: tuple[float, float, float]

    def label(self) -> str:
        return ", ".join(f"{k}={_fmt(v)}" for k, v in self.level) or "all"


def _fmt(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def level_table(cols: Mapping[str, Any], by: Sequence[str]) -> list[LevelStats]:
    """One :class:`LevelStats` per combination of the ``by`` columns' values present, in
    order of first appearance (the sweep's grid order); ``by = []`` gives one for all rows."""
    for name in by:
        if name not in cols:
            raise InputError(f"by: no column {name!r} in the results")
    status = np.asarray(cols["status"], dtype=object)
    count = status.shape[0]
    keys = [tuple(_py(cols[b][i]) for b in by) for i in range(count)]
    order = list(dict.fromkeys(keys))
    keys_arr = np.empty(count, dtype=object)
    keys_arr[:] = keys
    done = status == "completed"
    collided = np.asarray([bool(c) if c is not None else False for c in cols["collided"]])
    out = []
    for key in order:
        sel = np.array([k == key for k in keys_arr], dtype=bool) if count else np.zeros(0, bool)
        ok = sel & done
        n, hits = int(ok.sum()), int((collided & ok).sum())
        rate, low, high = wilson_interval(hits, n)
        out.append(LevelStats(
            level=tuple(zip(by, key, strict=True)), runs=int(sel.sum()), n=n,
            failed=int(sel.sum()) - n, collisions=hits, rate=rate, low=low, high=high,
            clearance=quantiles(np.asarray(cols["min_clearance"], dtype=float)[ok]),
            rms=quantiles(np.asarray(cols["rms_error"], dtype=float)[ok]),
            wall=quantiles(np.asarray(cols["wall"], dtype=float)[ok])))
    return out


def _py(v: Any) -> Any:
    return v.item() if isinstance(v, np.generic) else v
