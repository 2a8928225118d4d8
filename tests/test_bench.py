"""planner.bench: well-formed rows, table and JSON (correctness only, never timing)."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from planner import bench
from planner.cli import main
from planner.errors import InputError

FIELDS = {"item", "what", "median", "min", "max", "unit", "ratio", "ratio_to", "note"}


_ROWS: dict[str, list[bench.Row]] = {}


def rows_of(item: str) -> list[bench.Row]:
    """One item's quick rows, run once per session by the first test that needs them (so that
    each item's cost lands in its own test, not in one long fixture)."""
    if item not in _ROWS:
        _ROWS[item] = bench.run([item], quick=True)
    return _ROWS[item]


@pytest.fixture(scope="module")
def rows() -> list[bench.Row]:
    return [r for item in bench.ITEMS for r in rows_of(item)]


@pytest.mark.parametrize("item", list(bench.ITEMS))
def test_rows_are_well_formed(item):
    mine = rows_of(item)
    assert mine and {r.item for r in mine} == {item}
    whats = {r.what for r in mine}
    for r in mine:
        assert isinstance(r, bench.Row)
        assert {f.name for f in dataclasses.fields(r)} == FIELDS
        assert all(math.isfinite(v) for v in (r.median, r.min, r.max)), r
        assert r.min <= r.median <= r.max, r
        if r.unit:  # a time, a memory or a factor (growth exponents are unitless)
            assert r.median > 0, r
        assert (r.ratio is None) == (r.ratio_to is None), r
        if r.ratio is not None:
            assert math.isfinite(r.ratio) and r.ratio > 0, r
            assert r.ratio_to in whats, r
        assert isinstance(r.note, str)
    with pytest.raises(dataclasses.FrozenInstanceError):
        mine[0].median = 1.0  # type: ignore[misc]


def test_every_item_gives_rows(rows):
    assert {r.item for r in rows} == set(bench.ITEMS)


def test_targets_are_stated(rows):
    notes = " ".join(r.note for r in rows)
    for phrase in ("<= 5 us", "<= 3 us", ">= 200", ">= 300", "<= 1.2", "< 20 us", "<= 50 us",
                   "faster than real time", "<= 0.1 s", "< 300 MB"):
        assert phrase in notes, phrase


def test_j_compares_with_linprog_and_casadi(rows):
    j = [r for r in rows if r.item == "j"]
    cold = j[0]
    assert "per pair" in cold.what
    refs = {r.what: r.ratio_to for r in j}
    assert any("linprog" in w and ref == cold.what for w, ref in refs.items())
    assert any("casadi" in w and ref == cold.what for w, ref in refs.items())
    assert any("coal" in r.note or "coal" in r.what for r in j)


def test_scaling_has_exponents(rows):
    whats = [r.what for r in rows if r.item == "scaling"]
    assert any("growth exponent, p = 2" in w for w in whats)
    assert any("growth exponent, p = 3" in w for w in whats)


def test_format_table(rows):
    text = bench.format_table(rows)
    head = text.splitlines()[:2]
    assert head[0].startswith("machine:") and "cores" in head[0]
    assert all(name in head[1] for name in ("python", "numpy", "casadi", "daqp"))
    for r in rows:
        assert r.what in text


def test_write_json(rows, tmp_path):
    path = tmp_path / "bench.json"
    bench.write_json(rows, path)
    data = json.loads(path.read_text())
    assert set(data) == {"machine", "created", "rows"}
    assert {"platform", "cpu", "cores", "python", "numpy", "casadi", "daqp"} <= set(
        data["machine"])
    assert len(data["rows"]) == len(rows)
    assert all(set(row) == FIELDS for row in data["rows"])
    assert data["rows"][0]["median"] == rows[0].median


def test_unknown_item_is_an_input_error():
    with pytest.raises(InputError, match="items"):
        bench.run(["nope"], quick=True)


def test_cli_bench(tmp_path, capsys):
    path = tmp_path / "model.json"
    assert main(["bench", "model", "--quick", "--json", str(path)]) == 0
    assert "model_buffer" in capsys.readouterr().out
    assert {r["item"] for r in json.loads(path.read_text())["rows"]} == {"model"}


def test_targets_read_as_target_measured_and_met_or_not():
    # the figure, what it is compared to, and by how much it is off: not "MISSED by 11.2x"
    assert bench._target(2.5, "<=", 3, "us") == "target <= 3 us: met (2.5 us)"
    assert bench._target(9.14, "<=", 5, "us", "first target") == \
        "first target <= 5 us: not met (9.14 us, 1.83x the target)"
    assert bench._target(129, ">=", 200, "x") == \
        "target >= 200 x: not met (129 x, 0.645x the target)"


def test_the_table_says_what_its_targets_are(rows):
    text = bench.format_table(rows)
    assert "targets (in the notes): the project's own speed goals" in text
    assert "MISSED" not in text
