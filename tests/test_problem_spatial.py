"""planner.problem for spatial arms: problem files in 3D (a named robot or a URDF), their
validation (errors naming file and key) and the start checks."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pinocchio", reason='the 3D stack: pip install "planner[spatial]"')

from scenes import edited

from planner.errors import ProblemFileError
from planner.problem import SpatialRobotSpec, build_arm, from_dict
from planner.robots import SpatialArm
from planner.robots.catalog import example_robot_data

Q0 = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]
BASE = {
    "name": "panda-test",
    "robot": {"model": "panda", "q0": Q0},
    "trajectory": {"start": [0.45, -0.2, 0.45], "end": [0.45, 0.2, 0.45], "duration": 2.0,
                   "profile": "quintic", "approach": 1.0},
    "obstacles": [{"name": "box", "centre": [0.5, 0.45, 0.2], "size": [0.1, 0.1, 0.2]}],
    "avoidance": {"j_min": 0.03},
}


def variant(path: str, value=None, *, delete: bool = False) -> dict:
    return edited(BASE, path, value, delete=delete)


def fails(data: dict, key: str, words: str) -> None:
    with pytest.raises(ProblemFileError) as err:
        from_dict(data, source="scene.toml")
    assert err.value.key == key, err.value
    assert words in err.value.what, err.value


def test_a_panda_problem_loads_with_3d_points_a_box_and_spatial_defaults():
    p = from_dict(BASE)
    assert p.spatial and p.dim == 3 and isinstance(p.robot, SpatialRobotSpec)
    assert p.robot.n == 7 and p.trajectory.start == (0.45, -0.2, 0.45)
    box = np.asarray(p.obstacles[0].vertices)
    assert box.shape == (8, 3)
    np.testing.assert_allclose(box.min(axis=0), [0.45, 0.4, 0.1])
    np.testing.assert_allclose(box.max(axis=0), [0.55, 0.5, 0.3])
    assert p.avoidance.metric == "l1" and p.avoidance.self_collision  # a spatial scene's
    assert p.joint_limits.enabled and p.trajectory.orientation == "free"
    assert p.control.clearance_smoothing == 1.0  # the self-motion brake's filter
    assert isinstance(build_arm(p), SpatialArm) and build_arm(p).n == 7


def test_obstacle_points_become_the_vertices_of_their_convex_hull():
    pts = [[0.5, 0.4, 0.1], [0.6, 0.4, 0.1], [0.5, 0.5, 0.1], [0.6, 0.5, 0.1], [0.55, 0.45, 0.3],
           [0.55, 0.45, 0.15]]  # a pyramid and a point inside it
    p = from_dict(variant("obstacles", [{"vertices": pts, "velocity": [0.0, -0.1, 0.0]}]))
    assert len(p.obstacles[0].vertices) == 5 and p.obstacles[0].velocity == (0.0, -0.1, 0.0)
    fails(variant("obstacles", [{"vertices": [[0.5, 0.4, 0.1], [0.6, 0.4, 0.1],
                                              [0.5, 0.5, 0.1], [0.6, 0.5, 0.1]]}]),
          "obstacles[0].vertices", "solid")
    fails(variant("obstacles", [{"vertices": [[0.5, 0.4]]}]), "obstacles[0].vertices[0]",
          "3 values")
    fails(variant("obstacles", [{"centre": [0.5, 0.4, 0.2], "size": [0.1, 0.0, 0.1]}]),
          "obstacles[0].size[1]", "> 0")
    fails(variant("obstacles", [{"centre": [0.5, 0.4, 0.2]}]), "obstacles[0].size", "missing")


@pytest.mark.parametrize(("path", "value", "key", "words"), [
    ("robot.model", "nao", "robot.model", "unknown robot"),
    ("robot.tip", "panda_nose", "robot.tip", "no link"),
    ("robot.q0", Q0[:6], "robot.q0", "expected 7 angles"),
    ("robot.q0", [3.0, *Q0[1:]], "robot.q0[0]", "outside joint panda_joint1's limits"),
    ("robot.srdf", "panda.srdf", "robot.srdf", "only with urdf"),
    ("robot.hull_vertices", 4, "robot.hull_vertices", ">= 8"),
    ("trajectory.end", [1.4, 0.0, 0.4], "trajectory.end", "out of reach"),
    ("trajectory.start", [0.45, -0.2], "trajectory.start", "3 values"),
    ("trajectory.orientation", "keep", "trajectory.orientation", "one of free, hold"),
    ("joint_limits.threshold", 0.0, "joint_limits.threshold", "> 0"),
    ("avoidance.j_min", None, "avoidance.j_min", "missing"),
    ("control.clearance_smoothing", -0.5, "control.clearance_smoothing", ">= 0"),
])
def test_bad_spatial_problems_name_the_key(path, value, key, words):
    data = variant(path, delete=True) if value is None else variant(path, value)
    fails(data, key, words)


def test_an_obstacle_overlapping_a_body_or_a_line_without_approach_is_rejected():
    fails(variant("obstacles", [{"centre": [0.3, 0.0, 0.65], "size": [0.1, 0.1, 0.1]}]),
          "obstacles[0]", "overlaps body panda_link5")
    fails(variant("trajectory.approach", 0.0), "trajectory.start", "would jump")


def test_planar_files_keep_their_rules():
    planar = {"name": "p", "robot": {"lengths": [0.5, 0.5], "masses": [1.0, 1.0],
                                     "q0": [0.3, 0.4]},
              "trajectory": {"start": [0.7, 0.5], "end": [0.7, 0.2], "duration": 1.0,
                             "approach": 0.5}}
    fails({**planar, "trajectory": {**planar["trajectory"], "orientation": "hold"}},
          "trajectory.orientation", "needs a spatial arm")
    fails({**planar, "joint_limits": {"threshold": 0.1}}, "joint_limits", "only spatial")
    fails({**planar, "avoidance": {"self_collision": True}}, "avoidance.self_collision",
          "only spatial")
    assert from_dict(planar).control.clearance_smoothing == 0.0  # the paper's figures as before
    assert from_dict({**planar, "control": {"clearance_smoothing": 2.0}}
                     ).control.clearance_smoothing == 2.0
    assert from_dict(variant("control", {"clearance_smoothing": 0.0})
                     ).control.clearance_smoothing == 0.0


def test_a_urdf_file_loads_relative_to_the_problem_file(tmp_path):
    share = example_robot_data()
    urdf = share / "example-robot-data" / "robots" / "panda_description" / "urdf" / "panda.urdf"
    (tmp_path / "arm.urdf").write_text(urdf.read_text())
    data = variant("robot", {"urdf": "arm.urdf", "tip": "panda_hand", "q0": Q0,
                             "package_dirs": [str(share)],
                             "fixed_joints": {"panda_finger_joint1": 0.0,
                                              "panda_finger_joint2": 0.0}})
    path = tmp_path / "scene.toml"
    path.write_text("")  # the loader resolves paths against an existing file's folder
    p = from_dict(data, source=str(path))
    assert p.robot.urdf == str((tmp_path / "arm.urdf").resolve())
    arm = build_arm(p)
    assert arm.n == 7 and arm.tip == "panda_hand"
    fails(variant("robot", {"urdf": "missing.urdf", "q0": Q0}), "robot.urdf", "no such file")


def test_a_urdf_arms_meshes_not_found_a_tip_no_joint_moves_and_joints_beyond_it_name_their_keys(
        tmp_path):
    share = example_robot_data()
    urdf = share / "example-robot-data" / "robots" / "panda_description" / "urdf" / "panda.urdf"
    (tmp_path / "arm.urdf").write_text(urdf.read_text())
    (tmp_path / "scene.toml").write_text("")
    robot = {"urdf": "arm.urdf", "tip": "panda_hand", "q0": Q0,
             "fixed_joints": {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}}

    def fails_at(extra: dict, key: str, words: str) -> None:
        with pytest.raises(ProblemFileError) as err:
            from_dict(variant("robot", {**robot, **extra}), source=str(tmp_path / "scene.toml"))
        assert err.value.key == key, err.value
        assert words in err.value.what, err.value

    # without the folders that hold package://example-robot-data, no mesh is found
    fails_at({}, "robot.package_dirs", "not found (looked in no folder")
    fails_at({"package_dirs": ["nowhere"]}, "robot.package_dirs", "nowhere")
    fails_at({"package_dirs": [str(share)], "tip": "panda_link0"}, "robot.tip",
             "no joint moves 'panda_link0'")
    # a joint beyond the tip (a gripper's, say) is still a joint of q: the error says which
    # and how to fix it
    fails_at({"package_dirs": [str(share)], "tip": "panda_link6", "q0": Q0[:6]}, "robot.q0",
             "expected 7 angles")
    fails_at({"package_dirs": [str(share)], "tip": "panda_link6", "q0": Q0[:6]}, "robot.q0",
             "panda_joint7 does not move the tip 'panda_link6': to leave it out, set "
             "robot.fixed_joints = { panda_joint7 = 0.0 }")


def test_the_readmes_spatial_example_loads_with_what_it_says(tmp_path):
    from pathlib import Path

    from planner.problem import load

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme[readme.index("### Spatial problems"):]
    (tmp_path / "shelf.toml").write_text(section.split("```toml\n", 1)[1].split("```", 1)[0])
    p = load(tmp_path / "shelf.toml")
    assert isinstance(p.robot, SpatialRobotSpec) and p.robot.model == "panda"
    assert p.avoidance.metric == "l1" and p.avoidance.self_collision
    assert p.joint_limits.enabled and p.joint_limits.threshold == 0.2
    assert p.trajectory.orientation == "free" and p.control.frequency == 60.0
    assert np.asarray(p.obstacles[0].vertices).shape == (8, 3)


def test_self_collision_without_obstacles_needs_j_min_and_the_error_says_why():
    data = variant("obstacles", [])
    del data["avoidance"]
    with pytest.raises(ProblemFileError, match=r"avoidance\.j_min.*self-collision avoidance is on"):
        from_dict(data)
    data["avoidance"] = {"self_collision": False}
    assert from_dict(data).avoidance.enabled is False  # nothing left to avoid
