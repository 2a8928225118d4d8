"""planner.step: the fused and compiled engines run the plain path's math."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from planner.errors import InputError, PlannerError
from planner.problem import load
from planner.rollout import build_arm, build_controller, rollout
from planner.step import FusedStep


@pytest.fixture(scope="module")
def plain():
    return rollout(load("paper-fig4"), engine="plain")


def test_fused_engine_gives_the_plain_trajectory(plain):
    fused = rollout(load("paper-fig4"), engine="fused")
    assert np.max(np.abs(fused.q - plain.q)) <= 1e-9
    assert np.max(np.abs(fused.tau - plain.tau)) <= 1e-9
    assert np.array_equal(fused.active, plain.active)


@pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                    reason="no C compiler")
def test_compiled_engine_gives_the_plain_trajectory(plain):
    compiled = rollout(load("paper-fig4"), engine="compiled")
    assert np.max(np.abs(compiled.q - plain.q)) <= 1e-9
    assert np.max(np.abs(compiled.tau - plain.tau)) <= 1e-9


HAVE_CC = shutil.which("cc") is not None or shutil.which("gcc") is not None


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
@pytest.mark.parametrize("name", ["paper-fig4", "five-link-two-obstacles"])
def test_horizon_engine_gives_the_plain_trajectory(name, plain):
    # five-link-two-obstacles renews bases 19 times (measured): blocks end early and resume.
    ref = plain if name == "paper-fig4" else rollout(load(name), engine="plain")
    horizon = rollout(load(name), engine="horizon")
    assert horizon.ok and len(horizon.t) == len(ref.t)
    assert np.max(np.abs(horizon.q - ref.q)) <= 1e-9
    assert np.max(np.abs(horizon.tau - ref.tau)) <= 1e-9
    assert np.array_equal(horizon.active, ref.active)
    np.testing.assert_allclose(horizon.J, ref.J, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(horizon.t, ref.t)


def _fig4_step(block: int = 0) -> tuple[FusedStep, np.ndarray, object]:
    p = load("paper-fig4")
    arm = build_arm(p)
    ctl = build_controller(p, arm)
    return FusedStep(arm, ctl, block=block), np.r_[p.robot.q0, p.robot.dq0], ctl


def test_a_block_of_samples_equals_the_samples_one_by_one():
    step, x0, ctl = _fig4_step(block=8)
    dt = 1e-3
    assert step.run_block(x0, 0, dt, ctl.state) == (0, [])  # no bases yet: nothing to reuse
    out = step(x0, 0.0, dt, ctl.state)  # daqp: the bases are made
    state = out[1].copy()
    x = out[0].copy()
    count, block = step.run_block(x, 1, dt, state)
    assert count == 8
    for j in range(8):
        one = step(x, (1 + j) * dt, dt, state)
        assert np.all(one[6] <= 1.0)
        np.testing.assert_allclose(block[2][j], one[2], rtol=0, atol=1e-12)  # torque
        np.testing.assert_allclose(block[0][j], one[0], rtol=0, atol=1e-12)  # next state
        x, state = one[0].copy(), one[1].copy()


def test_a_block_stops_at_the_first_stale_basis():
    step, x0, ctl = _fig4_step(block=8)
    out = step(x0, 0.0, 1e-3, ctl.state)
    step.workspace.basis[2] = 0.0  # pair 2 loses its basis
    count, _ = step.run_block(out[0].copy(), 1, 1e-3, out[1].copy())
    assert count == 0
    before = step.workspace.stats["daqp"]
    again = step(out[0].copy(), 1e-3, 1e-3, out[1].copy())  # the sample renews it
    assert step.workspace.stats["daqp"] == before + 1 and np.all(again[6] <= 1.0)
    assert step.run_block(again[0].copy(), 2, 1e-3, again[1].copy())[0] == 8


def test_fused_step_certifies_its_lps_and_matches_the_controller(plain):
    p = load("paper-fig4")
    arm = build_arm(p)
    ctl = build_controller(p, arm)
    step = FusedStep(arm, ctl)
    k = 900
    x = np.r_[plain.q[k], plain.dq[k]]
    state = ctl.state.copy()
    out = step(x, plain.t[k], 1e-3, state)
    ctl.state = state
    ref = ctl.step(plain.t[k], plain.q[k], plain.dq[k], 1e-3)
    values, score = out[5], out[6]
    assert np.all(score <= 1.0)  # certified (a failure would send the rollout to ctl.step)
    assert np.allclose(values, ref.clearance.values.ravel(), atol=1e-9)
    assert np.allclose(out[2], ref.torque, atol=1e-9)
    # The fused step shares the controller's workspace (a redo on the plain path must see
    # the same bases), so the plain step above left its bases there too.
    assert step.workspace is ctl.clearance.workspace
    before = dict(step.workspace.stats)
    again = step(x, plain.t[k], 1e-3, state)  # now on the bases the first calls left
    assert step.workspace.stats["vertex"] == before["vertex"] + step.pairs
    assert step.workspace.stats["daqp"] == before["daqp"]
    np.testing.assert_allclose(again[2], out[2], rtol=0, atol=1e-9)


def test_fused_step_refuses_the_distance_metric():
    p = load("five-link-two-obstacles")
    arm = build_arm(p)
    p2 = p.replace(avoidance=type(p.avoidance)(metric="distance", j_min=0.03))
    with pytest.raises(PlannerError, match="distance metric"):
        FusedStep(arm, build_controller(p2, arm))


def test_unknown_engine_is_an_input_error():
    with pytest.raises(InputError, match="engine"):
        rollout(load("paper-fig4"), engine="gpu")


def test_a_failing_daqp_solve_in_the_fused_step_is_redone_exactly(monkeypatch, plain):
    import planner.describing as describing

    real = describing.DescribingWorkspace.solve
    calls = {"n": 0}

    def flaky(self, *args):
        # daqp now runs only where a basis went stale (a few dozen times a rollout): every
        # third of those calls is reported failed.
        calls["n"] += 1
        x, f, flag, info = real(self, *args)
        if calls["n"] % 3 == 0:
            calls["failed"] = calls.get("failed", 0) + 1
            return x, f, -2, info
        return x, f, flag, info

    monkeypatch.setattr(describing.DescribingWorkspace, "solve", flaky)
    traj = rollout(load("paper-fig4"), engine="fused")
    assert calls.get("failed", 0) >= 2
    assert traj.ok and np.max(np.abs(traj.q - plain.q)) <= 1e-9


@pytest.mark.parametrize("engine", ["compiled", "horizon"])
def test_engines_that_compile_say_so_without_a_c_compiler(engine, monkeypatch, tmp_path):
    import shutil

    import planner.rollout as ro

    monkeypatch.setattr(shutil, "which", lambda name: None)  # planner._compile looks it up
    monkeypatch.setenv("PLANNER_CACHE_DIR", str(tmp_path))  # no library of this shape yet
    ro.clear_functions()
    with pytest.raises(PlannerError, match="C compiler"):
        rollout(load("paper-fig4"), engine=engine)


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_blocks_that_keep_ending_early_are_tried_less_and_change_nothing(monkeypatch, plain):
    import planner.step as step

    calls = {"n": 0}
    real = step.FusedStep.run_block

    def early(self, x, k0, dt, state):  # as if every basis went stale after 2 samples
        calls["n"] += 1
        count, out = real(self, x, k0, dt, state)
        return min(count, 2), out

    monkeypatch.setattr(step.FusedStep, "run_block", early)
    traj = rollout(load("paper-fig4"), engine="horizon")
    assert traj.ok and np.max(np.abs(traj.q - plain.q)) <= 1e-9
    assert np.array_equal(traj.active, plain.active)
    # Without the back-off every third sample would start a block (2 accepted + 1 redone).
    assert calls["n"] < len(plain.t) / 20, calls


def test_a_pair_without_a_basis_starts_no_block():
    step, x0, ctl = _fig4_step(block=8)
    out = step(x0, 0.0, 1e-3, ctl.state)
    step.workspace.basis[1] = 0.0
    evaluated = {"n": 0}
    real = step._horizon.__call__

    class Counting:
        args = step._horizon.args

        def __call__(self):
            evaluated["n"] += 1
            return real()

    step._horizon = Counting()
    assert step.run_block(out[0].copy(), 1, 1e-3, out[1].copy()) == (0, [])
    assert evaluated["n"] == 0


def test_the_compiled_cache_is_private_and_a_shared_one_is_refused(monkeypatch, tmp_path):
    import os

    from planner.step import cache_dir

    monkeypatch.setenv("PLANNER_CACHE_DIR", str(tmp_path / "cache"))
    folder = cache_dir()
    assert folder == tmp_path / "cache" and (folder.stat().st_mode & 0o077) == 0
    os.chmod(folder, 0o777)  # world-writable: anyone could plant a library there
    with pytest.raises(PlannerError, match="not private"):
        cache_dir()


def test_a_trajectory_says_which_engine_ran_and_how_long_setting_up_took(plain):
    auto = rollout(load("paper-fig4"))
    assert auto.engine == "fused" and plain.engine == "plain"
    for traj in (auto, plain):
        assert 0.0 < traj.setup_time < traj.wall_time
        s = traj.summary()
        assert (s.engine, s.setup, s.wall) == (traj.engine, traj.setup_time, traj.wall_time)
    p = load("five-link-two-obstacles")
    p = p.replace(avoidance=type(p.avoidance)(metric="distance", j_min=0.03),
                  simulation=type(p.simulation)(duration=0.01))
    assert rollout(p).engine == "plain"  # auto: the distance metric has no fused step


def test_without_a_writable_home_the_cache_falls_back_to_a_private_temporary_folder(
        monkeypatch, tmp_path):
    from pathlib import Path

    from planner.step import cache_dir

    home = tmp_path / "home-without-write"
    real_mkdir = Path.mkdir

    def mkdir(self, *args, **kwargs):
        if str(self).startswith(str(home)):
            raise PermissionError(13, "Permission denied", str(self))
        return real_mkdir(self, *args, **kwargs)

    monkeypatch.setattr(Path, "mkdir", mkdir)
    monkeypatch.delenv("PLANNER_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(home))
    folder = cache_dir()
    assert folder.is_dir() and (folder.stat().st_mode & 0o077) == 0
    assert not str(folder).startswith(str(home))
    monkeypatch.setenv("PLANNER_CACHE_DIR", str(home / "mine"))  # an explicit choice: an error
    with pytest.raises(PlannerError, match="PLANNER_CACHE_DIR"):
        cache_dir()


@pytest.mark.parametrize("compiled", [False, pytest.param(True, marks=pytest.mark.skipif(
    not HAVE_CC, reason="no C compiler"))])
def test_the_fused_controller_gives_the_controllers_torques(compiled, plain):
    from planner.step import FusedController

    p = load("paper-fig4")
    arm = build_arm(p)
    reference, fused = build_controller(p, arm), FusedController(arm, build_controller(p, arm),
                                                                 compiled=compiled)
    dt = 1.0 / p.control.rate_hz
    worst = 0.0
    for k in range(0, len(plain.t), 3):  # measured states, every third sample: not a rollout
        t, q, qd = plain.t[k], plain.q[k], plain.dq[k]
        tau = fused.step(t, q, qd, dt)
        worst = max(worst, float(np.max(np.abs(tau - reference.step(t, q, qd, dt).torque))))
    assert worst <= 1e-9
    np.testing.assert_allclose(fused.state, reference.state, rtol=0, atol=1e-9)
    assert fused._step.workspace.stats["vertex"] > 0.9 * sum(fused._step.workspace.stats.values())


def test_a_horizon_needs_the_plant():
    p = load("paper-fig4")
    arm = build_arm(p)
    with pytest.raises(PlannerError, match="needs the plant"):
        FusedStep(arm, build_controller(p, arm), block=8, plant=False)


@pytest.mark.parametrize(("q", "qd"), [([0.1, 0.2, 0.3], [0.0] * 4), ([0.1] * 4, [np.nan] * 4)])
def test_the_fused_controller_names_bad_measurements(q, qd):
    from planner.step import FusedController

    p = load("paper-fig4")
    arm = build_arm(p)
    fused = FusedController(arm, build_controller(p, arm))
    with pytest.raises(InputError, match="q, qd"):
        fused.step(0.0, q, qd, 1e-3)


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_a_compiled_problem_is_loaded_from_the_cache_without_building_anything(
        monkeypatch, tmp_path, plain):
    import planner.rollout as ro
    import planner.step as step

    monkeypatch.setenv("PLANNER_CACHE_DIR", str(tmp_path))
    ro.clear_functions()
    first = rollout(load("paper-fig4"), engine="compiled")  # compiles into tmp_path
    assert len(list(tmp_path.glob("step_k*.so"))) == 1

    def no_build(*args, **kwargs):
        raise AssertionError("built although the library was cached")

    monkeypatch.setattr(step.FusedStep, "_build", no_build)
    ro.clear_functions()  # as a new process would start
    again = rollout(load("paper-fig4"), engine="compiled")
    ro.clear_functions()
    assert np.array_equal(again.q, first.q) and np.max(np.abs(again.q - plain.q)) <= 1e-9
    assert again.setup_time < first.setup_time


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_one_compiled_library_serves_every_scene_of_a_shape(monkeypatch, tmp_path):
    # Issue 12: the scene's numbers are inputs of the compiled Functions, so a second scene
    # of the shape compiles nothing, in this process or the next, and is still its own run.
    import planner.rollout as ro
    import planner.step as step
    from tests.test_parameters import _changed_scene

    monkeypatch.setenv("PLANNER_CACHE_DIR", str(tmp_path))
    first, other = load("paper-fig4"), _changed_scene()
    ro.clear_functions()
    a = rollout(first, engine="compiled")

    def no_build(*args, **kwargs):
        raise AssertionError("built although a library of this shape exists")

    monkeypatch.setattr(step.FusedStep, "_build", no_build)
    b = rollout(other, engine="compiled")
    ro.clear_functions()  # as a new process would start
    c = rollout(other, engine="compiled")
    ro.clear_functions()
    monkeypatch.undo()
    assert (a.functions, b.functions, c.functions) == ("built", "reused", "loaded")
    assert len(list(tmp_path.glob("step_k*.so"))) == 1
    plain = rollout(other, engine="plain")
    ro.clear_functions()
    assert np.max(np.abs(b.q - plain.q)) <= 1e-9 and np.array_equal(b.q, c.q)


def test_the_compiled_cache_keeps_the_newest_libraries(tmp_path, monkeypatch):
    import os

    import planner._compile as compile_  # planner.step's cache machinery lives there

    monkeypatch.setattr(compile_, "_CACHE_FILES", 3)
    for i in range(6):
        f = tmp_path / f"step_{i}.so"
        f.write_bytes(b"x")
        os.utime(f, (1000 + i, 1000 + i))
    compile_._evict(tmp_path, keep=tmp_path / "step_0.so")  # the one just made stays
    assert sorted(f.name for f in tmp_path.glob("*.so")) == ["step_0.so", "step_3.so",
                                                            "step_4.so", "step_5.so"]


def test_the_test_session_compiles_into_its_own_folder_not_the_users_cache():
    # tests/conftest.py: the compiled libraries of a test run never land in ~/.cache/planner
    import os
    from pathlib import Path

    from planner.step import cache_dir

    folder = cache_dir()
    assert folder.name == "planner-compiled" and "pytest-" in str(folder)
    user = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "planner"
    assert user not in folder.parents and folder != user / "compiled"


# --------------------------------------------------------------------------- one trajectory


def _random_problem(seed: int, metric: str, links=(3, 5)):
    from scenes import random_scene

    from planner.problem import from_dict

    return from_dict(random_scene(seed, metric=metric, links=links, duration=(1.0, 1.4)))


@pytest.mark.parametrize(("seed", "metric"), [(s, ("l1", "describing")[s % 2])
                                              for s in range(10, 14)])
def test_the_fused_engine_gives_the_plain_trajectory_on_random_scenes(seed, metric):
    # Scenes nobody tuned for, some of them forcing the arm to give way or to touch: the
    # engines parted there by up to 0.32 rad before (a cold workspace for the redo, noise
    # normalised into a direction at contact, degenerate multipliers at J = 0).
    problem = _random_problem(seed, metric)
    plain, fused = rollout(problem, engine="plain"), rollout(problem, engine="fused")
    assert plain.ok and fused.ok and len(plain.t) == len(fused.t)
    assert np.max(np.abs(fused.q - plain.q)) <= 1e-9
    assert np.max(np.abs(fused.tau - plain.tau)) <= 1e-9
    np.testing.assert_array_equal(fused.yielding > 0, plain.yielding > 0)


BASE_OBSTACLE = {  # the kind of scene: 3 links in mm, the paper's J, a block by link 2
    "name": "base-obstacle", "length_unit": "mm",
    "robot": {"lengths": [120.0, 100.0, 80.0], "masses": [1.0, 1.0, 1.0],
              "q0": ["pi/3", "-pi/2", "-pi/4"]},
    "trajectory": {"start": [167.308, -23.351], "end": [167.308, -123.351], "duration": 2.0},
    "obstacles": [{"vertices": [[75.0, 40.0], [110.0, 40.0], [110.0, 70.0], [75.0, 70.0]]}],
    "avoidance": {"metric": "describing", "j_min": 0.05},
}


@pytest.mark.parametrize("law", ["nullspace", "paper"])
def test_an_obstacle_by_the_base_is_one_trajectory_in_both_engines(law):
    # With eq. 12 the arm is pressed into the block (the paper's J cannot see it coming) and
    # the LP is degenerate for most of a second: the engines then agree to the sample as long
    # as the contact lasts, and the closed loop, unstable in the block, amplifies rounding
    # afterwards; the default law keeps the arm out and the engines bit for bit equal.
    import copy

    from planner.problem import from_dict

    scene = copy.deepcopy(BASE_OBSTACLE)
    scene["avoidance"]["law"] = law
    problem = from_dict(scene)
    plain, fused = rollout(problem, engine="plain"), rollout(problem, engine="fused")
    diff = np.max(np.abs(fused.q - plain.q), axis=1)
    if law == "nullspace":
        assert not plain.collided and diff.max() <= 1e-9
    else:
        contact = np.flatnonzero(plain.clearance <= 0)[0]
        assert plain.collided and diff[: contact + 300].max() <= 1e-9
        assert diff.max() < 0.05  # rad: was 0.32 (issue 13) to 1.3 here, before the fixes


def test_the_readmes_robot_loop_snippet_runs_as_written():
    """The README's FusedController example, executed as it stands (it once lacked an
    import): a torque per joint, finite."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = text.split("On a robot, the controller runs without the simulated plant")[1]
    code = block.split("```python", 1)[1].split("```", 1)[0]
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)
    tau = np.asarray(scope["tau"])
    assert tau.shape == (4,) and np.all(np.isfinite(tau))


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_compiled_fmax_and_fmin_are_c99s_to_the_bit_nan_and_signed_zeros_included():
    # planner._compile.inline_helpers writes CasADi's fmax / fmin out so that gcc inlines
    # them; the compiled code must still take the maxima it took when it called the C
    # library's fmax / fmin. (CasADi's VM differs from both on equal zeros of either sign:
    # it returns x, C's glibc y; it was so before, and no answer turns on a zero's sign.)
    import ctypes
    import ctypes.util

    import casadi as ca

    from planner._compile import compile_functions, inline_helpers

    libm = ctypes.CDLL(ctypes.util.find_library("m"))
    for fn in (libm.fmax, libm.fmin):
        fn.restype, fn.argtypes = ctypes.c_double, [ctypes.c_double, ctypes.c_double]
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    f = ca.Function("minmax_bits", [x, y], [ca.fmax(x, y), ca.fmin(x, y)])
    gen = ca.CodeGenerator("minmax_bits.c", {"with_header": False})
    gen.add(f)
    source = inline_helpers(gen.dump())
    assert "return fmax(" not in source and "static inline casadi_real casadi_fmax" in source
    (compiled,) = compile_functions([f])
    special = [np.nan, -0.0, 0.0, -1.5, 2.0, np.inf, -np.inf]
    for a in special:
        for b in special:
            got = [float(v) for v in compiled(a, b)]
            for u, v in zip(got, (libm.fmax(a, b), libm.fmin(a, b)), strict=True):
                assert (np.isnan(u) and np.isnan(v)) or (
                    u == v and np.signbit(u) == np.signbit(v)), (a, b, u, v)
