"""planner.rollout for spatial arms: the bundled Panda scenes end to end.

Acceptance (issue 11), with the defaults: with avoidance, collision-free against the URDF's
collision meshes (planner.verdict: coal through Pinocchio, certified; never the controller's
convex sets or its J), self-collision-free, inside the joint limits, the end effector's RMS
tracking error after the approach below 1 mm; without avoidance, each scene collides. The
engines give the plain path's trajectory; the CSV carries the 3D columns; the plant saturates
at the URDF's efforts and a joint leaving its limits is a failure of the run.

The scenes run with the fused engine (no compiler needed; the plain path is 2-3x slower): one
run per scene and avoidance setting, cached for the module.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import shutil

import numpy as np
import pytest

pytest.importorskip("pinocchio", reason='the 3D stack: pip install "planner[spatial]"')

from planner.cli import main
from planner.problem import bundled_problems, from_dict, load
from planner.rollout import rollout, write_csv

PANDA = list(bundled_problems(spatial=True))
HAVE_CC = shutil.which("cc") is not None or shutil.which("gcc") is not None


@functools.cache
def run(name: str, avoid: bool):
    return rollout(load(name), avoidance=avoid, engine="fused")


def test_three_panda_scenes_are_bundled():
    assert {"panda-shelf", "panda-pillar", "panda-crossing"} <= set(PANDA)
    assert any(any(v != 0.0 for v in o.velocity) for o in load("panda-crossing").obstacles)


@pytest.mark.parametrize("name", PANDA)
def test_with_avoidance_the_panda_is_collision_free_inside_its_limits_and_on_its_line(name):
    traj = run(name, True)
    s = traj.summary()
    assert traj.ok and s.engine == "fused"
    assert not s.collided and s.min_clearance > 0.0  # the meshes, certified
    assert s.min_self_clearance > 0.0 and np.all(traj.self_clearance > 0.0)
    assert not s.left_limits and s.min_joint_margin > 0.0
    assert s.settle == traj.problem.trajectory.approach  # errors after the approach
    assert s.rms_error < 1e-3, f"RMS {s.rms_error * 1e3:.3f} mm"
    assert traj.saturated.shape == traj.t.shape  # counted every sample (0 here: below effort)
    assert not s.failed
    # The joints stay below the URDF's velocity limits (the law brakes above 0.9 of them).
    assert s.max_speed_ratio < 1.0, f"{s.fastest_joint} at {s.max_speed_ratio:.3f}"


def test_the_summary_reports_the_fastest_joint_against_its_urdf_velocity_limit():
    traj = run("panda-crossing", True)
    s = traj.summary()
    velocity = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])  # the Panda URDF's
    ratio = np.abs(traj.dq) / velocity
    j = int(np.argmax(ratio.max(axis=0)))
    assert s.max_speed_ratio == pytest.approx(ratio.max(), rel=1e-12)
    assert s.fastest_joint == f"panda_joint{j + 1}"
    assert s.max_speed_ratio > 0.5  # the crossing box makes the arm move fast


def test_under_the_shelf_the_wrist_torques_do_not_jump_from_sample_to_sample():
    # The self-motion brake's torque jumps with every basis change of a pair's LP; unfiltered,
    # panda_joint5 jumped by up to 5.5 N m a sample here (its effort is 12 N m) and the wrist
    # torques alternated by 0.2-0.7 N m RMS (second differences); filtered at 1 / w: 0.76 N m
    # at most and 0.007-0.022 N m.
    tau = run("panda-shelf", True).tau[:, 4:]
    jumps = np.abs(np.diff(tau, axis=0)).max(axis=0)
    alternation = np.sqrt(np.mean(np.diff(tau - tau.mean(axis=0), 2, axis=0) ** 2, axis=0))
    assert np.all(jumps < 1.0), f"largest change a sample {np.round(jumps, 2)} N m"
    assert np.all(alternation < 0.05), f"second differences {np.round(alternation, 3)} N m RMS"


@pytest.mark.parametrize("name", PANDA)
def test_without_avoidance_each_panda_scene_collides(name):
    traj = run(name, False)
    s = traj.summary()
    assert s.collided and s.min_clearance < 0.0
    (first, *_) = s.contacts
    assert first.obstacle in {o.name for o in traj.problem.obstacles}
    assert traj.problem.avoidance.enabled is False


def _short(name: str, duration: float):
    p = load(name)
    return p.replace(simulation=dataclasses.replace(p.simulation, duration=duration))


def test_the_fused_engine_gives_the_plain_trajectory_on_the_panda():
    # Past the approach, while the pillar is within the channels' reach: their forces matter.
    p = _short("panda-pillar", 2.9)
    plain, fused = rollout(p, engine="plain"), rollout(p, engine="fused")
    assert plain.ok and fused.ok and np.max(plain.active) > 0
    assert np.max(np.abs(fused.q - plain.q)) <= 1e-9
    assert np.max(np.abs(fused.tau - plain.tau)) <= 1e-8 * np.max(np.abs(plain.tau))
    np.testing.assert_allclose(fused.J, plain.J, rtol=1e-9, atol=1e-12)
    assert np.array_equal(fused.active, plain.active)


def test_pairs_beyond_the_laws_reach_are_not_solved_and_change_no_torque(monkeypatch):
    # The reach (12 J_min) skips about 60 % of the pillar scene's pair-samples; with it
    # switched off every pair is solved every sample, and the torques are the same to the
    # last bit, channels active.
    from planner.control import AvoidancePolicy

    p = _short("panda-pillar", 2.9)
    reached = rollout(p, engine="plain")
    monkeypatch.setattr(AvoidancePolicy, "reach", property(lambda self: np.inf))
    every = rollout(p, engine="plain")
    assert reached.ok and every.ok and np.max(every.active) > 0
    assert np.array_equal(reached.q, every.q) and np.array_equal(reached.tau, every.tau)
    reach = 12 * p.avoidance.j_min
    near = every.J < reach
    assert near.any()
    np.testing.assert_array_equal(reached.J[near], every.J[near])  # exact below the reach
    assert np.all(reached.J[~near] <= every.J[~near] + 1e-12)  # a lower bound beyond it


def test_a_pair_beyond_reach_reads_as_its_bound_in_every_engine():
    from planner.control import axis_bounds
    from planner.rollout import build_arm, build_controller
    from planner.step import FusedController

    p = load("panda-crossing")
    arm = build_arm(p)
    ctl = build_controller(p, arm)
    clr = ctl.clearance
    assert clr.reach == pytest.approx(12 * p.avoidance.j_min)
    fused = FusedController(arm, build_controller(p, arm))
    q, qd = np.asarray(p.robot.q0, float), np.zeros(arm.n)
    for k in range(3):  # the first sample makes the bases, the next re-solve on them
        fused.step(k * 1e-3, q, qd, 1e-3)
    assert fused._step.accepted
    vertices = ctl.kinematics(q, qd).vertices / clr.scale
    values, _, _, located, _, _ = clr(vertices * clr.scale, 2e-3).flat()
    links, obstacles = vertices[list(clr.bodies)], clr.obstacles_at(2e-3)
    a, b = np.array(clr.self_pairs).T
    bounds = np.concatenate([axis_bounds(np.repeat(links, len(obstacles), axis=0),
                                         np.tile(obstacles, (len(links), 1, 1))),
                             axis_bounds(vertices[a], vertices[b])])
    far = bounds >= clr.reach
    assert 10 < far.sum() < len(values)  # many pairs are far at the start, not all
    assert not located[far].any() and np.array_equal(values[far], bounds[far])
    assert np.all(values[~far] >= bounds[~far] - 1e-12)
    lp = fused._step._lp.results
    np.testing.assert_allclose(lp[1], values, rtol=1e-12, atol=1e-12)
    assert np.array_equal(lp[5] > 0.5, located)


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_the_horizon_engine_gives_the_fused_trajectory_on_the_panda():
    # The crossing box's 10 body pairs only (no self pairs: the same code, a third of the C
    # code to compile, which is most of this test's time).
    p = _short("panda-crossing", 3.4)
    p = p.replace(avoidance=dataclasses.replace(p.avoidance, self_collision=False))
    fused, horizon = run_short(p, "fused"), run_short(p, "horizon")
    assert horizon.engine == "horizon" and horizon.ok
    assert np.max(np.abs(horizon.q - fused.q)) <= 1e-9
    assert np.max(np.abs(horizon.tau - fused.tau)) <= 1e-8 * np.max(np.abs(fused.tau))
    assert np.array_equal(horizon.active, fused.active)


def run_short(p, engine):
    return rollout(p, engine=engine)


def test_the_csv_of_a_spatial_run_has_3d_columns_and_the_verdict(tmp_path):
    traj = run("panda-shelf", True)
    path = write_csv(traj, tmp_path / "shelf.csv")
    with open(path, newline="", encoding="utf-8") as fh:
        lines = [line for line in fh if not line.startswith("#")]
    rows = list(csv.reader(lines))
    n = 7
    expected = (["t"] + [f"q{i}" for i in range(1, n + 1)] + [f"dq{i}" for i in range(1, n + 1)]
                + [f"tau{i}" for i in range(1, n + 1)]
                + ["x", "y", "z", "x_d", "y_d", "z_d", "J", "clearance", "self_clearance",
                   "joint_margin", "saturated", "yielding", "active"])
    assert rows[0] == expected and len(rows) == traj.t.size + 1
    k = len(rows) // 2
    row = dict(zip(rows[0], rows[k], strict=True))
    assert float(row["z"]) == pytest.approx(traj.x[k - 1, 2], abs=1e-9)
    assert float(row["joint_margin"]) == pytest.approx(traj.joint_margin[k - 1], abs=1e-9)
    header = "".join(line for line in open(path, encoding="utf-8") if line.startswith("#"))
    assert "self_clearance m" in header and "joint_margin rad" in header
    assert "collision meshes" in header


def _pushy(**control):
    """A Panda told to reach out of what its elbow allows (0.85 m ahead: the elbow would have
    to straighten past its limit, q4 <= -0.07 rad): the tracking pushes hard."""
    return from_dict({
        "name": "panda-reach",
        "robot": {"model": "panda", "q0": [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]},
        "trajectory": {"start": [0.474, 0.0, 0.516], "end": [0.85, 0.0, 0.45],
                       "duration": 1.0, "profile": "quintic"},
        "avoidance": {"enabled": False},
        "simulation": {"duration": 1.3}, "control": control})


@functools.cache
def pushy(limits: bool):
    base = _pushy()
    if not limits:
        base = base.replace(joint_limits=dataclasses.replace(base.joint_limits, enabled=False))
    return rollout(base, engine="fused")


def test_torques_saturate_at_the_urdf_efforts_and_are_counted():
    traj = pushy(True)
    effort = np.array([87.0, 87, 87, 87, 12, 12, 12])
    counted = np.count_nonzero(np.abs(traj.tau) > effort, axis=1)
    assert np.array_equal(traj.saturated, counted) and counted.any()
    assert traj.summary().saturated == np.count_nonzero(counted)


def test_the_joint_limit_channels_keep_the_elbow_inside_its_range():
    kept, free = pushy(True), pushy(False)
    elbow = 3  # panda_joint4, upper limit -0.0698 rad
    assert free.left_limits and free.summary().failed
    assert np.max(free.q[:, elbow]) > -0.0698  # past its upper limit
    assert not kept.left_limits and kept.summary().min_joint_margin > 0.0
    assert np.max(kept.q[:, elbow]) < -0.0698


def test_the_cli_runs_a_panda_scene_and_fails_on_a_left_joint_limit(tmp_path, capsys):
    out = tmp_path / "shelf.png"
    assert main(["run", "panda-shelf", "--plot", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "self      min" in text and "limits    inside every joint limit" in text
    assert "of its URDF velocity limit (panda_joint" in text
    assert out.exists() and out.stat().st_size > 10_000
    scene = tmp_path / "reach.toml"
    scene.write_text("""name = "reach"
