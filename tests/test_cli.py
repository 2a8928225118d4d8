"""planner's command line: output, exit codes and one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from planner.cli import main

RECT = "30,20 30,50 60,50 60,20"
TRI = "10,30 20,70 30,40"


def test_j_prints_the_papers_fig1_value_weights_and_critical_points(capsys):
    assert main(["j", "--link", RECT, "--obstacle", "7.5,30 17.5,70 27.5,40"]) == 0
    out = capsys.readouterr().out
    assert "J = 0.08333333 " in out and "beta" in out and "link point" in out


def test_j_json_and_l1_form(capsys):
    assert main(["j", "--link", RECT, "--obstacle", "2,30 12,70 22,40", "--form", "l1",
                 "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["J"] == pytest.approx(8.0) and data["form"] == "l1"
    assert set(data) >= {"beta", "mu", "link_point", "obstacle_point", "backend", "status"}


@pytest.mark.parametrize("argv, words", [
    (["j", "--link", "30,20 30", "--obstacle", TRI], "--link"),
    (["j", "--link", RECT, "--obstacle", "a,b"], "--obstacle"),
    (["j", "--link", RECT, "--obstacle", TRI, "--backend", "gurobi"], "backend"),
    (["run", "no-such-problem"], "neither a file nor a bundled problem"),
    (["run", "missing.toml"], "no such file"),
    (["run", "paper-fig4", "--csv", "/no/such/folder/out.csv"], "does not exist"),
    (["run", "paper-fig4", "--metric", "l1"], "--j-min: --metric l1 changes what j_min means"),
    (["run", "paper-fig4", "--j-min", "3"], "--j-min: must be > 0 (and < 2"),
    (["run", "paper-fig4", "--plot", "out.pdfx"], "--plot: unsupported image format 'pdfx'"),
    (["j", "--link", "", "--obstacle", TRI], "--link: no points given"),
    (["j", "--link", RECT, "--obstacle", "nan,1 2,3"], "--obstacle: non-finite coordinate"),
    (["j", "--link", RECT, "--obstacle", "1,2,3"], "--obstacle: points have 3 coordinates"),
    (["j", "--link", "1,2 3,4,5", "--obstacle", TRI], "--link: every point needs the same"),
    (["run", "paper-fig4", "--engine", "turbo"], "argument --engine: invalid choice"),
    (["run", "paper-fig4", "--csv", ""], "--csv: empty path"),
    (["run", "paper-fig4", "--plot", " "], "--plot: empty path"),
    (["run", "paper-fig4", "--csv", "x.csv", "--plot", "x.csv"], "--plot: the same file"),
])
def test_bad_input_exits_2_with_one_line(argv, words, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0] and "Traceback" not in err[0]


def test_bad_problem_file_names_the_file_and_key(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[robot]\nlengths = [1.0]\nmasses = [1.0]\nq0 = [0.0]\n'
                   'colour = "red"\n[trajectory]\nstart = [0.5, 0]\nend = [0.5, 0.1]\n'
                   'duration = 1.0\n')
    assert main(["run", str(bad)]) == 2
    assert f"{bad}: robot.colour: unknown key" in capsys.readouterr().err


def test_run_writes_csv_and_plot_and_reports(tmp_path, capsys):
    csv_path, png = tmp_path / "f4.csv", tmp_path / "f4.png"
    assert main(["run", "paper-fig4", "--csv", str(csv_path), "--plot", str(png),
                 "--fail-on-collision"]) == 0
    out = capsys.readouterr().out
    assert "collided  no" in out and "RMS" in out and "real time" in out
    assert csv_path.stat().st_size > 100_000 and png.stat().st_size > 10_000


def test_fail_on_collision_exits_3_without_avoidance(capsys):
    assert main(["run", "paper-fig4", "--no-avoidance", "--fail-on-collision", "--json"]) == 3
    data = json.loads(capsys.readouterr().out)
    assert data["collided"] is True and data["first_contact"] > 0


def test_problems_lists_the_bundled_scenes(capsys):
    assert main(["problems"]) == 0
    out = capsys.readouterr().out
    assert "paper-fig3" in out and "paper-fig4" in out


def test_console_script_is_installed():
    res = subprocess.run([sys.executable, "-m", "planner.cli", "j", "--link", RECT,
                          "--obstacle", TRI], capture_output=True, text=True, check=False)
    assert res.returncode == 0 and "J = 0 " in res.stdout


def test_metric_override_with_a_length_threshold_runs(capsys):
    assert main(["run", "paper-fig4", "--metric", "l1", "--j-min", "8", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["collided"] is False and data["min_j"] > 6.0  # mm, L1 >= Euclidean


def test_progress_bar_runs_when_stderr_is_a_terminal(monkeypatch, capsys):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    assert main(["run", "paper-fig4"]) == 0
    assert "collided  no" in capsys.readouterr().out


def test_engine_choices_are_the_rollouts_engines():
    from planner import cli, rollout

    assert cli.ENGINES == rollout.ENGINES


def test_a_folder_given_as_the_problem_is_named_as_a_folder(tmp_path, capsys):
    assert main(["run", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is a folder, not a problem file" in err[0]


def _no_rollout(monkeypatch):
    """Make any rollout fail loudly: an error found before the run must not start one."""
    import planner.rollout

    def refuse(*args, **kwargs):
        raise AssertionError("the run started before its outputs were checked")

    monkeypatch.setattr(planner.rollout, "rollout", refuse)


@pytest.mark.parametrize("flag", ["--csv", "--plot"])
def test_an_existing_folder_as_output_is_refused_before_the_run(flag, tmp_path, monkeypatch,
                                                                 capsys):
    _no_rollout(monkeypatch)
    assert main(["run", "paper-fig4", flag, str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{flag}: {str(tmp_path)!r} is a folder" in err[0]


def test_empty_output_paths_are_refused_before_the_run(tmp_path, monkeypatch, capsys):
    _no_rollout(monkeypatch)
    for argv in (["--csv", ""], ["--plot", ""]):
        assert main(["run", "paper-fig4", *argv]) == 2
        assert "empty path" in capsys.readouterr().err
    assert main(["bench", "model", "--json", str(tmp_path)]) == 2
    assert "--json: " in capsys.readouterr().err


def test_version_is_the_packages(capsys):
    import planner

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"planner {planner.__version__}"


@pytest.mark.parametrize("command", ["j", "run", "problems", "robots", "bench", "figures"])
def test_every_subcommand_help_page_has_a_description(command, capsys):
    parser = __import__("planner.cli", fromlist=["build_parser"]).build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    assert sub.description and len(sub.description) > 40
    assert main([command, "--help"]) == 0
    assert sub.description.splitlines()[0] in capsys.readouterr().out


def test_backend_choices_are_the_describing_backends_and_are_listed(capsys):
    from planner import cli, describing

    assert sorted(cli.BACKENDS) == sorted(describing.BACKENDS)
    assert main(["j", "--help"]) == 0
    help_text = " ".join(capsys.readouterr().out.split())
    assert all(name in help_text for name in cli.BACKENDS)


def test_a_closed_pipe_ends_the_output_quietly():
    # `planner j ... | head -0`: the reader is gone before planner writes.
    proc = subprocess.Popen([sys.executable, "-m", "planner.cli", "j", "--link", RECT,
                             "--obstacle", TRI], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141
    assert "BrokenPipeError" not in err and "Exception ignored" not in err, err


def test_printed_numbers_carry_no_solver_noise(capsys):
    assert main(["j", "--link", RECT, "--obstacle", "5,30 15,70 25,40", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["J"] == 0.1666667 and data["link_point"] == [30.0, 48.0]
    assert all(v == float(f"{v:.7g}") for v in data["beta"] + data["mu"])
    assert main(["run", "paper-fig4", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["simulated"] == 1.7
    floats = [v for v in data.values() if isinstance(v, float)]
    assert floats and all(v == float(f"{v:.6g}") for v in floats)


def test_tidy_rounds_relative_to_the_largest_entry():
    from planner.cli import significant, tidy

    assert tidy([47.9999996864, -1e-12, 2.3000000000000003]) == [48.0, 0.0, 2.3]
    assert tidy([-0.0]) == [0.0] and str(tidy([-0.0])[0]) == "0.0"
    assert tidy(None) is None
    assert significant(-0.0, 4) == 0.0 and str(significant(-0.0, 4)) == "0.0"
    assert significant(0.000123456789, 3) == 0.000123


def test_a_collision_names_the_link_from_1_the_obstacle_and_the_time(capsys):
    assert main(["run", "paper-fig4", "--no-avoidance"]) == 0
    out = capsys.readouterr().out
    assert "avoidance off" in out
    assert "collided  yes: link 3 with block at t = 1.0" in out, out
    assert main(["run", "paper-fig4", "--no-avoidance", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    first = data["contacts"][0]
    assert set(first) == {"link", "obstacle", "obstacle_index", "first", "last", "duration"}
    assert (first["link"], first["obstacle"]) == (3, "block")
    assert first["first"] == data["first_contact"] and data["avoidance"]["enabled"] is False


def test_run_says_which_law_ran_and_whether_the_end_effector_gave_way(capsys):
    from planner.cli import main

    assert main(["run", "paper-fig4", "--quiet", "--law", "paper"]) == 0
    out = capsys.readouterr().out
    assert "law       paper:" in out and "no floor" in out and "gave way for" in out
    assert main(["run", "paper-fig4", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "law       nullspace:" in out and "floor 0.80" in out and "gave way never" in out


def test_problems_lists_every_bundled_scene_without_loading_it_and_says_what_it_needs(
        capsys, monkeypatch):
    # A core install (no 3D stack) still lists every scene, the spatial ones marked; the
    # listing reads the files only (no arm is built).
    import importlib.util

    from planner.problem import bundled_problems

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "pinocchio" else real(name, *a))
    assert main(["problems"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(bundled_problems())
    spatial = set(bundled_problems(spatial=True))
    for line in lines:
        name = line.split()[0]
        assert ('[needs pip install "planner[spatial]"]' in line) == (name in spatial), line


def test_a_run_that_starts_inside_the_band_says_so_and_the_law_holds_its_start_value(capsys):
    # Fig. 4 starts at J = 0.495: with J_min = 0.7 that is 0.707 J_min, below the 0.80 floor.
    assert main(["run", "paper-fig4", "--metric", "describing", "--j-min", "0.7"]) == 0
    out = capsys.readouterr().out
    law = next(line for line in out.splitlines() if line.startswith("law"))
    assert "started inside it, at 0.707" in law, law
    assert main(["run", "paper-fig4", "--metric", "describing", "--j-min", "0.7", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["start_ratio"] < s["floor"] and s["min_ratio"] >= s["start_ratio"] - 1e-9
    assert main(["run", "paper-fig4"]) == 0
    assert "started inside" not in capsys.readouterr().out


@pytest.mark.skipif(not (__import__("shutil").which("cc") or __import__("shutil").which("gcc")),
                    reason="no C compiler")
def test_run_says_when_a_compiled_library_of_the_shape_is_loaded(capsys, tmp_path, monkeypatch):
    # A second scene of the shape (another J_min) in a new process: its library is loaded.
    import planner.rollout as ro

    monkeypatch.setenv("PLANNER_CACHE_DIR", str(tmp_path))
    ro.clear_functions()
    assert main(["run", "paper-fig4", "--engine", "compiled"]) == 0
    assert "compiled this problem shape's library" in capsys.readouterr().out
    ro.clear_functions()  # as a new process would start
    assert main(["run", "paper-fig4", "--engine", "compiled", "--j-min", "0.06"]) == 0
    ro.clear_functions()
    assert "library, compiled earlier, loaded" in capsys.readouterr().out


def test_bench_help_names_every_bench_item_in_its_order(capsys):
    from planner import bench
    from planner.cli import BENCH_ITEMS

    assert list(BENCH_ITEMS) == list(bench.ITEMS)
    assert main(["bench", "--help"]) == 0
    assert ", ".join(bench.ITEMS) in " ".join(capsys.readouterr().out.split())


def test_a_run_that_ends_giving_way_says_so_with_the_hands_error(monkeypatch, capsys):
    import dataclasses

    import planner.rollout as rollout_module

    real = rollout_module.rollout

    def ends_yielding(problem, **kwargs):
        traj = real(problem, **kwargs)
        yielding = traj.yielding.copy()
        yielding[-5:] = 0.5
        return dataclasses.replace(traj, yielding=yielding)

    monkeypatch.setattr(rollout_module, "rollout", ends_yielding)
    assert main(["run", "paper-fig4"]) == 0
    law = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("law"))
    assert "and was still giving way at the end (" in law and "mm from where it should be)" in law


def test_robots_lists_each_named_robot_with_its_installed_files(capsys):
    from pathlib import Path

    from planner.robots.catalog import ROBOTS, example_robot_data

    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    for name in ROBOTS:
        assert any(line.startswith(name) for line in out.splitlines())
    files = [Path(line.split(maxsplit=1)[1]) for line in out.splitlines()
             if line.split()[:1] in (["urdf"], ["srdf"])]
    assert len(files) == 2 * len(ROBOTS) and all(f.is_file() for f in files)
    assert "fixed_joints = { panda_finger_joint1 = 0.0, panda_finger_joint2 = 0.0 }" in out
    assert f'package_dirs for these URDFs, copied or edited: ["{example_robot_data()}"]' in out


def test_robots_without_example_robot_data_lists_the_names_and_says_why(monkeypatch, capsys):
    import planner.robots.catalog as catalog

    def missing():
        raise ImportError("the named robots need example-robot-data: pip install ...")

    monkeypatch.setattr(catalog, "example_robot_data", missing)
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("panda") and "(files not listed: the named robots need" in out


def test_the_summary_reports_the_largest_torque_step(capsys):
    from planner.problem import load
    from planner.rollout import rollout

    step, joint, when = rollout(load("paper-fig4")).largest_torque_step()
    assert main(["run", "paper-fig4"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("torques"))
    assert f"(joint {joint + 1}) at t = {when:.3f} s" in line
    assert main(["run", "paper-fig4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["largest_torque_step"]["joint"] == f"joint {joint + 1}"
    assert out["largest_torque_step"]["n_m"] == pytest.approx(step, rel=1e-5)


def test_a_plot_path_without_a_suffix_is_refused_naming_the_formats(tmp_path, monkeypatch,
                                                                     capsys):
    _no_rollout(monkeypatch)
    assert main(["run", "paper-fig4", "--plot", str(tmp_path / "fig4")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("planner: error: --plot: ")
    assert "no suffix" in err[0] and "png" in err[0] and "svg" in err[0]
    assert not (tmp_path / "fig4").exists()


def test_sigterm_ends_a_run_as_ctrl_c_does_keeping_the_partial_csv(tmp_path):
    # A batch scheduler's time limit sends SIGTERM: the run stops as on Ctrl-C (exit 130, the
    # samples so far in the .partial CSV) instead of dying without a word.
    import os
    import signal
    import time

    from planner.problem import resolve

    scene = tmp_path / "long.toml"
    scene.write_text(resolve("paper-fig4").read_text() + "\n[simulation]\nduration = 600.0\n")
    csv_path = tmp_path / "run.csv"
    proc = subprocess.Popen([sys.executable, "-m", "planner.cli", "run", str(scene), "--csv",
                             str(csv_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        time.sleep(4.0)  # past the set-up: the rollout is running
        os.kill(proc.pid, signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, (proc.returncode, err)
    assert "status    INTERRUPTED" in out, out
    partial = tmp_path / "run.partial.csv"
    assert partial.is_file() and not csv_path.exists()
    rows = [line for line in partial.read_text().splitlines() if not line.startswith("#")]
    assert len(rows) > 2  # a header and samples
