"""Problem dicts shared by the tests: the Fig. 4 scene in the problem files' layout, and a
generator of random planar scenes nobody tuned the controller for (:func:`random_scene`)."""

from __future__ import annotations

import copy
import os

import numpy as np

FIG4 = {
    "name": "t",
    "length_unit": "mm",
    "robot": {"lengths": [100.0] * 4, "masses": [1.0] * 4,
              "q0": ["pi/4", "-pi/2", "pi/2", "-pi/2"]},
    "trajectory": {"start": [282.8, 0.0], "end": [282.8, 85.0], "duration": 1.7},
    "obstacles": [{"vertices": [[175.0, 105.0], [235.0, 105.0], [235.0, 135.0],
                                [175.0, 135.0]]}],
    "avoidance": {"j_min": 0.05},
}


def fig4(**changes) -> dict:
    """A fresh copy of :data:`FIG4` with top-level keys replaced or added."""
    return {**copy.deepcopy(FIG4), **changes}


# --------------------------------------------------------------------------- random scenes


def _tip(lengths, q):
    """End-effector position of a planar arm with relative angles (eq. 31)."""
    a = np.cumsum(q)
    return np.array([np.sum(lengths * np.cos(a)), np.sum(lengths * np.sin(a))])


def _joint_positions(lengths, q):
    a = np.cumsum(q)
    steps = np.column_stack([lengths * np.cos(a), lengths * np.sin(a)])
    return np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])


def _sweep(lengths, q0, start, end, steps: int = 60):
    """Joint angles along the line by resolved rates: where the arm's links go without
    obstacles (an oracle of the generator, written here, not the controller); None where the
    line cannot be followed."""
    q = np.array(q0, dtype=float)
    out = [q.copy()]
    for s in range(1, steps + 1):
        target = start + (end - start) * s / steps
        for _ in range(3):
            a = np.cumsum(q)
            je = np.vstack([[-np.sum(lengths[i:] * np.sin(a[i:])) for i in range(q.size)],
                            [np.sum(lengths[i:] * np.cos(a[i:])) for i in range(q.size)]])
            q = q + np.linalg.pinv(je, rcond=1e-3) @ (target - _tip(lengths, q))
        if np.linalg.norm(target - _tip(lengths, q)) > 1e-3 * lengths.sum():
            return None
        out.append(q.copy())
    return out


def random_scene(seed: int, *, metric: str | None = None, links: tuple[int, int] = (3, 8),
                 duration: tuple[float, float] = (1.5, 2.5)) -> dict:
    """A problem dict written the way a new user would: ``links`` (inclusive) of random
    lengths and masses, in mm or m, a random line from where the end effector starts, with or
    without gravity, segment or wide links, one of the three metrics with a j_min of 2-5% of
    the reach (the paper's J: 0.05 whatever the unit), and 1-4 boxes, some moving towards the
    arm, put where a link passes when the arm follows the line without avoidance (so they
    matter). Not tuned for the controller: boxes may leave no room for the path, and then the
    end effector has to give way. Scenes whose arm starts within 1.5 j_min of a box, or whose
    box runs into the base (a fixed joint cannot move away), are redrawn.
    """
    from planner.describing import describing_function
    from planner.geometry import polygon_distance

    rng = np.random.default_rng(seed)
    for _ in range(3000):
        n = int(rng.integers(links[0], links[1] + 1))
        unit = str(rng.choice(["m", "mm"]))
        lengths = rng.uniform(0.08, 0.3, n) * (1000.0 if unit == "mm" else 1.0)
        q0 = np.r_[rng.uniform(-1.2, 1.2), rng.uniform(-0.8, 0.8, n - 1)]
        reach = float(lengths.sum())
        start = _tip(lengths, q0)
        end = start + rng.uniform(0.15, 0.35) * reach * np.array(
            [np.cos(a := rng.uniform(0, 2 * np.pi)), np.sin(a)])
        if not (0.3 < np.linalg.norm(start) / reach < 0.85
                and 0.25 < np.linalg.norm(end) / reach < 0.85):
            continue
        time = float(rng.uniform(*duration))
        kind = metric or str(rng.choice(["describing", "l1", "distance"]))
        j_min = 0.05 if kind == "describing" else float(rng.uniform(0.02, 0.05) * reach)
        robot = {"lengths": lengths.round(4).tolist(),
                 "masses": rng.uniform(0.5, 3.0, n).round(3).tolist(),
                 "q0": q0.round(4).tolist()}
        if rng.random() < 0.25:
            robot["gravity"] = 9.81
        if rng.random() < 0.2:
            robot["link_width"] = round(float(0.06 * lengths.min()), 4)
        sweep = _sweep(lengths, robot["q0"], start, end)
        if sweep is None:
            continue
        obstacles = []
        for _ in range(int(rng.integers(1, 5))):
            k = int(rng.integers(len(sweep) // 5, len(sweep)))
            link = int(rng.integers(0, n))
            a, b = _joint_positions(lengths, sweep[k])[link : link + 2]
            normal = rng.choice([-1.0, 1.0]) * np.array([-(b - a)[1], (b - a)[0]]) / \
                np.linalg.norm(b - a)
            size = rng.uniform(0.04, 0.12, 2) * reach
            centre = a + rng.uniform(0.2, 1.0) * (b - a) + normal * (
                0.5 * size.max() - rng.uniform(0.0, 0.3) * size.min())
            velocity = -normal * rng.uniform(0.0, 0.08) * reach if rng.random() < 0.3 else \
                np.zeros(2)
            centre = centre - velocity * time * k / (len(sweep) - 1)  # there when the link is
            box = centre + 0.5 * size * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1.0]])
            if min(polygon_distance(np.zeros((1, 2)), box + velocity * t)
                   for t in np.linspace(0.0, time, 5)) < 0.15 * reach:
                continue
            obstacle = {"vertices": box.round(4).tolist()}
            if velocity.any():
                obstacle["velocity"] = velocity.round(4).tolist()
            obstacles.append(obstacle)
        if not obstacles:
            continue
        joints = _joint_positions(lengths, q0)
        clear = min(
            describing_function(joints[i : i + 2], np.asarray(o["vertices"])).value
            if kind == "describing" else
            polygon_distance(joints[i : i + 2], np.asarray(o["vertices"]))
            - robot.get("link_width", 0.0) / 2
            for o in obstacles for i in range(n))
        if clear < 1.5 * j_min:
            continue
        return {"name": f"random-{seed}", "length_unit": unit, "robot": robot,
                "trajectory": {"start": start.round(4).tolist(), "end": end.round(4).tolist(),
                               "duration": round(time, 3),
                               "profile": str(rng.choice(["linear", "quintic"]))},
                "obstacles": obstacles, "avoidance": {"metric": kind, "j_min": round(j_min, 6)}}
    raise RuntimeError(f"random_scene: no scene drawn for seed {seed}")