[robot]
model = "panda"
q0 = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]
[trajectory]
start = [0.474, 0.0, 0.516]
end = [0.85, 0.0, 0.45]
duration = 1.0
profile = "quintic"
[avoidance]
enabled = false
[joint_limits]
enabled = false
[simulation]
duration = 1.3
""")
    assert main(["run", str(scene), "--fail-on-collision", "--quiet"]) == 3
    assert "left its limits" in capsys.readouterr().err


# --------------------------------------------------------------------------- light joints


def _free_run(model: str, q0: list[float], duration: float = 0.2):
    """The named arm following a 10 cm line from q0's hand position along y, no obstacles."""
    from planner.robots import named_arm

    x0 = named_arm(model).end_effector(q0)
    return rollout(from_dict({
        "name": f"{model}-free", "robot": {"model": model, "q0": q0},
        "trajectory": {"start": x0.tolist(), "end": (x0 + [0.0, 0.1, 0.0]).tolist(),
                       "duration": 1.0, "profile": "quintic"},
        "avoidance": {"enabled": False, "self_collision": False},
        "simulation": {"duration": duration}}),
        engine="plain")


def _control_rate_content(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per joint: the share of the torque's power above 250 Hz (half the Nyquist frequency
    of a 1 kHz loop) and the share of samples where its slope changes sign. A smooth torque
    changes slope only at its extrema (~1% of samples); one alternating at the control rate,
    at every sample."""
    x = tau - tau.mean(axis=0)
    power = np.abs(np.fft.rfft(x, axis=0)) ** 2
    high = np.fft.rfftfreq(tau.shape[0], 1e-3) > 250.0
    d = np.diff(tau, axis=0)
    return (power[high].sum(axis=0) / power.sum(axis=0),
            np.mean(np.sign(d[1:]) != np.sign(d[:-1]), axis=0))


@pytest.mark.parametrize(("model", "q0"), [
    # The xArm7's last joint: effective inertia 1.3e-4 kg m^2, the typical link's self-motion
    # damping B took B dt / I = 3.0 (it spun at +-90 rad/s, the torque alternating each sample).
    ("xarm7", [0.0, -0.3, 0.0, 0.6, 0.0, 0.9, 0.0]),
    # The Kinova Jaco with its wrist almost straight (axes 4 and 6 within 2.4 degrees): each of
    # the two joints alone moves 5x less inertia than H_jj says (B dt / I = 2.4 and 3.1); a
    # cap sized on H_jj left them spinning at 150 rad/s.
    ("kinova", [0.0, 3.0, 1.5, 0.0, 3.1, 0.0]),
])
def test_a_light_joint_does_not_oscillate_at_the_control_rate_without_obstacles(model, q0):
    traj = _free_run(model, q0)
    high, flips = _control_rate_content(traj.tau)
    assert traj.ok and traj.summary().saturated == 0
    assert np.all(high < 0.1), f"torque power above 250 Hz: {np.round(high, 3)}"
    assert np.all(flips < 0.1), f"slope sign changes a sample: {np.round(flips, 3)}"
    assert np.max(np.abs(traj.dq)) < 3.0  # rad/s: a 10 cm line, no joint spinning


# A user's UR5 scene (example-robot-data's URDF and SRDF): the hand slides along -y past a lid
# and a post and gives way from ~1.35 s to the end, held up to 70 mm off its line.
UR5_GIVING_WAY = {
    "name": "ur5-lid-post", "length_unit": "m",
    "robot": {"model": "ur5", "tip": "tool0", "q0": [0.0, -1.2, 1.5, -1.9, -1.57, 0.0]},
    "trajectory": {"start": [0.60, 0.10, 0.30], "end": [0.45, -0.30, 0.30], "duration": 2.0,
                   "profile": "quintic", "approach": 0.5},
    "obstacles": [{"name": "lid", "centre": [0.22, -0.17, 0.53], "size": [0.10, 0.10, 0.08]},
                  {"name": "post", "centre": [0.30, -0.42, 0.30], "size": [0.06, 0.06, 0.60]}],
    "avoidance": {"j_min": 0.03},
    "simulation": {"duration": 3.0},
}


def test_the_torques_do_not_ring_while_the_hand_gives_way():
    # The relief takes the yield weight sigma_p of the tracking's push (~250 N m here) out;
    # with sigma_p read from the depth alone that is a spring of ~110 N m per mm of J, and the
    # arm rang at ~36 Hz: the median change of the command in one sample was 1.9 and 2.0 N m
    # on the shoulder lift and elbow (1.3 % of their 150 N m effort). Reading the depth lead
    # = tau / 10 ahead damps it: 0.05 and 0.02 N m. A torque held against an obstacle while the
    # hand creeps changes little between samples; the l1 direction's basis changes (1-3 a
    # pair, steps by construction) do not move a median.
    traj = rollout(from_dict(UR5_GIVING_WAY), engine="fused")
    s = traj.summary()
    assert traj.ok and not s.collided and not s.left_limits
    assert s.gave_way > 1.0, "the scene no longer gives way: it tests nothing"
    giving = traj.yielding > 0.0
    window = giving[1:] & giving[:-1]
    change = np.abs(np.diff(traj.tau, axis=0))[window]
    effort = np.array([150.0, 150.0, 150.0, 28.0, 28.0, 28.0])  # the UR5 URDF's
    share = np.median(change, axis=0) / effort
    assert np.all(share < 0.005), f"median change a sample / effort {np.round(share, 5)}"
