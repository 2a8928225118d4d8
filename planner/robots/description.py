"""Reading robot description files: URDF (links, joints, inertias, collision geometry) and SRDF
(disabled collision pairs).

Only what a fixed-base arm model needs is read: every ``<link>``'s ``<inertial>`` and
``<collision>`` elements, every top-level ``<joint>``'s type, parent, child, origin, axis,
``<limit>`` and ``<mimic>``. Everything else (visuals, transmissions, ``ros2_control``,
``gazebo``, the vendors' own attributes) is ignored without a word.

Why a reader of our own (the standard library's ``xml.etree``) and not ``urdf_parser_py`` or
Pinocchio's parser: ``urdf_parser_py`` prints a warning to stderr for every attribute it does
not know (28 lines for the Panda, whose joints carry ``mu_coulomb``, ``K``, ...), and errors
here must name the file and the element; Pinocchio's parser would make the model share code
with the Pinocchio model its tests check it against. The URDF elements read here are few and
stable.

Conventions (the URDF specification's):

* lengths in m, masses in kg, inertias in kg m^2 about the centre of mass, angles in rad;
* ``rpy`` is roll-pitch-yaw about the fixed x, y, z axes: R = Rz(yaw) Ry(pitch) Rx(roll);
* a joint's frame is its child link's frame, placed by ``<origin>`` in the parent link's frame;
  its ``<axis>`` is expressed in that frame;
* a ``<collision>``'s and an ``<inertial>``'s ``<origin>`` are in their link's frame.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from planner.errors import InputError

__all__ = [
    "Box",
    "Collision",
    "Cylinder",
    "Inertial",
    "Joint",
    "Link",
    "Mesh",
    "RobotDescription",
    "Sphere",
    "Transform",
    "read_srdf",
    "read_urdf",
    "rpy_matrix",
]

FloatArray = npt.NDArray[np.float64]

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")


@dataclass(frozen=True, eq=False)
class Transform:
    """A rigid transform: ``x_parent = rotation @ x_child + translation`` (m)."""

    rotation: FloatArray  # (3, 3)
    translation: FloatArray  # (3,)

    @staticmethod
    def identity() -> Transform:
        return Transform(np.eye(3), np.zeros(3))

    def __matmul__(self, other: Transform) -> Transform:
        """The composition ``self`` after ``other`` (other's child frame into self's parent)."""
        return Transform(self.rotation @ other.rotation,
                         self.rotation @ other.translation + self.translation)

    def apply(self, points: npt.ArrayLike) -> FloatArray:
        """Points (m, k x 3 rows) from the child frame into the parent frame."""
        return np.asarray(points, dtype=float) @ self.rotation.T + self.translation


@dataclass(frozen=True, eq=False)
class Inertial:
    """A link's mass (kg), centre of mass (m, link frame) and rotational inertia (kg m^2)
    about the centre of mass, in the link frame's orientation."""

    mass: float
    com: FloatArray  # (3,)
    inertia: FloatArray  # (3, 3)


@dataclass(frozen=True)
class Mesh:
    """A mesh file (resolved to an existing path) with its per-axis ``scale``."""

    path: str
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class Box:
    size: tuple[float, float, float]  # full edge lengths (m) along x, y, z, centred


@dataclass(frozen=True)
class Cylinder:
    radius: float  # m
    length: float  # m, along z, centred


@dataclass(frozen=True)
class Sphere:
    radius: float  # m


Geometry = Mesh | Box | Cylinder | Sphere


@dataclass(frozen=True, eq=False)
class Collision:
    """One ``<collision>`` element: its geometry placed by ``origin`` in the link frame."""

    origin: Transform
    geometry: Geometry


@dataclass(frozen=True, eq=False)
class Link:
    name: str
    inertial: Inertial | None
    collisions: tuple[Collision, ...]


@dataclass(frozen=True, eq=False)
class Joint:
    """One ``<joint>``. Position limits are -inf/inf where the URDF gives none (continuous
    joints), velocity and effort limits inf where it gives none."""

    name: str
    type: str
    parent: str
    child: str
    origin: Transform
    axis: FloatArray  # (3,) unit vector in the joint frame
    lower: float
    upper: float
    velocity: float
    effort: float
    mimic: tuple[str, float, float] | None  # (joint, multiplier, offset)


