"""planner.sweep.spec: sweep files validated, every error naming the file and the key."""

from __future__ import annotations

import math

import pytest

from planner.errors import InputError, ProblemFileError
from planner.problem import resolve as resolve_bundled
from planner.sweep.spec import (
    ENGINES,
    GRID_FACTORS,
    bundled_sweeps,
    canonical_json,
    load_sweep,
    sweep_from_dict,
)
from tests.sweeps import write_tiny


def _base(**extra):
    data = {"name": "s", "base": "paper-fig4", "seed": 1, "scenes": 2,
            "random": {"obstacles": {"count": [1, 1], "centre": [[140.0, 80.0], [250.0, 160.0]],
                                     "size": [[20.0, 10.0], [80.0, 50.0]]}}}
    data.update(extra)
    return data


def test_the_engines_are_the_rollouts():
    from planner.rollout import ENGINES as ROLLOUT_ENGINES

    assert ENGINES == ROLLOUT_ENGINES


def test_a_tiny_sweep_file_loads(tmp_path):
    spec = load_sweep(write_tiny(tmp_path))
    assert spec.factors == ("metric", "j_min")
    assert spec.grid == ((("metric", "describing"), ("j_min", 0.05)),
                         (("metric", "l1"), ("j_min", 5.0)))
    assert spec.total == 4 * 2
    assert spec.locate(5) == (2, 1)
    assert spec.base()["simulation"]["duration"] == 0.05


def test_bundled_sweeps_load_and_compare_the_three_measures():
    sweeps = bundled_sweeps()
    assert {"fig4-metrics", "fig4-quick"} <= set(sweeps)
    spec = load_sweep("fig4-metrics")
    metrics = {dict(p)["metric"] for p in spec.grid}
    assert metrics == {"describing", "l1", "distance"}
    assert spec.scenes >= 1000
    # Thresholds in each metric's unit: J is dimensionless (< 2), l1 and D are lengths (mm).
    for p in spec.grid:
        d = dict(p)
        assert (d["j_min"] < 1) == (d["metric"] == "describing")


def test_the_grid_is_every_combination_in_file_order():
    spec = sweep_from_dict(_base(grid={"frequency": [30.0, 40.0], "avoidance": [True, False]}))
    assert spec.grid == ((("frequency", 30.0), ("avoidance", True)),
                         (("frequency", 30.0), ("avoidance", False)),
                         (("frequency", 40.0), ("avoidance", True)),
                         (("frequency", 40.0), ("avoidance", False)))


def test_the_digest_ignores_the_scene_count_but_not_the_seed():
    a = sweep_from_dict(_base(scenes=2))
    b = sweep_from_dict(_base(scenes=20))
    c = sweep_from_dict(_base(seed=2))
    assert a.digest == b.digest != c.digest


def test_a_relative_base_is_found_beside_the_sweep_file(tmp_path):
    from planner.problem import resolve

    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "scene.toml").write_text(resolve("paper-fig4").read_text())
    path = tmp_path / "sub" / "s.toml"
    path.write_text('name = "s"\nbase = "scene.toml"\n')
    assert load_sweep(path).base()["robot"]["lengths"] == [100.0] * 4


