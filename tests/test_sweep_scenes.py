"""planner.sweep.scenes: seeded scenes, the same in any process; invalid draws re-drawn."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from planner.errors import ProblemFileError
from planner.geometry import convex_hulls_intersect, polygon_distance
from planner.problem import build_arm, from_dict
from planner.sweep.scenes import draw_scene, run_hash, run_problem
from planner.sweep.spec import load_sweep, sweep_from_dict
from tests.sweeps import write_tiny


def _spec(**random):
    return sweep_from_dict({"name": "s", "base": "paper-fig4", "seed": 11, "scenes": 40,
                            "random": random})


BOX = {"count": [1, 2], "centre": [[140.0, 80.0], [250.0, 160.0]],
       "size": [[20.0, 10.0], [80.0, 50.0]]}

_HASHES = """
import json, sys
from planner.sweep.spec import load_sweep
from planner.sweep.scenes import draw_scene
spec = load_sweep(sys.argv[1])
print(json.dumps([draw_scene(spec, i).hash for i in range(spec.scenes)]))
"""


def test_the_same_seed_gives_the_same_scenes_in_another_process(tmp_path):
    path = write_tiny(tmp_path, scenes=6)
    spec = load_sweep(path)
    here = [draw_scene(spec, i).hash for i in range(6)]
    out = subprocess.run([sys.executable, "-c", _HASHES, str(path)], capture_output=True,
                         text=True, check=True, timeout=60,
                         env={"PYTHONHASHSEED": "12345", "PATH": "", **_pythonpath()})
    assert json.loads(out.stdout) == here
    assert len(set(here)) == 6


def _pythonpath() -> dict[str, str]:
    import os

    return {k: v for k, v in os.environ.items() if k in ("PYTHONPATH", "HOME")}


def test_another_seed_gives_other_scenes(tmp_path):
    a = load_sweep(write_tiny(tmp_path, seed=1, name="a.toml"))
    b = load_sweep(write_tiny(tmp_path, seed=2, name="b.toml"))
    assert draw_scene(a, 0).hash != draw_scene(b, 0).hash


def test_a_scene_does_not_depend_on_the_number_of_scenes_or_the_order(tmp_path):
    few = load_sweep(write_tiny(tmp_path, scenes=3, name="few.toml"))
    many = load_sweep(write_tiny(tmp_path, scenes=30, name="many.toml"))
    late = draw_scene(many, 2).hash
    draw_scene.cache_clear()
    assert draw_scene(few, 2).hash == late


def test_draws_stay_in_their_ranges_and_scenes_are_valid():
    spec = _spec(obstacles=BOX, line={"start": [[270.0, -10.0], [290.0, 10.0]],
                                      "end": [[260.0, 60.0], [300.0, 100.0]], "clearance": 3.0},
                 control={"frequency": [30.0, 50.0]})
    for i in range(25):
        scene = draw_scene(spec, i)
        v = dict(scene.values)
        assert 1 <= v["obstacles"] <= 2
        for j in range(1, v["obstacles"] + 1):
            assert 140 <= v[f"obstacle{j}_x"] <= 250 and 80 <= v[f"obstacle{j}_y"] <= 160
            assert 20 <= v[f"obstacle{j}_w"] <= 80 and 10 <= v[f"obstacle{j}_h"] <= 50
        assert 270 <= v["start_x"] <= 290 and 60 <= v["end_y"] <= 100
        assert 30 <= v["frequency"] <= 50
        problem = from_dict(json.loads(scene.problem_json))
        assert problem.control.frequency == v["frequency"]
        # valid: no obstacle over the arm at t = 0 (checked here with the geometric test) and
        # the line clear of every obstacle by the requested 3 mm
        links = build_arm(problem).link_vertices(np.asarray(problem.robot.q0))
        for obs in problem.obstacles:
            assert not any(convex_hulls_intersect(link / problem.scale, obs.vertices_at(0.0))
                           for link in links)
            line = np.array([problem.trajectory.start, problem.trajectory.end])
            assert polygon_distance(line, np.asarray(obs.vertices)) > 3.0


def test_invalid_draws_are_drawn_again_and_counted():
    # A region around the arm's start pose: many draws overlap a link at t = 0.
    spec = _spec(obstacles={"count": [1, 1], "centre": [[60.0, 0.0], [220.0, 80.0]],
                            "size": [[10.0, 10.0], [30.0, 30.0]]})
    scenes = [draw_scene(spec, i) for i in range(20)]
    assert sum(s.redraws for s in scenes) > 0
    assert all(sum(c for _, c in s.rejected) == s.redraws for s in scenes)
    assert any(key == "obstacles[].vertices" for s in scenes for key, _ in s.rejected)


def test_draws_that_are_never_valid_name_the_sweep_file():
    spec = sweep_from_dict({"name": "s", "base": "paper-fig4", "scenes": 2, "max_redraws": 5,
                            "random": {"obstacles": {"count": [1, 1],
                                                     "centre": [[141.0, 0.0], [141.0, 0.0]],
                                                     "size": [[20.0, 20.0], [20.0, 20.0]]}}},
                           source="never.toml")
    with pytest.raises(ProblemFileError, match=r"never\.toml: random: 6 draws in a row"):
        draw_scene(spec, 0)


def test_the_number_of_links_is_drawn_with_lengths_masses_and_angles():
    # Every draw builds a new arm (tens of ms): few scenes, and no obstacle to re-draw around.
    spec = sweep_from_dict({"name": "s", "base": "paper-fig4", "seed": 11, "scenes": 8,
                            "set": {"obstacles": [], "trajectory.start": [100.0, 0.0],
                                    "trajectory.end": [100.0, 20.0],
                                    "trajectory.approach": 0.2},
                            "random": {"robot": {"links": [2, 6], "lengths": [60.0, 90.0],
                                                 "masses": [0.5, 1.5],
                                                 "q0": ["-pi/3", "pi/3"]}}})
    counts = set()
    for i in range(8):
        v = dict(draw_scene(spec, i).values)
        n = v["links"]
        counts.add(n)
        problem = from_dict(json.loads(draw_scene(spec, i).problem_json))
        assert problem.robot.n == n
        assert all(60 <= x <= 90 for x in problem.robot.lengths)
        assert all(abs(q) <= np.pi / 3 for q in problem.robot.q0)
    assert len(counts) >= 3


def test_a_run_applies_its_grid_point_and_hashes_it(tmp_path):
    spec = load_sweep(write_tiny(tmp_path))
    s0, d0, p0 = run_problem(spec, 0)
    s1, d1, p1 = run_problem(spec, 1)
    assert s0.hash == s1.hash  # one scene, two grid points
    assert (p0.avoidance.metric, p0.avoidance.j_min) == ("describing", 0.05)
    assert (p1.avoidance.metric, p1.avoidance.j_min) == ("l1", 5.0)
    assert run_hash(d0, "auto") != run_hash(d1, "auto") != run_hash(d1, "plain")


def test_fig4_jmin_runs_the_first_scenes_of_fig4_metrics():
    # The same seed and draws: the same scenes, whose problems differ only by the sweep's name
    # (which the scene hash includes).
    metrics, jmin = load_sweep("fig4-metrics"), load_sweep("fig4-jmin")
    for i in (0, 1, 2):
        a, b = draw_scene(metrics, i), draw_scene(jmin, i)
        assert a.values == b.values and a.redraws == b.redraws
        pa, pb = json.loads(a.problem_json), json.loads(b.problem_json)
        assert (pa.pop("name"), pb.pop("name")) == ("fig4-metrics", "fig4-jmin")
        assert pa == pb
