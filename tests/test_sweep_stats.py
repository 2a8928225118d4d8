"""planner.sweep.stats: the Wilson interval against published values; per-level tables."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.errors import InputError
from planner.sweep.stats import level_table, quantiles, wilson_interval


# Wilson score intervals (95%) as tabulated by Newcombe (1998), Stat. Med. 17, 857, Table I,
# method 3 (without continuity correction): 81/263, 15/148, 0/20, 1/29.
@pytest.mark.parametrize(("k", "n", "low", "high"), [
    (81, 263, 0.2553, 0.3662),
    (15, 148, 0.0624, 0.1605),
    (0, 20, 0.0, 0.1611),
    (1, 29, 0.0061, 0.1718),
])
def test_wilson_matches_newcombes_table(k, n, low, high):
    p, lo, hi = wilson_interval(k, n)
    assert p == pytest.approx(k / n)
    assert lo == pytest.approx(low, abs=6e-5)
    assert hi == pytest.approx(high, abs=6e-5)


def test_wilson_is_symmetric_and_inside_zero_one():
    for n in (1, 7, 50):
        for k in range(n + 1):
            p, lo, hi = wilson_interval(k, n)
            _, lo2, hi2 = wilson_interval(n - k, n)
            assert 0 <= lo <= p <= hi <= 1
            assert lo == pytest.approx(1 - hi2) and hi == pytest.approx(1 - lo2)


def test_wilson_of_no_trials_says_nothing():
    p, lo, hi = wilson_interval(0, 0)
    assert math.isnan(p) and (lo, hi) == (0.0, 1.0)


@pytest.mark.parametrize(("k", "n"), [(3, 2), (-1, 4)])
def test_wilson_rejects_impossible_counts(k, n):
    with pytest.raises(InputError, match="successes"):
        wilson_interval(k, n)


def test_level_table_counts_completed_runs_per_level():
    cols = {"metric": np.array(["a", "a", "b", "b", "b"], dtype=object),
            "status": np.array(["completed", "completed", "completed", "failed", "completed"],
                               dtype=object),
            "collided": np.array([True, False, False, None, True], dtype=object),
            "min_clearance": np.array([0.0, 4.0, 2.0, np.nan, 0.0]),
            "rms_error": np.array([1.0, 2.0, 3.0, np.nan, 5.0]),
            "wall": np.array([0.1, 0.2, 0.3, 0.4, 0.5])}
    a, b = level_table(cols, ["metric"])
    assert (a.level, a.runs, a.n, a.failed, a.collisions) == ((("metric", "a"),), 2, 2, 0, 1)
    assert (b.runs, b.n, b.failed, b.collisions) == (3, 2, 1, 1)
    assert b.rate == 0.5 and (b.low, b.high) == pytest.approx(wilson_interval(1, 2)[1:])
    assert b.clearance[1] == pytest.approx(1.0)  # median of 2 and 0
    (everything,) = level_table(cols, [])
    assert everything.runs == 5 and everything.collisions == 2


def test_quantiles_skip_non_finite_values():
    assert quantiles([1.0, np.inf, np.nan, 3.0], (0.5,)) == (2.0,)
    assert all(math.isnan(q) for q in quantiles([np.nan]))
