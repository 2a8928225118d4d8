"""planner.rollout: the paper's scenarios end to end, checked geometrically from the CSV.

Collision-freeness is judged by forward kinematics typed here (eq. 31) and the geometric
hull tests of planner.geometry, never by the J or D that the controller used.
"""

from __future__ import annotations

import csv
import dataclasses
import math

import numpy as np
import pytest

from planner.errors import InputError
from planner.geometry import convex_hulls_intersect, polygon_distance
from planner.problem import load
from planner.rollout import read_csv_header, rollout, write_csv

SCENES = ["paper-fig3", "paper-fig4", "five-link-two-obstacles"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = {}
    folder = tmp_path_factory.mktemp("runs")
    for name in SCENES:
        p = load(name)
        on, off = rollout(p), rollout(p, avoidance=False)
        out[name] = (p, on, off, write_csv(on, folder / f"{name}.csv"))
    return out


def read_csv(path):
    """The csv module's reading, as the README gives it: skip the "#" lines."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(line for line in fh if not line.startswith("#")))
    return rows[0], np.array(rows[1:], dtype=float)


def typed_joints(lengths, q):
    """Eq. 31 typed: joint positions of a planar arm with relative angles."""
    ang = np.cumsum(q)
    steps = np.column_stack([lengths * np.cos(ang), lengths * np.sin(ang)])
    return np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])


def geometric_check(problem, header, data):
    """(collided, min clearance) recomputed from the CSV's t and joint angles alone."""
    n = problem.robot.n
    t = data[:, header.index("t")]
    q = data[:, [header.index(f"q{i + 1}") for i in range(n)]]
    lengths = np.asarray(problem.robot.lengths)
    hit, best = False, math.inf
    for k in range(0, len(t), 5):
        joints = typed_joints(lengths, q[k])
        for obs in problem.obstacles:
            verts = obs.vertices_at(t[k])
            for i in range(n):
                seg = joints[i : i + 2]
                if convex_hulls_intersect(seg, verts, tol=0.0):
                    hit = True
                best = min(best, polygon_distance(seg, verts))
    return hit, best


@pytest.mark.parametrize("name", SCENES)
def test_avoidance_keeps_every_link_off_every_obstacle(runs, name):
    problem, on, _, path = runs[name]
    header, data = read_csv(path)
    hit, best = geometric_check(problem, header, data)
    assert not hit and best > 0.0
    assert on.ok and not on.collided and on.summary().min_clearance > 0.0


@pytest.mark.parametrize("name", SCENES)
def test_without_avoidance_the_same_problem_collides(runs, name):
    problem, _, off, _ = runs[name]
    assert off.collided
    hit, _ = geometric_check(problem, off.columns(), off.rows())
    assert hit


@pytest.mark.parametrize("name", ["paper-fig3", "paper-fig4"])
def test_paper_scenes_track_the_line_within_one_millimetre_rms(runs, name):
    _, on, off, _ = runs[name]
    assert on.summary().rms_error < 1.0  # mm, after the first 0.2 s
    assert off.summary().rms_error < 1.0


def test_csv_has_the_documented_columns_and_matches_forward_kinematics(runs):
    problem, on, _, path = runs["paper-fig4"]
    header, data = read_csv(path)
    n = problem.robot.n
    assert header == (["t"] + [f"q{i}" for i in range(1, n + 1)]
                      + [f"dq{i}" for i in range(1, n + 1)]
                      + [f"tau{i}" for i in range(1, n + 1)]
                      + ["x", "y", "x_d", "y_d", "J", "clearance", "active"])
    assert data.shape == (len(on.t), len(header)) == (1701, 3 * n + 8)
    assert np.allclose(np.diff(data[:, 0]), 1e-3)
    q = data[:, 1 : n + 1]
    ee = np.array([typed_joints(np.asarray(problem.robot.lengths), qk)[-1] for qk in q])
    assert np.allclose(ee, data[:, [header.index("x"), header.index("y")]], atol=1e-6)
    assert np.all((data[:, header.index("J")] >= 0) & (data[:, header.index("J")] <= 2))
    assert set(np.unique(data[:, -1])) <= set(range(problem.robot.n + 1))
    assert np.all(np.isfinite(data))


def test_rollout_is_a_pure_function_of_its_problem(runs):
    problem, on, _, _ = runs["paper-fig4"]
    again = rollout(problem)
    assert np.array_equal(again.q, on.q) and np.array_equal(again.tau, on.tau)


def test_moving_obstacle_is_checked_where_it_is_at_each_instant(runs):
    problem, on, _, _ = runs["five-link-two-obstacles"]
    moving = [o for o in problem.obstacles if any(o.velocity)]
    assert moving
    k = len(on.t) - 1
    seg_d = min(polygon_distance(link, o.vertices_at(on.t[k])) for link in on.link_vertices[k]
                for o in problem.obstacles)
    assert on.clearance[k] == pytest.approx(seg_d, abs=1e-9)


def test_diverging_simulation_stops_and_keeps_what_it_computed():
    p = load("paper-fig4")
    wild = p.replace(control=dataclasses.replace(p.control, frequency=4000.0))
    traj = rollout(wild)
    assert traj.status == "diverged" and "non-finite" in traj.message
    assert 0 < len(traj.t) < 1701 and np.all(np.isfinite(traj.rows()))


def test_interrupt_returns_the_partial_trajectory():
    p = load("paper-fig4")

    def stop(k, total):
        if k == 50:
            raise KeyboardInterrupt

    traj = rollout(p, progress=stop)
    assert traj.status == "interrupted" and len(traj.t) == 50


def test_csv_write_is_atomic_and_leaves_the_old_file_on_failure(runs, tmp_path, monkeypatch):
    _, on, _, _ = runs["paper-fig4"]
    target = tmp_path / "out.csv"
    target.write_text("previous good file\n")

    with pytest.raises(InputError, match="does not exist"):
        write_csv(on, tmp_path / "no" / "such" / "out.csv")

    def broken_columns():
        raise RuntimeError("disk full")  # fails after the temporary file was opened

    monkeypatch.setattr(type(on), "columns", lambda self: broken_columns())
    with pytest.raises(RuntimeError):
        write_csv(on, target)
    assert target.read_text() == "previous good file\n"
    assert [p.name for p in tmp_path.iterdir()] == ["out.csv"]


def test_distance_metric_avoids_and_its_d_matches_the_geometric_clearance():
    p = load("five-link-two-obstacles")
    p = p.replace(avoidance=dataclasses.replace(p.avoidance, metric="distance", j_min=0.03))
    traj = rollout(p)
    assert traj.ok and not traj.collided
    # D from the QP of planner.distance against the closed form of planner.geometry
    assert np.max(np.abs(traj.J - traj.clearance)) < 1e-9


@pytest.mark.parametrize("engine", ["plain", "fused"])
def test_rollouts_in_threads_are_the_serial_rollout(engine, runs):
    # Dask's default scheduler runs tasks in threads: a rollout must share no buffers.
    import threading

    problem, on, _, _ = runs["paper-fig4"]
    out: dict[int, object] = {}

    def work(i: int) -> None:
        out[i] = rollout(problem, engine=engine)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(out) == 3
    for traj in out.values():
        assert traj.ok
        np.testing.assert_allclose(traj.q, on.q, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(traj.active, on.active)


def test_outputs_get_the_permissions_of_a_plain_open(runs, tmp_path):
    import os
    import stat

    _, on, _, _ = runs["paper-fig4"]
    old = os.umask(0o022)
    try:
        out = on.to_csv(tmp_path / "t.csv")
        plain = tmp_path / "plain.txt"
        plain.write_text("x")
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == stat.S_IMODE(plain.stat().st_mode) == 0o644


@pytest.mark.parametrize("name", ["paper-fig4", "five-link-two-obstacles"])
def test_csv_says_its_length_unit_problem_and_avoidance(runs, name):
    problem, on, _, path = runs[name]
    meta = read_csv_header(path)
    assert meta["problem"] == problem.name and meta["source"] == problem.source
    assert meta["length_unit"] == problem.length_unit
    assert f"x {problem.length_unit}" in meta["units"]
    assert f"clearance {problem.length_unit}" in meta["units"]
    assert f"j_min {problem.avoidance.j_min:g}" in meta["avoidance"]
    assert meta["avoidance"].startswith("on, metric " + problem.avoidance.metric)
    assert meta["status"] == "completed"
    header, data = read_csv(path)
    assert data.shape == (len(on.t), len(header))


def test_csv_reads_in_one_pandas_call(runs):
    pandas = pytest.importorskip("pandas", reason="pandas is not a dependency; the csv module "
                                 "reading is tested in test_csv_says_its_length_unit_...")
    _, on, _, path = runs["paper-fig4"]
    frame = pandas.read_csv(path, comment="#")  # the call the README gives
    assert list(frame.columns) == on.columns() and len(frame) == len(on.t)
    np.testing.assert_allclose(frame["clearance"], on.clearance, rtol=1e-9)


def test_a_run_without_avoidance_records_avoidance_off(runs):
    # plots label a run "avoidance on/off" from its trajectory's problem
    _, on, off, _ = runs["paper-fig4"]
    assert on.problem.avoidance.enabled and not off.problem.avoidance.enabled
    assert rollout(off.problem, avoidance=True).problem.avoidance.enabled


def test_summary_names_the_link_and_obstacle_that_touched_and_when(runs):
    problem, _, off, _ = runs["paper-fig4"]
    s = off.summary()
    assert s.collided and s.contacts
    first = s.contacts[0]
    assert first.first == s.first_contact and first.obstacle == problem.obstacles[0].name
    # checked against the typed kinematics: the link named (from 1) is the one in contact
    k = int(np.flatnonzero(off.t == first.first)[0])
    joints = typed_joints(np.asarray(problem.robot.lengths), off.q[k])
    seg = joints[first.link - 1 : first.link + 1]
    assert polygon_distance(seg, problem.obstacles[0].vertices_at(off.t[k])) <= 1e-9
    before = typed_joints(np.asarray(problem.robot.lengths), off.q[k - 1])  # no contact yet
    assert all(polygon_distance(before[i : i + 2], problem.obstacles[0].vertices_at(off.t[k - 1]))
               > 0 for i in range(problem.robot.n))
    assert first.last >= first.first and first.duration > 0
    assert not runs["paper-fig4"][1].summary().contacts


def test_the_papers_constant_velocity_line_starts_without_a_torque_spike(runs):
    # Fig. 4 starts at 50 mm/s from rest, Fig. 3's line at the end of a quintic approach:
    # unblended, tau(0) was the run's largest torque (1.13 N m) and Fig. 3's torque jumped by
    # 1.0 N m in one sample at the switch (t = 1.0 s).
    _, _, off4, _ = runs["paper-fig4"]
    assert np.abs(off4.tau[0]).max() < 0.01 * np.abs(off4.tau).max()
    _, _, off3, _ = runs["paper-fig3"]
    jumps = np.abs(np.diff(off3.tau, axis=0)).max(axis=1)
    switch = (off3.t[1:] > 0.95) & (off3.t[1:] < 1.05)
    assert jumps[switch].max() < 0.1 * np.abs(off3.tau).max()
