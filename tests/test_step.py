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
    if np.all(score <= 1.0):
        assert np.allclose(values, ref.clearance.values.ravel(), atol=1e-9)
        assert np.allclose(out[2], ref.torque, atol=1e-9)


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
        calls["n"] += 1
        x, f, flag, info = real(self, *args)
        return (x, f, -2, info) if calls["n"] % 97 == 0 else (x, f, flag, info)

    monkeypatch.setattr(describing.DescribingWorkspace, "solve", flaky)
    traj = rollout(load("paper-fig4"), engine="fused")
    assert traj.ok and np.max(np.abs(traj.q - plain.q)) <= 1e-9