@dataclass(frozen=True, eq=False)
class RobotDescription:
    """A URDF's tree: ``links`` and ``joints`` by name, in file order; ``root`` is the one link
    that is no joint's child."""

    name: str
    path: str
    links: dict[str, Link]
    joints: dict[str, Joint]
    root: str

    def child_joints(self, link: str) -> list[Joint]:
        """The joints whose parent is ``link``, in file order."""
        return [j for j in self.joints.values() if j.parent == link]

    def parent_joint(self, link: str) -> Joint | None:
        """The joint whose child is ``link`` (None for the root)."""
        for j in self.joints.values():
            if j.child == link:
                return j
        return None


def rpy_matrix(rpy: npt.ArrayLike) -> FloatArray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) for ``rpy`` = (roll, pitch, yaw) in rad (URDF)."""
    r, p, y = (float(v) for v in np.asarray(rpy, dtype=float))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


# ------------------------------------------------------------------------------ URDF
def read_urdf(path: str | os.PathLike[str],
              package_dirs: Sequence[str | os.PathLike[str]] = ()) -> RobotDescription:
    """Read a URDF file; ``package://name/rest`` mesh paths are looked up as
    ``<dir>/name/rest`` for each of ``package_dirs``, then in the folders the ROS variable
    ``ROS_PACKAGE_PATH`` lists, then as an ancestor folder of the URDF named ``name``.

    Raises:
        InputError: the file is missing or not XML, an element lacks a required attribute or
            has a bad number, a joint names a link that does not exist, the links do not form
            one tree, or a mesh file cannot be found. The message names the file and element.
    """
    file = Path(path)
    where = str(file)
    if not file.is_file():
        raise InputError(f"urdf: no such file {where!r}")
    try:
        root = ET.parse(file).getroot()
    except ET.ParseError as exc:
        raise InputError(f"{where}: not a valid XML file ({exc})") from None
    if root.tag != "robot":
        raise InputError(f"{where}: the top element is <{root.tag}>, not <robot>")
    dirs = [Path(d) for d in package_dirs]
    dirs += [Path(d) for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]

    links: dict[str, Link] = {}
    for element in root.findall("link"):
        name = _attribute(element, "name", where, "<link>")
        ctx = f"{where}: link {name!r}"
        if name in links:
            raise InputError(f"{ctx}: defined twice")
        inertial = element.find("inertial")
        collisions = tuple(
            _collision(c, ctx, file, dirs) for c in element.findall("collision")
        )
        links[name] = Link(name, None if inertial is None else _inertial(inertial, ctx),
                           collisions)
    if not links:
        raise InputError(f"{where}: has no <link>")

    joints: dict[str, Joint] = {}
    for element in root.findall("joint"):  # top level only: ros2_control nests <joint> too
        name = _attribute(element, "name", where, "<joint>")
        ctx = f"{where}: joint {name!r}"
        if name in joints:
            raise InputError(f"{ctx}: defined twice")
        joints[name] = _joint(element, ctx, links)

    children = [j.child for j in joints.values()]
    for j in joints.values():
        if children.count(j.child) > 1:
            raise InputError(f"{where}: link {j.child!r} is the child of more than one joint")
    roots = [name for name in links if name not in children]
    if len(roots) != 1:
        raise InputError(f"{where}: the links must form one tree with one root, found roots "
                         f"{roots}")
    description = RobotDescription(root.get("name", file.stem), where, links, joints, roots[0])
    # Every link reachable from the root (a cycle would leave some unreachable).
    seen, todo = {roots[0]}, [roots[0]]
    while todo:
        for j in description.child_joints(todo.pop()):
            seen.add(j.child)
            todo.append(j.child)
    if len(seen) != len(links):
        missing = sorted(set(links) - seen)
        raise InputError(f"{where}: links {missing} are not connected to the root "
                         f"{roots[0]!r} (a cycle of joints?)")
    return description


def _attribute(element: ET.Element, key: str, ctx: str, what: str) -> str:
    value = element.get(key)
    if value is None or not value.strip():
        raise InputError(f"{ctx}: {what} has no {key!r} attribute")
    return value.strip()


def _numbers(text: str | None, count: int, ctx: str, default: Sequence[float] | None = None
             ) -> FloatArray:
    if text is None:
        if default is None:
            raise InputError(f"{ctx}: missing")
        return np.array(default, dtype=float)
    try:
        values = np.array([float(v) for v in text.split()], dtype=float)
    except ValueError:
        raise InputError(f"{ctx}: must be {count} numbers, got {text!r}") from None
    if values.size != count:
        raise InputError(f"{ctx}: must be {count} numbers, got {text!r}")
    if not np.isfinite(values).all():
        raise InputError(f"{ctx}: must be finite, got {text!r}")
    return values


def _number(element: ET.Element, key: str, ctx: str, default: float | None = None) -> float:
    return float(_numbers(element.get(key), 1, f"{ctx}: {key}",
                          None if default is None else [default])[0])


def _origin(element: ET.Element | None, ctx: str) -> Transform:
    if element is None:
        return Transform.identity()
    xyz = _numbers(element.get("xyz"), 3, f"{ctx}: origin xyz", (0.0, 0.0, 0.0))
    rpy = _numbers(element.get("rpy"), 3, f"{ctx}: origin rpy", (0.0, 0.0, 0.0))
    return Transform(rpy_matrix(rpy), xyz)


def _inertial(element: ET.Element, ctx: str) -> Inertial:
    origin = _origin(element.find("origin"), f"{ctx}: inertial")
    mass_el = element.find("mass")
    mass = 0.0 if mass_el is None else _number(mass_el, "value", f"{ctx}: mass")
    if mass < 0:
        raise InputError(f"{ctx}: mass must be non-negative, got {mass}")
    i_el = element.find("inertia")
    if i_el is None:
        inertia = np.zeros((3, 3))
    else:
        v = {k: _number(i_el, k, f"{ctx}: inertia", 0.0)
             for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        inertia = np.array([[v["ixx"], v["ixy"], v["ixz"]],
                            [v["ixy"], v["iyy"], v["iyz"]],
                            [v["ixz"], v["iyz"], v["izz"]]])
    # The inertia is given about the centre of mass in the inertial frame: rotate it into the
    # link frame's orientation.
    rotated = origin.rotation @ inertia @ origin.rotation.T
    if np.linalg.eigvalsh(rotated).min() < -1e-12 * max(1.0, np.abs(rotated).max()):
        raise InputError(f"{ctx}: inertia must be positive semi-definite")
    return Inertial(mass, origin.translation, rotated)


def _collision(element: ET.Element, ctx: str, file: Path, dirs: list[Path]) -> Collision:
    origin = _origin(element.find("origin"), f"{ctx}: collision")
    geometry = element.find("geometry")
    shapes = [] if geometry is None else list(geometry)
    if len(shapes) != 1:
        raise InputError(f"{ctx}: a <collision> needs one shape in <geometry>")
    shape = shapes[0]
    g = f"{ctx}: collision {shape.tag}"
    if shape.tag == "box":
        size = _numbers(shape.get("size"), 3, f"{g} size")
        if (size <= 0).any():
            raise InputError(f"{g} size must be positive, got {shape.get('size')!r}")
        return Collision(origin, Box(tuple(float(s) for s in size)))
    if shape.tag == "cylinder":
        radius, length = _number(shape, "radius", g), _number(shape, "length", g)
        if radius <= 0 or length <= 0:
            raise InputError(f"{g}: radius and length must be positive")
        return Collision(origin, Cylinder(radius, length))
    if shape.tag == "sphere":
        radius = _number(shape, "radius", g)
        if radius <= 0:
            raise InputError(f"{g}: radius must be positive")
        return Collision(origin, Sphere(radius))
    if shape.tag == "mesh":
        name = _attribute(shape, "filename", ctx, "<mesh>")
        scale = _numbers(shape.get("scale"), 3, f"{g} scale", (1.0, 1.0, 1.0))
        if (scale == 0).any():
            raise InputError(f"{g} scale must be non-zero, got {shape.get('scale')!r}")
        return Collision(origin, Mesh(_resolve(name, file, dirs, g),
                                      tuple(float(s) for s in scale)))
    raise InputError(f"{ctx}: unknown collision shape <{shape.tag}>")


def _resolve(name: str, file: Path, dirs: list[Path], ctx: str) -> str:
    """The path of a mesh ``filename`` (package://, file:// or relative to the URDF)."""
    tried: list[Path] = []
    if name.startswith("package://"):
        package, _, rest = name[len("package://"):].partition("/")
        tried = [d / package / rest for d in dirs]
        tried += [parent / rest for parent in file.resolve().parents if parent.name == package]
    elif name.startswith("file://"):
        tried = [Path(name[len("file://"):])]
    else:
        candidate = Path(name)
        tried = [candidate if candidate.is_absolute() else file.parent / candidate]
    for candidate in tried:
        if candidate.is_file():
            return str(candidate)
    # a package:// mesh is found through package_dirs: the argument to name (the file's
    # own path and element follow); any other, through the description file itself
    where = "package_dirs: " if name.startswith("package://") else ""
    raise InputError(f"{where}{ctx}: mesh {name!r} not found (looked in "
                     f"{[str(t) for t in tried] or 'no folder'}"
                     f"{'; package_dirs: the folders holding its package' if where else ''})")


def _joint(element: ET.Element, ctx: str, links: dict[str, Link]) -> Joint:
    kind = _attribute(element, "type", ctx, "<joint>")
    if kind not in JOINT_TYPES:
        raise InputError(f"{ctx}: unknown joint type {kind!r} (URDF has {list(JOINT_TYPES)})")
    ends = {}
    for end in ("parent", "child"):
        el = element.find(end)
        if el is None:
            raise InputError(f"{ctx}: has no <{end}>")
        ends[end] = _attribute(el, "link", ctx, f"<{end}>")
        if ends[end] not in links:
            raise InputError(f"{ctx}: {end} link {ends[end]!r} is not defined")
    origin = _origin(element.find("origin"), ctx)
    axis_el = element.find("axis")
    axis = _numbers(None if axis_el is None else axis_el.get("xyz"), 3, f"{ctx}: axis",
                    (1.0, 0.0, 0.0))
    norm = float(np.linalg.norm(axis))
    if kind in ("revolute", "continuous", "prismatic") and norm == 0:
        raise InputError(f"{ctx}: axis must be non-zero")
    axis = axis / norm if norm > 0 else axis
    lower, upper, velocity, effort = -np.inf, np.inf, np.inf, np.inf
    limit = element.find("limit")
    if limit is not None:
        velocity = _number(limit, "velocity", f"{ctx}: limit", np.inf)
        effort = _number(limit, "effort", f"{ctx}: limit", np.inf)
        if kind != "continuous":
            lower = _number(limit, "lower", f"{ctx}: limit", 0.0)
            upper = _number(limit, "upper", f"{ctx}: limit", 0.0)
    elif kind in ("revolute", "prismatic"):
        raise InputError(f"{ctx}: a {kind} joint needs a <limit> (URDF)")
    if lower > upper:
        raise InputError(f"{ctx}: limit lower {lower} is above upper {upper}")
    if velocity < 0 or effort < 0:
        raise InputError(f"{ctx}: limit velocity and effort must be non-negative, got "
                         f"{velocity} and {effort}")
    mimic = None
    mimic_el = element.find("mimic")
    if mimic_el is not None:
        mimic = (_attribute(mimic_el, "joint", ctx, "<mimic>"),
                 _number(mimic_el, "multiplier", f"{ctx}: mimic", 1.0),
                 _number(mimic_el, "offset", f"{ctx}: mimic", 0.0))
    return Joint(element.get("name", "").strip(), kind, ends["parent"], ends["child"], origin,
                 axis, lower, upper, velocity, effort, mimic)


# ------------------------------------------------------------------------------ SRDF
def read_srdf(path: str | os.PathLike[str]) -> frozenset[frozenset[str]]:
    """The link pairs an SRDF's ``<disable_collisions link1=".." link2=".."/>`` disable.

    Raises:
        InputError: the file is missing or not XML, or an entry lacks a link name.
    """
    file = Path(path)
    where = str(file)
    if not file.is_file():
        raise InputError(f"srdf: no such file {where!r}")
    try:
        root = ET.parse(file).getroot()
    except ET.ParseError as exc:
        raise InputError(f"{where}: not a valid XML file ({exc})") from None
    pairs = set()
    for element in root.iter("disable_collisions"):
        a = _attribute(element, "link1", where, "<disable_collisions>")
        b = _attribute(element, "link2", where, "<disable_collisions>")
        pairs.add(frozenset((a, b)))
    return frozenset(pairs)
