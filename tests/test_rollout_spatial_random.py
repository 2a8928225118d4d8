"""planner.rollout on random spatial scenes nobody tuned the defaults for (issue 11, item 7).

tests/scenes.py's :func:`random_panda_scene` writes a scene as a new user would from the
README (the defaults; j_min = 3 cm, as the README suggests): a random line in front of the
Panda, and 1-2 boxes of random sizes, some moving, put where the elbow, forearm or wrist
passes when the arm follows the line without obstacles, so that avoidance is needed. On the
first seeds (not chosen: ``PLANNER_SCENE_SEED`` shifts them), with avoidance: collision-free
against the URDF's collision meshes (planner.verdict: coal, certified; never the controller's
convex sets or its measure), self-collision-free, inside the joint limits, and, where the law
did not give way, tracking within 1 mm of the same arm's run without the boxes; without
avoidance: a collision (the boxes matter). Each Panda run costs 2-4 s of CPU here. Then the
same avoidance checks on scenes of two other arms (xArm7, UR5: :func:`random_arm_scene`).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

pytest.importorskip("pinocchio", reason='the 3D stack: pip install "planner[spatial]"')

from scenes import random_arm_scene, random_panda_scene, scene_seeds

from planner.problem import from_dict
from planner.rollout import rollout

SEEDS = scene_seeds(3)
# Findings on the first seeds (measured, not loosened; strict: a fix shows as XPASS).
SATURATION = ("seed 0: a box rising at 5 cm/s into panda_link4 while a second one descends; "
              "the floor's command passes the joints' efforts for 560 samples and the arm is "
              "lost: 37.5 mm into a box, 0.61 rad past a joint limit (fused; before the yield "
              "weight's lead 9.3 mm and 0.93 rad, fused and plain alike). "
              "The outcome turns on small changes of the law (a stronger speed clip: 0.32 mm "
              "clear and inside the limits with the fused engine, 0.48 mm into the box with the "
              "plain one), so the mark is not strict. Before the speed clip: 11.1 mm clear but "
              "0.26 rad past a limit; before anti-windup and the brake: 84 mm into a box")
KNOWN = {0: SATURATION}
CHAOTIC = {0}  # passes or fails by small changes (SATURATION): not strict, the finding named
# Seed 1: the law gives way from 2.63 to 2.89 s (a box at the forearm); 0.33 s after it stopped
# giving way, with no channel active, the hand is still ~3 mm off its line (free run: 0.30 mm at
# most): the return to the line after giving way is slower than the window.
RECOVERY = ("seed 1: 3.41 mm at 3.22 s, 0.33 s after the law stopped giving way (no channel "
            "active), against 0.30 mm without the boxes")
# Seed 0: where a run of it ended collision-free (the stronger clip), its hand was 128 mm off.
KNOWN_TRACKING = {0: SATURATION, 1: RECOVERY}


def seeds(*checks: str):
    """SEEDS with the known findings of ``checks`` ("avoid", "track") marked xfail (strict but
    for a chaotic run)."""
    known = {**(KNOWN if "avoid" in checks else {}),
             **(KNOWN_TRACKING if "track" in checks else {})}
    return [pytest.param(s, marks=pytest.mark.xfail(strict=s not in CHAOTIC, reason=known[s]))
            if s in known else s for s in SEEDS]
TRACKING = 1e-3  # m: the bound on the extra tracking error the avoidance may cause


@functools.cache
def drawn(seed: int):
    return random_panda_scene(seed)


@functools.cache
def run(seed: int, avoid: bool):
    problem = from_dict(drawn(seed)[0])
    return rollout(problem if avoid else problem.with_avoidance(False), engine="fused")


@pytest.mark.parametrize("seed", SEEDS)
def test_without_avoidance_the_arm_sweeps_through_a_random_box(seed):
    s = run(seed, False).summary()
    assert s.collided and s.min_clearance < 0.0, f"min clearance {s.min_clearance * 1e3:.1f} mm"


@pytest.mark.parametrize("seed", seeds("avoid"))
def test_with_avoidance_a_random_panda_scene_is_collision_free_inside_its_limits(seed):
    traj = run(seed, True)
    s = traj.summary()
    assert traj.ok and s.status == "completed"
    assert drawn(seed)[0]["avoidance"] == {"j_min": 0.03}  # the defaults, as the README says
    assert not s.collided and s.min_clearance > 0.0, f"{s.min_clearance * 1e3:.1f} mm"
    assert s.min_self_clearance > 0.0
    assert not s.left_limits and s.min_joint_margin > 0.0


@pytest.mark.parametrize("seed", seeds("track"))
def test_where_the_law_did_not_give_way_the_tracking_stays_within_1_mm_of_the_free_run(seed):
    # As for the planar random scenes: after the approach and away from where the law gave
    # way (0.3 s either side), the hand follows its line as well as the same arm does with no
    # obstacle, to 1 mm (the redundancy did the work).
    traj, free = run(seed, True), drawn(seed)[1]
    if traj.summary().failed:
        # A run that collided or left its limits is the avoidance test's finding; the tracking
        # of a lost arm is not judged.
        pytest.xfail(f"seed {seed}: the run failed (see the avoidance test)")
    settle = traj.problem.trajectory.approach
    gave = traj.yielding > 0
    rate = round(1.0 / float(traj.t[1] - traj.t[0]))
    near = np.convolve(gave, np.ones(2 * round(0.3 * rate) + 1), mode="same") > 0
    keep = (traj.t >= settle) & ~near
    if not keep.any():
        pytest.skip("gave way throughout")
    ours = float(np.max(traj.error[keep]))
    alone = float(np.max(free.error[free.t >= settle]))
    assert ours <= alone + TRACKING, (
        f"max error {ours * 1e3:.2f} mm away from giving way vs {alone * 1e3:.2f} mm "
        "without the boxes")


# --------------------------------------------------------------------------- other arms

# Other named arms from a pose of their own (tests/scenes.py random_arm_scene): the same
# checks of avoidance; tracking is not judged (a 6-joint arm has less redundancy to give).
OTHER_ARMS = {"xarm7": [0.0, -0.3, 0.0, 0.6, 0.0, 0.9, 0.0],
              "ur5": [0.0, -1.2, 1.5, -1.9, -1.57, 0.0]}
OTHER = [(m, s) for m in OTHER_ARMS for s in scene_seeds(2 if m == "xarm7" else 1)]


@functools.cache
def drawn_other(model: str, seed: int):
    return random_arm_scene(seed, model, OTHER_ARMS[model])


@pytest.mark.parametrize(("model", "seed"), OTHER)
def test_without_avoidance_another_arm_sweeps_through_a_random_box(model, seed):
    problem = from_dict(drawn_other(model, seed)[0])
    s = rollout(problem.with_avoidance(False), engine="fused").summary()
    assert s.collided and s.min_clearance < 0.0, f"{s.min_clearance * 1e3:.1f} mm"


@pytest.mark.parametrize(("model", "seed"), OTHER)
def test_with_avoidance_another_arms_random_scene_is_collision_free_inside_its_limits(model,
                                                                                      seed):
    traj = rollout(from_dict(drawn_other(model, seed)[0]), engine="fused")
    s = traj.summary()
    assert traj.ok and s.status == "completed"
    assert not s.collided and s.min_clearance > 0.0, f"{s.min_clearance * 1e3:.1f} mm"
    assert s.min_self_clearance > 0.0
    assert not s.left_limits and s.min_joint_margin > 0.0