def test_a_base_problems_own_files_are_relative_to_it_not_to_the_sweep_file(tmp_path,
                                                                             monkeypatch):
    pytest.importorskip("pinocchio", reason='the 3D stack: pip install "planner[spatial]"')
    from planner.problem import from_dict
    from planner.robots.catalog import robot_files

    urdf, _ = robot_files("panda")
    (tmp_path / "problems" / "arm").mkdir(parents=True)
    (tmp_path / "problems" / "arm" / "panda.urdf").write_text(urdf.read_text())
    shelf = (resolve_bundled("panda-shelf").read_text()
             .replace('model = "panda"', 'urdf = "arm/panda.urdf"\n'
                      'package_dirs = ["share"]\n'
                      'fixed_joints = { panda_finger_joint1 = 0.0, panda_finger_joint2 = 0.0 }'))
    (tmp_path / "problems" / "share").symlink_to(urdf.parents[4], target_is_directory=True)
    (tmp_path / "problems" / "mine.toml").write_text(shelf)
    sweep = tmp_path / "study.toml"
    sweep.write_text('name = "s"\nbase = "problems/mine.toml"\n'
                     '[set]\n"simulation.duration" = 0.05\n')
    robot = load_sweep(sweep).base()["robot"]
    assert robot["urdf"] == str((tmp_path / "problems" / "arm" / "panda.urdf").resolve())
    assert robot["package_dirs"] == [str((tmp_path / "problems" / "share").resolve())]
    monkeypatch.chdir(tmp_path.parent)  # a scene's problem loads from anywhere
    assert from_dict(load_sweep(sweep).base()).robot.urdf == robot["urdf"]


@pytest.mark.parametrize(("change", "key", "what"), [
    ({"base": "no-such-problem"}, "base", "neither a file nor a bundled problem"),
    ({"bogus": 1}, "bogus", "unknown key"),
    ({"seed": -1}, "seed", "whole number"),
    ({"engine": "warp"}, "engine", "must be one of"),
    ({"set": {"robot": 1}}, "set.robot", "dotted"),
    ({"set": {"robot.masses": [1.0]}}, "set.robot.masses", "expected 4 values"),
    ({"grid": {"speed": [1.0]}}, "grid.speed", "unknown grid factor"),
    ({"grid": {"metric": []}}, "grid.metric", "non-empty list"),
    ({"grid": {"metric": ["l2"]}}, "grid.metric", "must be one of"),
    ({"grid": {"j_min": [3.0]}}, "grid.j_min", "never exceeds 2"),
    ({"grid": {"frequency": [1.0, 1.0]}}, "grid.frequency", "repeated"),
    ({"grid": {"metric": ["l1"], "j_min": {"l2": [1.0]}}}, "grid.j_min.l2", "not a metric"),
    ({"grid": {"metric": ["l1", "distance"], "j_min": {"l1": [1.0]}}}, "grid.j_min",
     "no levels for metric 'distance'"),
    ({"grid": {"metric": ["l1"], "j_min": {"l1": [1.0], "distance": [1.0]}}},
     "grid.j_min.distance", "not swept"),
    ({"random": {"obstacles": {"count": [2, 1], "centre": [[0, 0], [1, 1]],
                               "size": [[1, 1], [2, 2]]}}}, "random.obstacles.count",
     "low 2 > high 1"),
    ({"random": {"obstacles": {"count": [1, 1], "centre": [[0, 0], [1, 1]],
                               "size": [[0, 1], [2, 2]]}}}, "random.obstacles.size", "> 0"),
    ({"random": {"obstacles": {"count": [1, 1], "centre": [[5, 0], [1, 1]],
                               "size": [[1, 1], [2, 2]]}}}, "random.obstacles.centre",
     "low 5 > high 1"),
    ({"random": {"robot": {"links": [3, 5], "lengths": [50.0, 90.0]}}},
     "random.robot.masses", "needed when links is drawn"),
    ({"random": {"robot": {"lengths": [0.0, 90.0]}}}, "random.robot.lengths", "> 0"),
    ({"random": {"control": {"speed": [1.0, 2.0]}}}, "random.control.speed",
     "not a [control] key"),
    ({"random": {"line": {"start": [1.0, 2.0]}}}, "random.line.start", "expected a box"),
    ({"random": {}, "scenes": 3}, "scenes", "would all be the same scene"),
    ({"random": {"control": {"frequency": [30.0, 50.0]}},
      "grid": {"frequency": [40.0]}}, "grid.frequency", "also drawn"),
])
def test_errors_name_the_file_and_the_key(tmp_path, change, key, what):
    data = _base()
    data.update(change)
    with pytest.raises(ProblemFileError) as info:
        sweep_from_dict(data, source="my.toml")
    assert info.value.file == "my.toml"
    assert info.value.key == key, str(info.value)
    assert what in info.value.what, str(info.value)