def scene_seeds(count: int) -> list[int]:
    """``count`` seeds for :func:`random_scene`: fixed (CI draws the same scenes), or fresh
    ones from ``PLANNER_SCENE_SEED`` (an integer offset) to try scenes nobody has seen."""
    base = int(os.environ.get("PLANNER_SCENE_SEED", "0"))
    return list(range(base, base + count))


# --------------------------------------------------------------------------- random Panda scenes

PANDA_Q0 = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]  # the README's start pose; hand (0.474, 0, 0.516)


def _panda_line(rng) -> tuple[np.ndarray, np.ndarray]:
    """A line of 15-40 cm in front of the Panda, both ends in the region the bundled scenes
    use (0.3-0.65 m ahead, within 0.3 m to either side, 0.15-0.55 m up): within reach from the
    README's start pose without touching a joint limit."""
    low, high = np.array([0.3, -0.3, 0.15]), np.array([0.65, 0.3, 0.55])
    while True:
        start = rng.uniform(low + 0.05, high - 0.05)
        d = rng.normal(size=3)
        end = start + rng.uniform(0.15, 0.4) * d / np.linalg.norm(d)
        if np.all(end >= low) and np.all(end <= high):
            return start, end


def random_panda_scene(seed: int, *, j_min: float = 0.03, boxes: tuple[int, int] = (1, 2)):
    """A spatial problem dict written the way a new user would from the README's "Spatial
    problems" (the defaults, j_min = 3 cm as the README suggests), and the run it was drawn on.

    A random line in front of the Panda (:func:`_panda_line`), 2-3 s, quintic, after the 1 s
    approach from :data:`PANDA_Q0`. The arm is run along it without obstacles (the defaults,
    engine "fused"); then 1-2 boxes (edges 4-15 cm) are put where a body the redundancy can
    move (panda_link3 .. panda_link6: the elbow, the forearm, the wrist) passes on that run,
    cutting 3-6 cm into its convex set at a random sample of the line, from a random side; 30%
    move (3-8 cm/s) towards the body, placed so as to be there at that sample. So without
    avoidance the arm sweeps through them. A box is redrawn when, on the free run, it comes
    within 5 cm of the base bodies (link0-link2: they cannot move away) or within 2 j_min of
    the hand, the fingers or link7 (the task itself would be blocked), or starts within
    1.5 j_min of the arm. Distances are between the controller's convex sets
    (:func:`planner.geometry.polyhedra.polyhedron_distance`), computed here.

    Returns:
        (problem dict, the obstacle-free :class:`planner.rollout.Trajectory`: the reference
        for tracking, the same arm, line and defaults without the boxes).
    """
    return _random_arm_scene(seed, "panda", PANDA_Q0, _panda_line,
                             lambda rng: int(rng.integers(3, 7)), (0, 1, 2), (7, 8, 9, 10),
                             j_min, boxes)


