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
    assert "J = 0.08333333333" in out and "beta" in out and "link point" in out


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
    (["run", "paper-fig4", "--plot", "out.pdfx"], "plot: unsupported image format 'pdfx'"),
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


def test_run_says_which_law_ran_and_whether_the_end_effector_gave_way(capsys):
    from planner.cli import main

    assert main(["run", "paper-fig4", "--quiet", "--law", "paper"]) == 0
    out = capsys.readouterr().out
    assert "law       paper:" in out and "no floor" in out and "gave way for" in out
    assert main(["run", "paper-fig4", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "law       nullspace:" in out and "floor 0.80" in out and "gave way never" in out