def test_a_problem_file_given_as_a_sweep_says_so():
    import tomllib

    from planner.problem import resolve

    data = tomllib.loads(resolve("paper-fig4").read_text())
    with pytest.raises(ProblemFileError, match=r"robot: this is a problem file .* planner run"):
        sweep_from_dict(data)


def test_a_file_that_is_not_toml_names_the_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("name = \n")
    with pytest.raises(ProblemFileError, match=r"bad\.toml: \(syntax\)"):
        load_sweep(path)


def test_an_unknown_name_lists_the_bundled_sweeps():
    with pytest.raises(InputError, match="fig4-metrics"):
        load_sweep("no-such-sweep")


def test_canonical_json_is_stable_and_refuses_nan():
    assert canonical_json({"b": 0.1, "a": [1, 2.5]}) == '{"a":[1,2.5],"b":0.1}'
    with pytest.raises(ValueError):
        canonical_json({"a": float("nan")})


def test_every_short_factor_name_is_a_problem_key():
    import tomllib

    from planner.problem import from_dict, resolve
    from planner.sweep.spec import _set_key

    base = tomllib.loads(resolve("paper-fig4").read_text())
    for factor, path in GRID_FACTORS.items():
        data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
        value = {"metric": "l1", "avoidance": True, "substeps": 3}.get(factor, 0.07)
        _set_key(data, path, value)
        from_dict(data)  # raises if the key is not one the problem file knows


def test_a_spatial_base_sweeps_grid_factors_and_refuses_random_draws_by_name():
    pytest.importorskip("pinocchio", reason='the 3D stack: pip install "planner[spatial]"')
    spatial = {"name": "p", "base": "panda-shelf", "seed": 1,
               "set": {"simulation.duration": 0.05}, "grid": {"j_min": [0.03, 0.05]}}
    spec = sweep_from_dict(spatial)
    assert len(spec.grid) == 2 and spec.scenes == 1
    with pytest.raises(ProblemFileError, match=r"random: random draws are for planar problems"):
        sweep_from_dict({**spatial, "random": _base()["random"]})


def test_a_spatial_scene_run_is_a_row_with_the_mesh_verdict():
    pytest.importorskip("pinocchio", reason='the 3D stack: pip install "planner[spatial]"')
    from planner.sweep.runs import run_one

    spec = sweep_from_dict({"name": "p", "base": "panda-shelf", "seed": 1,
                            "set": {"simulation.duration": 0.05}, "grid": {"j_min": [0.05]}})
    row = run_one(spec, 0)
    assert row["status"] == "completed" and row["error"] in (None, "")
    assert row["collided"] is False and row["min_clearance"] > 0.05  # metres, at the start pose
    assert row["j_min"] == 0.05
    # the spatial verdicts a Panda study needs, as planner run reports them
    assert row["left_limits"] is False and row["min_joint_margin"] > 0.0
    assert row["saturated"] == 0 and 0.0 < row["max_speed_ratio"] < 1.0
    assert 0.0 < row["min_self_clearance"] < math.inf


def test_a_flat_j_min_list_across_the_dimensionless_j_and_a_length_is_refused():
    flat = _base(grid={"metric": ["describing", "l1"], "j_min": [0.05, 5.0]})
    with pytest.raises(ProblemFileError, match=r"grid.j_min: a flat list crosses .* per "
                       r"metric, as a table"):
        sweep_from_dict(flat)
    # the lengths share a unit: one list serves both; a table per metric always did
    assert len(sweep_from_dict(_base(grid={"metric": ["l1", "distance"],
                                           "j_min": [2.0, 5.0]})).grid) == 4
    table = _base(grid={"metric": ["describing", "l1"],
                        "j_min": {"describing": [0.05], "l1": [5.0]}})
    assert len(sweep_from_dict(table).grid) == 2
