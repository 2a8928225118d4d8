"""Bad inputs and faults end in the right answer or a typed error, never a silent wrong number.

Each test is one row of the table in docs/robustness.md.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import tempfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scenes import fig4

import planner.describing as describing
from planner.cli import main
from planner.describing import describing_function, describing_matrix
from planner.errors import InputError, PlannerError, ProblemFileError, SolverError
from planner.geometry import convex_hulls_intersect
from planner.problem import from_dict, load
from planner.robots import PlanarArm
from planner.rollout import rollout

RECT = [(30, 20), (30, 50), (60, 50), (60, 20)]
TRI = [(10, 30), (20, 70), (30, 40)]


@pytest.mark.parametrize("h, f, words", [
    ([], TRI, "h: empty point set"),
    ([(0, float("nan"))], TRI, "h: non-finite"),
    (RECT, [(0, float("inf"))], "f: non-finite"),
    (RECT, [(1, 2, 3)], "f: points have 3 coordinates, expected 2"),
    ([(1, 2, 3, 4)], TRI, "h: points must have p = 2 or 3"),
    ([1, 2], TRI, "h: expected an (s, p) array"),
    ("abc", TRI, "h: not an array of numbers"),
])
def test_bad_point_sets_name_the_argument(h, f, words):
    with pytest.raises(InputError) as err:
        describing_function(h, f)
    assert words in str(err.value)


def test_a_non_convex_point_set_is_measured_by_its_convex_hull():
    star = [(0, 0), (10, 0), (5, 2), (10, 10), (0, 10)]  # (5, 2) is a reflex vertex
    hull = [(0, 0), (10, 0), (10, 10), (0, 10)]
    box = [(11, 4), (14, 4), (14, 6), (11, 6)]
    assert describing_function(star, box).value == pytest.approx(
        describing_function(hull, box).value, abs=1e-12)


def test_failed_lp_is_solved_again_exactly(monkeypatch):
    monkeypatch.setattr(describing.daqp, "solve", lambda *a, **k: (np.zeros(4), 0.0, -1, {}))
    m = describing_matrix([RECT, RECT], [np.array(TRI) - [5, 0]])
    assert np.allclose(m.values, 1 / 6, atol=1e-9)


def test_failed_lp_without_a_way_out_names_back_end_status_and_pair(monkeypatch):
    monkeypatch.setattr(describing, "_NATIVE", False)  # daqp.solve from Python, not CasADi's
    monkeypatch.setattr(describing.daqp, "solve", lambda *a, **k: (np.zeros(4), 0.0, -1, {}))
    nan = (np.nan, np.zeros(4), np.zeros(3), np.zeros(4), 0.0, np.zeros(2))
    monkeypatch.setitem(describing.BACKENDS, "casadi:highs", lambda *a, **k: nan)
    with pytest.raises(SolverError) as err:
        describing_matrix([RECT, RECT], [TRI])
    msg = str(err.value)
    assert "'daqp'" in msg and "exitflag -1" in msg and "link 1, obstacle 1" in msg


def test_wrong_lp_answer_is_caught_and_repaired(monkeypatch):
    real = describing.daqp.solve

    def off_by_a_bit(*args, **kwargs):
        x, f, flag, info = real(*args, **kwargs)
        x = x.copy()
        x[-1] -= 0.01  # a wrong vertex value: the certificate must notice
        return x, f, flag, info

    monkeypatch.setattr(describing.daqp, "solve", off_by_a_bit)
    r = describing_function(RECT, np.array(TRI) - [5, 0])
    assert r.value == pytest.approx(1 / 6, abs=1e-9)  # re-solved exactly on the primal


def _radial_run(q0, duration=3.0):
    p = load("paper-fig4")
    start = PlanarArm([0.1] * 4, [1.0] * 4).end_effector(q0) * 1000
    p = p.replace(robot=dataclasses.replace(p.robot, q0=tuple(q0)),
                  trajectory=dataclasses.replace(p.trajectory, start=tuple(start * 0.9),
                                                 end=tuple(start * 0.8), approach=0.5),
                  obstacles=(), simulation=dataclasses.replace(p.simulation, duration=duration))
    return rollout(p)


@pytest.mark.parametrize("q0", [[0.0, 0.0, 0.0, 0.0], [0.0, np.pi, 0.0, 0.0]])
def test_singular_start_pose_runs_to_completion_finite(q0):
    # Fully stretched (Je rank 1) and folded back on itself: the damped pseudo-inverse of the
    # self-motion damping stays bounded and the transpose law never inverts Je.
    traj = _radial_run(q0)
    assert traj.ok and np.all(np.isfinite(np.c_[traj.q, traj.dq, traj.tau, traj.x]))
    assert np.all(np.isinf(traj.J)) and np.all(np.isinf(traj.clearance))  # no obstacles


def test_exactly_stretched_arm_cannot_move_radially_but_a_milliradian_frees_it():
    # The documented limit of a transpose-Jacobian law: at q = 0, Je^T e_x = 0, so a radial
    # target produces no torque at all; 1 mrad off the singularity the arm follows.
    stuck = _radial_run([0.0, 0.0, 0.0, 0.0])
    free = _radial_run([0.0, 1e-3, 0.0, 0.0])
    assert stuck.error[-1] == pytest.approx(80.0, abs=0.5)  # still at 400 mm, target 320 mm
    assert free.error[-1] < 1.0


def test_more_active_obstacles_than_redundancy_still_gives_finite_torques():
    p = load("paper-fig4")
    boxes = []
    for c in [(60.0, 95.0), (200.0, 95.0), (100.0, -45.0), (130.0, -45.0)]:
        x, y = c
        boxes.append({"vertices": [[x, y], [x + 20, y], [x + 20, y + 15], [x, y + 15]]})
    data = {"name": "crowd", "length_unit": "mm",
            "robot": {"lengths": [100.0] * 4, "masses": [1.0] * 4, "q0": list(p.robot.q0)},
            "trajectory": {"start": [282.8, 0.0], "end": [282.8, 85.0], "duration": 1.7},
            "obstacles": boxes, "avoidance": {"metric": "l1", "j_min": 40.0}}
    traj = rollout(from_dict(data))
    assert traj.ok and np.all(np.isfinite(traj.rows()))
    assert traj.active.max() >= 3  # more channels than the r = 2 redundant directions


def test_read_only_output_folder_is_an_input_error(monkeypatch, tmp_path, capsys):
    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    assert main(["run", "paper-fig4", "--csv", str(tmp_path / "out.csv")]) == 2
    assert "csv: cannot write" in capsys.readouterr().err
    assert not (tmp_path / "out.csv").exists()


def test_interrupted_run_keeps_the_good_file_and_names_the_partial_one(monkeypatch, tmp_path,
                                                                      capsys):
    import planner.step as step

    calls = {"n": 0}
    real = step.FusedStep.__call__

    def interrupt(self, *args):
        calls["n"] += 1
        if calls["n"] == 200:
            raise KeyboardInterrupt
        return real(self, *args)

    monkeypatch.setattr(step.FusedStep, "__call__", interrupt)
    good = tmp_path / "out.csv"
    good.write_text("previous good run\n")
    assert main(["run", "paper-fig4", "--csv", str(good)]) == 130
    assert good.read_text() == "previous good run\n"
    partial = tmp_path / "out.partial.csv"
    rows = [line for line in partial.read_text().splitlines() if not line.startswith("#")]
    assert partial.exists() and len(rows) == 1 + 199
    assert "# status: interrupted" in partial.read_text()
    assert "interrupted" in capsys.readouterr().err


def test_an_interrupted_runs_summary_says_so_and_judges_no_tracking_it_never_reached(
        monkeypatch, capsys):
    import planner.step as step

    calls = {"n": 0}
    real = step.FusedStep.__call__

    def interrupt(self, *args):
        calls["n"] += 1
        if calls["n"] == 100:  # t = 0.099 s, inside fig4's approach
            raise KeyboardInterrupt
        return real(self, *args)

    monkeypatch.setattr(step.FusedStep, "__call__", interrupt)
    assert main(["run", "paper-fig4"]) == 130
    out = capsys.readouterr().out
    assert "status    INTERRUPTED: interrupted at t = 0.0990 s" in out
    assert "tracking  not judged: the run ended at t = 0.098 s, within the approach" in out


def test_an_interrupt_during_the_clearance_check_writes_nothing_and_says_why(
        monkeypatch, tmp_path, capsys):
    import planner.rollout as rollout_module

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(rollout_module, "pair_clearance", interrupt)
    assert main(["run", "paper-fig4", "--csv", str(tmp_path / "out.csv")]) == 130
    err = capsys.readouterr().err
    assert "interrupted during the clearance check of 1701 simulated samples" in err
    assert "nothing is kept" in err
    assert list(tmp_path.iterdir()) == []


def test_diverged_run_exits_1_and_writes_a_partial_file(tmp_path, capsys):
    p = tmp_path / "wild.toml"
    text = open(load("paper-fig4").source).read() + "\n[control]\nfrequency = 4000.0\n"
    p.write_text(text)
    assert main(["run", str(p), "--csv", str(tmp_path / "w.csv")]) == 1
    assert "diverged" in capsys.readouterr().err
    assert (tmp_path / "w.partial.csv").exists() and not (tmp_path / "w.csv").exists()


# --------------------------------------------------------------------------- fuzz

BASE = fig4(name="fuzz", simulation={"duration": 0.05})

_LEAVES = st.one_of(st.none(), st.booleans(), st.integers(-5, 5),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=6),
                    st.lists(st.floats(-500, 500), max_size=5),
                    st.sampled_from(["pi/4", "-pi/3.7", "mm", "m", "describing", "l1",
                                     "quintic"]))


def _paths(node, prefix=()):
    if isinstance(node, dict):
        for k, v in node.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


PATHS = list(_paths(BASE))


@st.composite
def mutated_problems(draw):
    data = copy.deepcopy(BASE)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(PATHS))
        node = data
        try:
            for key in path[:-1]:
                node = node[key]
            action = draw(st.sampled_from(["set", "delete", "rename"]))
            if action == "set":
                node[path[-1]] = draw(_LEAVES)
            elif action == "delete":
                del node[path[-1]]
            elif isinstance(node, dict):
                node[str(path[-1]) + "x"] = node.pop(path[-1])
        except (KeyError, IndexError, TypeError):
            pass
    return data


@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(mutated_problems())
def test_fuzzed_problem_files_load_or_fail_with_a_typed_error(data):
    try:
        problem = from_dict(data, source="fuzz.toml")
    except ProblemFileError as exc:
        assert str(exc).startswith("fuzz.toml: ")
        return
    except InputError:
        return
    traj = rollout(problem)  # 50 ms simulated: it must end, and end finite or say why
    assert traj.status in ("completed", "diverged")
    assert np.all(np.isfinite(np.c_[traj.q, traj.dq, traj.tau, traj.x, traj.x_d]))
    if problem.obstacles:
        assert np.all(np.isfinite(traj.J)) and np.all(traj.clearance >= 0)
    else:  # nothing to measure against: +inf, never NaN
        assert np.all(np.isinf(traj.J)) and np.all(np.isinf(traj.clearance))


@settings(max_examples=12, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=mutated_problems())
def test_fuzzed_problem_files_through_the_cli_exit_with_a_code_not_a_traceback(data, tmp_path,
                                                                               capsys):
    path = tmp_path / "fuzz.toml"
    path.write_text(_to_toml(data))
    code = main(["run", str(path), "--json"])
    captured = capsys.readouterr()
    assert code in (0, 1, 2, 3)
    assert "Traceback" not in captured.err and "unexpected error" not in captured.err
    if code == 0:
        assert json.loads(captured.out)["problem"] == data.get("name")


def _to_toml(data, prefix=""):
    """A tiny TOML writer for the fuzz dicts (numbers, strings, booleans, lists, tables)."""
    lines, tables = [], []

    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, float):
            return "nan" if v != v else ("inf" if v == float("inf") else
                                         "-inf" if v == float("-inf") else repr(v))
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    for k, v in data.items():
        if v is None:
            continue
        if isinstance(v, dict):
            tables.append((f"[{prefix}{k}]", v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                tables.append((f"[[{prefix}{k}]]", item))
        elif isinstance(v, list) and any(isinstance(x, dict) or x is None for x in v):
            continue
        else:
            lines.append(f"{json.dumps(str(k))} = {value(v)}")
    out = "\n".join(lines)
    for header, table in tables:
        out += f"\n{header}\n" + _to_toml(table)
    return out + "\n"


def test_problem_checks_do_not_hide_a_collision_at_the_start():
    p = load("paper-fig4")
    arm = PlanarArm([0.1] * 4, [1.0] * 4)
    links = arm.link_vertices(np.array(p.robot.q0))
    assert not any(convex_hulls_intersect(v * 1000, p.obstacles[0].vertices) for v in links)
    assert isinstance(PlannerError("x"), Exception)