def random_arm_scene(seed: int, model: str, q0, *, j_min: float = 0.03,
                     boxes: tuple[int, int] = (1, 2)):
    """:func:`random_panda_scene`'s scene for another named arm (``model``, from ``q0``): a
    15-30 cm line starting within 10 cm of the hand's start position (redrawn where it is out
    of reach); the boxes cut into a body between the second moving body and the last two
    (the middle of the chain), away from the bodies no joint or only the first joint moves
    (5 cm) and from the last two (2 j_min). Same returns."""
    from planner.robots import named_arm

    arm = named_arm(model)
    x0 = arm.end_effector(np.asarray(q0, float))
    joints = arm.body_joints
    moving = [b for b in range(len(joints)) if joints[b] >= 1]
    middle = moving[1:-2]

    def line(rng):
        start = x0 + rng.uniform(-0.1, 0.1, 3)
        d = rng.normal(size=3)
        return start, start + rng.uniform(0.15, 0.3) * d / np.linalg.norm(d)

    return _random_arm_scene(seed, model, list(q0), line,
                             lambda rng: int(rng.choice(middle)),
                             tuple(b for b in range(len(joints)) if joints[b] < 1),
                             tuple(moving[-2:]), j_min, boxes)


def _random_arm_scene(seed, model, q0, line, pick_body, base_bodies, hand_bodies, j_min,
                      boxes):
    from planner.errors import ProblemFileError
    from planner.geometry.polyhedra import polyhedron_distance, polyhedron_signed_distance
    from planner.problem import from_dict
    from planner.robots import named_arm
    from planner.rollout import rollout

    rng = np.random.default_rng(seed)
    arm = named_arm(model)
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * 0.5
    for _ in range(20):
        start, end = line(rng)
        duration = float(rng.uniform(2.0, 3.0))
        base = {"name": f"{model}-random-{seed}", "length_unit": "m",
                "robot": {"model": model, "q0": q0},
                "trajectory": {"start": start.round(4).tolist(), "end": end.round(4).tolist(),
                               "duration": round(duration, 3), "profile": "quintic",
                               "approach": 1.0},
                "avoidance": {"j_min": j_min},
                "simulation": {"duration": round(1.0 + duration + 0.5, 3)}}
        try:
            free = rollout(from_dict(base), engine="fused")
        except ProblemFileError:
            continue  # a line out of reach: redraw
        if not free.ok or free.summary().rms_error > 1e-3 or free.summary().failed:
            continue  # a line the defaults cannot follow even without obstacles: redraw
        t = free.t
        on_line = np.flatnonzero((t >= 1.0) & (t <= 1.0 + duration))
        checks = np.linspace(0, t.size - 1, 40).astype(int)
        sets = {k: arm.link_vertices(free.q[k]) for k in checks}
        q0_sets = arm.link_vertices(np.array(q0))
        obstacles, placed = [], []
        wanted = int(rng.integers(boxes[0], boxes[1] + 1))
        for _ in range(200):
            if len(obstacles) == wanted:
                break
            k = int(rng.choice(on_line))
            body = pick_body(rng)
            verts = arm.link_vertices(free.q[k])[body]
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
            size = rng.uniform(0.04, 0.15, 3)
            depth = float(rng.uniform(0.03, 0.06))
            # the box's corner nearest the body lies depth inside the body's support plane
            # along d, below its extreme vertex
            centre = verts[np.argmax(verts @ d)] - depth * d + np.sign(d) * size / 2
            if polyhedron_signed_distance(verts, centre + corners * size) > -0.02:
                continue  # it must cut at least 2 cm into the body's set
            velocity = (-d * rng.uniform(0.03, 0.08) if rng.random() < 0.3 else np.zeros(3))
            centre = centre - velocity * t[k]  # there at sample k
            box = centre + corners * size

            def gap(i, bodies, sets_of=sets, box=box, velocity=velocity, t=t):
                return min(polyhedron_distance(sets_of[i][b], box + velocity * t[i])
                           for b in bodies)

            if min(polyhedron_distance(v, box) for v in q0_sets) < 1.5 * j_min:
                continue
            if any(gap(i, base_bodies) < 0.05 or gap(i, hand_bodies) < 2 * j_min
                   for i in checks):
                continue
            if any(polyhedron_distance(box + velocity * t[i], other + v * t[i]) < 0.02
                   for other, v in placed for i in checks):
                continue  # keep the boxes apart: one obstacle each
            placed.append((box, velocity))
            entry = {"name": f"box {len(obstacles)}", "vertices": box.round(4).tolist()}
            if velocity.any():
                entry["velocity"] = velocity.round(4).tolist()
            obstacles.append(entry)
        if obstacles:
            return {**base, "obstacles": obstacles}, free
    raise RuntimeError(f"random_arm_scene: no scene drawn for seed {seed} ({model})")


def edited(data: dict, path: str, value=None, *, delete: bool = False) -> dict:
    """A deep copy of the problem dict ``data`` with the dotted key ``path`` set to ``value``
    (or deleted); numeric parts index lists (``"obstacles.0.velocity"``)."""
    data = copy.deepcopy(data)
    node, keys = data, path.split(".")
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node.setdefault(k, {})
    if delete:
        del node[keys[-1]]
    elif isinstance(node, list):
        node[int(keys[-1])] = value
    else:
        node[keys[-1]] = value
    return data
