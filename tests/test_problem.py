"""planner.problem: loading, the schema's validation, and the bundled scenes' stated facts."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from scenes import FIG4, edited

from planner.errors import InputError, ProblemFileError
from planner.problem import bundled_problems, from_dict, load, parse_angle
from planner.robots import PlanarArm

BASE = FIG4


def variant(path: str, value, *, delete: bool = False) -> dict:
    return edited(BASE, path, value, delete=delete)


def test_bundled_problems_include_the_paper_scenes_and_all_load():
    names = bundled_problems()
    assert {"paper-fig3", "paper-fig4"} <= set(names)
    assert len(names) >= 3
    for name in names:
        p = load(name)
        assert p.obstacles and p.avoidance.enabled


@pytest.mark.parametrize("text, value", [
    ("pi", math.pi), ("-pi/2", -math.pi / 2), ("pi/3.7", math.pi / 3.7),
    ("2*pi/3", 2 * math.pi / 3), ("0.5pi", math.pi / 2), (" - pi / 4 ", -math.pi / 4),
    (0.25, 0.25), (-1, -1.0),
])
def test_parse_angle_reads_numbers_and_pi_fractions(text, value):
    assert parse_angle(text, "q0[0]", "f") == pytest.approx(value, rel=1e-15)


@pytest.mark.parametrize("text", ["pi/0", "tau", "pi pi", "", True, [1.0], "1e999"])
def test_parse_angle_rejects_what_it_cannot_read(text):
    with pytest.raises(ProblemFileError):
        parse_angle(text, "q0[0]", "f")


def test_fig4_initial_pose_puts_the_end_effector_on_the_desired_start():
    p = load("paper-fig4")
    arm = PlanarArm(np.asarray(p.robot.lengths) * p.scale, p.robot.masses)
    x = arm.end_effector(np.asarray(p.robot.q0)) / p.scale
    assert np.allclose(x, p.trajectory.start, atol=0.05)  # 282.84 vs the paper's 282.8


def test_fig3_initial_pose_is_off_the_line_and_an_approach_reconciles_it():
    p = load("paper-fig3")
    arm = PlanarArm(np.asarray(p.robot.lengths) * p.scale, p.robot.masses)
    x = arm.end_effector(np.asarray(p.robot.q0)) / p.scale
    assert np.allclose(x, [287.3, 94.3], atol=0.1)
    assert p.trajectory.start == (250.0, 15.0) and p.trajectory.approach > 0


def test_defaults_fill_what_the_file_leaves_out():
    p = from_dict(BASE)
    assert p.control.rate_hz == 1000.0
    assert p.simulation.duration == pytest.approx(1.7)
    assert p.robot.dq0 == (0.0,) * 4
    assert p.avoidance.metric == "describing"
    assert p.scale == 1e-3


@pytest.mark.parametrize("path, value, key, words", [
    ("colour", "red", "colour", "unknown key"),
    ("robot.lenghts", [1.0], "robot.lenghts", "unknown key"),
    ("control.gain", 3.0, "control.gain", "unknown key"),
    ("robot.masses", [1.0, 1.0], "robot.masses", "expected 4 values"),
    ("robot.lengths.2", -1.0, "robot.lengths[2]", "must be > 0"),
    ("robot.masses.0", 0.0, "robot.masses[0]", "must be > 0"),
    ("robot.masses.1", "heavy", "robot.masses[1]", "expected a number"),
    ("robot.q0", [0.0, 0.0], "robot.q0", "expected 4 angles"),
    ("robot.gravity", -9.81, "robot.gravity", "must be >= 0"),
    ("trajectory.start", [1.0], "trajectory.start", "expected 2 values"),
    ("trajectory.duration", 0.0, "trajectory.duration", "must be > 0"),
    ("trajectory.profile", "cubic", "trajectory.profile", "must be one of"),
    ("length_unit", "inch", "length_unit", "must be one of"),
    ("avoidance.metric", "gjk", "avoidance.metric", "must be one of"),
    ("avoidance.j_min", 2.5, "avoidance.j_min", "never exceeds 2"),
    ("avoidance.enabled", "yes", "avoidance.enabled", "true or false"),
    ("obstacles.0.vertices", [[0, 0], [10, 10], [0, 10], [10, 0]], "obstacles[0].vertices",
     "not strictly convex"),
    ("obstacles.0.vertices", [[0, 0], [10, 0], [20, 0]], "obstacles[0].vertices", "zero area"),
    ("obstacles.0.vertices", [[0, 0], [10, 0]], "obstacles[0].vertices", "at least 3"),
    ("obstacles.0.vertices", [[150, -10], [250, -10], [250, 10], [150, 10]],
     "obstacles[0].vertices", "overlaps link 3 of the arm (numbered from 1 at the base)"),
    ("trajectory.end", [282.8, 400.0], "trajectory.end", "outside the workspace"),
    ("control.rate_hz", 0.0, "control.rate_hz", "must be > 0"),
    ("simulation", {"substeps": 0}, "simulation.substeps", "whole number"),
])
def test_bad_problem_names_file_key_and_problem(path, value, key, words):
    with pytest.raises(ProblemFileError) as err:
        from_dict(variant(path, value), source="scene.toml")
    msg = str(err.value)
    assert msg.startswith(f"scene.toml: {key}: "), msg
    assert words in msg


@pytest.mark.parametrize("path, key", [("name", "name"), ("robot", "robot"),
                                       ("robot.q0", "robot.q0"),
                                       ("trajectory.duration", "trajectory.duration")])
def test_missing_required_key_is_named(path, key):
    with pytest.raises(ProblemFileError, match=f"^f.toml: {key}: missing"):
        from_dict(variant(path, None, delete=True), source="f.toml")


def test_a_misspelt_required_key_is_named_beside_the_missing_one():
    data = variant("robot.q0", None, delete=True)
    data["robot"]["qo"] = [0.0] * 4
    with pytest.raises(ProblemFileError, match=r"^f.toml: robot.q0: missing \(required\); the "
                       r"table has 'qo', which nothing reads: misspelt\?"):
        from_dict(data, source="f.toml")


def test_an_unknown_key_is_told_the_nearest_known_one():
    with pytest.raises(ProblemFileError, match=r"robot.gravty: unknown key \(did you mean "
                       r"'gravity'\?\)"):
        from_dict(variant("robot.gravty", 9.81), source="f.toml")


def test_a_misspelt_table_is_named_before_what_it_would_have_set():
    data = variant("avoidance", None, delete=True)
    data["avoidence"] = {"j_min": 0.05}  # else: "avoidance.j_min: missing"
    with pytest.raises(ProblemFileError, match=r"^f.toml: avoidence: unknown key \(did you "
                       r"mean 'avoidance'\?\)"):
        from_dict(data, source="f.toml")


def test_a_sweep_file_given_as_a_problem_says_so():
    with pytest.raises(ProblemFileError, match=r"base: this is a sweep file .* planner sweep"):
        from_dict({"name": "s", "base": "paper-fig4"}, source="s.toml")


def test_bad_toml_syntax_and_missing_files_are_input_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ProblemFileError, match="not valid TOML"):
        load(bad)
    with pytest.raises(InputError, match="no such file"):
        load(tmp_path / "missing.toml")
    with pytest.raises(InputError, match="neither a file nor a bundled problem"):
        load("paper-fig5")


def test_a_wheel_carries_the_bundled_problems(tmp_path):
    # Not only an editable install: problems/ installs as the data package planner.problems.
    import importlib.util
    import subprocess
    import sys
    import zipfile
    from pathlib import Path

    if importlib.util.find_spec("setuptools") is None or importlib.util.find_spec("wheel") is None:
        pytest.skip("setuptools and wheel come with the [dev] extra")
    import shutil

    root = Path(__file__).resolve().parent.parent
    src = tmp_path / "src"  # a copy: a build writes build/ and egg-info beside the sources
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(root / name, src / name)
    for name in ("planner", "problems", "sweeps"):
        shutil.copytree(root / name, src / name,
                        ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                          "--no-build-isolation", "-q", "-w", str(tmp_path), str(src)],
                         capture_output=True, text=True, check=False, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    (wheel,) = tmp_path.glob("planner-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for path in bundled_problems().values():
        assert f"planner/problems/{path.name}" in names
    from planner.sweep.spec import bundled_sweeps

    for path in bundled_sweeps().values():  # sweeps/ installs as planner.sweeps
        assert f"planner/sweeps/{path.name}" in names


@pytest.mark.parametrize("avoidance, metric", [
    (None, "describing"),  # no [avoidance] table at all
    ({}, "describing"),
    ({"metric": "describing"}, "describing"),
    ({"metric": "l1"}, "l1"),
    ({"metric": "distance", "band": 0.5}, "distance"),
])
def test_a_scene_with_obstacles_must_state_its_threshold(avoidance, metric):
    # No j_min is right everywhere: J's depends on the unit and the origin, a length's on the
    # scene's size. The error says so and proposes 5% of the mean link (5 mm here).
    data = copy.deepcopy(BASE)
    if avoidance is None:
        del data["avoidance"]
    else:
        data["avoidance"] = avoidance
    with pytest.raises(ProblemFileError) as err:
        from_dict(data, source="scene.toml")
    msg = str(err.value)
    assert msg.startswith("scene.toml: avoidance.j_min: missing"), msg
    assert "j_min = 5 (mm: 5% of the mean link length, 100 mm)" in msg
    if metric != "describing":
        assert f'metric = "{metric}" j_min is the clearance to keep, a length in mm' in msg


def test_the_threshold_suggestion_is_in_the_scenes_unit():
    data = copy.deepcopy(BASE)
    del data["avoidance"]
    data["length_unit"] = "m"
    data["robot"]["lengths"] = [0.4, 0.4, 0.4, 0.4]
    data["trajectory"] = {"start": [1.2, 0.0], "end": [1.2, 0.3], "duration": 1.0}
    data["obstacles"] = [{"vertices": [[0.5, 0.8], [0.6, 0.8], [0.6, 0.9], [0.5, 0.9]]}]
    with pytest.raises(ProblemFileError, match=r"j_min = 0\.02 \(m: 5% of the mean link"):
        from_dict(data)


def test_no_threshold_is_needed_without_obstacles_or_with_avoidance_off():
    data = copy.deepcopy(BASE)
    del data["avoidance"]
    assert not from_dict({**data, "obstacles": []}).avoidance.enabled
    assert not from_dict({**data, "avoidance": {"enabled": False}}).avoidance.enabled


def test_a_start_away_from_the_end_effector_needs_an_approach():
    # q0 puts the end effector at (282.84, 0) mm; a line starting 24 mm away with no approach
    # made X_d jump at t = 0 (an -18 N m spike on a 3-link arm).
    with pytest.raises(ProblemFileError) as err:
        from_dict(variant("trajectory.start", [258.8, 0.0]), source="scene.toml")
    msg = str(err.value)
    assert msg.startswith("scene.toml: trajectory.start: 24 mm from where robot.q0 puts")
    assert "trajectory.approach" in msg
    data = variant("trajectory.start", [258.8, 0.0])
    data["trajectory"]["approach"] = 0.5
    assert from_dict(data).trajectory.approach == 0.5
    assert from_dict(BASE).trajectory.start == (282.8, 0.0)  # 0.04 mm off: the paper's


def test_a_linear_line_blends_by_default_for_four_tracking_time_constants():
    p = from_dict(BASE)
    assert p.trajectory.blend is None and p.trajectory.profile == "linear"
    assert p.trajectory.resolved_blend(p.control.frequency) == pytest.approx(4 / 40.0)
    short = from_dict(variant("trajectory.duration", 0.2))
    assert short.trajectory.resolved_blend(40.0) == pytest.approx(0.05)  # duration / 4
    assert from_dict(variant("trajectory.blend", 0.0)).trajectory.resolved_blend(40.0) == 0.0
    quintic = from_dict(variant("trajectory.profile", "quintic"))
    assert quintic.trajectory.resolved_blend(40.0) == 0.0


@pytest.mark.parametrize("changes, words", [
    ({"blend": 1.0}, "must be <= duration / 2 = 0.85 s"),
    ({"blend": -0.1}, "must be >= 0"),
    ({"blend": 0.1, "profile": "quintic"}, "only a \"linear\" profile blends"),
])
def test_bad_blends_are_named(changes, words):
    data = copy.deepcopy(BASE)
    data["trajectory"].update(changes)
    with pytest.raises(ProblemFileError, match=r"trajectory\.blend") as err:
        from_dict(data)
    assert words in str(err.value)


def test_the_avoidance_law_and_margin_are_read_and_checked():
    from scenes import fig4

    p = from_dict(fig4(avoidance={"j_min": 0.05, "law": "paper", "margin": 0.1}))
    assert (p.avoidance.law, p.avoidance.margin) == ("paper", 0.1)
    assert from_dict(fig4()).avoidance.law == "nullspace"  # the default
    for bad, key in (({"law": "transpose"}, "avoidance.law"), ({"margin": 1.0},
                                                              "avoidance.margin"),
                     ({"margin": 0.0}, "avoidance.margin")):
        with pytest.raises(ProblemFileError, match=key):
            from_dict(fig4(avoidance={"j_min": 0.05, **bad}))
