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
