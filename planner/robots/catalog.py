"""Named robots: real arms whose description files come with the ``example-robot-data`` wheel
(``pip install "planner[spatial]"``), loaded as :class:`~planner.robots.SpatialArm`.

======== ================================ ===== ============================================
name     URDF (example-robot-data)        joints fixed, default tip
======== ================================ ===== ============================================
panda    panda_description/urdf/panda     7     fingers at 0 (closed); tip ``panda_hand``
ur5      ur_description/urdf/ur5_robot    6     tip ``tool0``
xarm7    xarm_description/urdf/xarm7      7     tip ``link_eef``
kinova   kinova_description/robots/kinova 6     (Jaco j2s6s200, continuous joints; fingers
                                                fixed in its URDF); tip
                                                ``j2s6s200_end_effector``
======== ================================ ===== ============================================

Each comes with its SRDF's disabled collision pairs. Arms are immutable and take about a second
to build (the collision hulls), so :func:`named_arm` builds each distinct one once a process.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path

from planner.errors import InputError
from planner.robots.urdf import DEFAULT_HULL_VERTICES, SpatialArm

__all__ = ["ROBOTS", "NamedRobot", "example_robot_data", "named_arm", "robot_files"]

_INSTALL = 'pip install "planner[spatial]"'


@dataclass(frozen=True)
class NamedRobot:
    """Where a named robot's files are (relative to example-robot-data's ``robots`` folder)
    and how it is reduced to a serial arm."""

    urdf: str
    srdf: str | None
    tip: str
    fixed_joints: dict[str, float] = field(default_factory=dict)
    about: str = ""


ROBOTS: dict[str, NamedRobot] = {
    "panda": NamedRobot(
        "panda_description/urdf/panda.urdf", "panda_description/srdf/panda.srdf",
        "panda_hand", {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0},
        "Franka Emika Panda, 7 revolute joints; the two finger joints fixed at 0 (closed)"),
    "ur5": NamedRobot(
        "ur_description/urdf/ur5_robot.urdf", "ur_description/srdf/ur5.srdf", "tool0",
        about="Universal Robots UR5, 6 revolute joints"),
    "xarm7": NamedRobot(
        "xarm_description/urdf/xarm7.urdf", "xarm_description/srdf/xarm7.srdf", "link_eef",
        about="UFactory xArm7, 7 revolute joints"),
    "kinova": NamedRobot(
        "kinova_description/robots/kinova.urdf", "kinova_description/srdf/kinova.srdf",
        "j2s6s200_end_effector",
        about="Kinova Jaco j2s6s200, 6 joints (three continuous); fingers fixed in the URDF"),
}


def example_robot_data() -> Path:
    """The folder that holds example-robot-data's ``robots`` folder (its ``package://``
    root: URDFs name meshes as ``package://example-robot-data/robots/...``).

    Raises:
        ImportError: example-robot-data is not installed (with the pip command).
    """
    from importlib import metadata

    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise ImportError(f"the named robots need example-robot-data: {_INSTALL}") from None
    folder = Path(str(dist.locate_file("cmeel.prefix/share")))
    if not (folder / "example-robot-data" / "robots").is_dir():
        raise ImportError(f"example-robot-data is installed but its robots folder is not at "
                          f"{folder}: reinstall it ({_INSTALL})")
    return folder


def robot_files(name: str) -> tuple[Path, Path | None]:
    """(URDF, SRDF) of the named robot ``name``, as installed: the files to copy or edit for a
    problem of one's own (``urdf = ...``, with ``package_dirs`` = :func:`example_robot_data`).

    Raises:
        InputError: an unknown name. ImportError: example-robot-data is not installed.
    """
    if name not in ROBOTS:
        raise InputError(f"model: unknown robot {name!r} (known: {sorted(ROBOTS)})")
    robot, robots = ROBOTS[name], example_robot_data() / "example-robot-data" / "robots"
    return robots / robot.urdf, None if robot.srdf is None else robots / robot.srdf


@functools.lru_cache(maxsize=16)
def named_arm(name: str, *, tip: str | None = None, gravity: float = 9.81,
              hull_vertices: int = DEFAULT_HULL_VERTICES, rk4_substeps: int = 1) -> SpatialArm:
    """The named robot ``name`` (a key of :data:`ROBOTS`) as a :class:`SpatialArm`, its
    end effector ``tip`` (default the robot's), other arguments as for SpatialArm. Built once
    per distinct set of arguments.

    Raises:
        InputError: an unknown name (the message lists the known ones) or a bad argument.
        ImportError: example-robot-data is not installed.
    """
    urdf, srdf = robot_files(name)  # checks the name
    robot = ROBOTS[name]
    return SpatialArm(
        urdf,
        tip=robot.tip if tip is None else tip,
        srdf=srdf,
        fixed_joints=robot.fixed_joints,
        gravity=gravity,
        hull_vertices=hull_vertices,
        rk4_substeps=rk4_substeps,
        package_dirs=[example_robot_data()],
    )
