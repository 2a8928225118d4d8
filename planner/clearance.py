"""Batched clearance queries: an arm's J (eq. 16-18, 24) and D (eq. 23) at many configurations.

A sampling-based planner, a clearance map or a sweep asks about thousands of unrelated
configurations at once; :func:`clearance` answers them in one call::

    from planner.clearance import clearance
    from planner.problem import load

    c = clearance(load("paper-fig4"), q_batch)     # q_batch (K, n) in rad
    c.values          # (K, n, n_obstacles) paper J of every link-obstacle pair
    c.distance        # (K, n, n_obstacles) Euclidean D, in the problem's length unit
    c.argmin          # (K, 2) the pair (link, obstacle) with the smallest J at each q

Every configuration is solved cold (nothing carries over from one configuration, or one call,
to the next), so the answers are those of one :func:`planner.describing.describing_matrix` /
:func:`planner.distance.distance_matrix` call per configuration (tested to 1e-9), certified
the same way. J comes from :func:`planner.describing.describing_stack` (64 configurations per
CasADi call: one native daqp solve, an exact re-solve and the certificate per pair); D from
one :func:`~planner.distance.distance_matrix` call over all K n links.

Frames and units: a :class:`~planner.problem.Problem` gives the arm, its obstacles (at time
``t``) and its length unit, in which J is evaluated and D is returned (as the controller does:
the paper's J depends on the unit, see :mod:`planner.describing`); an arm object is used with
obstacles in its own unit (metres for :class:`~planner.robots.PlanarArm`). Points are in the
arm's base frame.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from planner._casadi import Buffered
from planner.describing import FORMS, describing_stack
from planner.errors import InputError
from planner.geometry import as_points

__all__ = ["ClearanceBatch", "clearance"]

_CHUNK = 256  # configurations per call of the mapped link-vertex Function


@dataclass(frozen=True)
class ClearanceBatch:
    """J and D of every link-obstacle pair at K configurations.

    Attributes:
        q: (K, n) the configurations (rad, relative joint angles, eq. 31).
        values: (K, n, n_obstacles) J_ij (``form`` "paper": the paper's J, dimensionless, in
            [0, 2]; "l1": the L1 distance, a length in ``unit``).
        distance: (K, n, n_obstacles) the Euclidean distance D_ij in ``unit`` (0 where the
            link meets the obstacle), or None when not asked for.
        link_points: (K, n, n_obstacles, 2) J's critical point on each link (eq. 35), zeros
            where J locates none (see :class:`planner.describing.DescribingMatrix`).
        form: the LP form of J.
        unit: the length unit of D, of the critical points and of the coordinates J saw.
    """

    q: NDArray[np.float64]
    values: NDArray[np.float64]
    distance: NDArray[np.float64] | None
    link_points: NDArray[np.float64]
    form: str
    unit: str

    @property
    def value(self) -> NDArray[np.float64]:
        """(K,) the smallest J over all pairs at each configuration (eq. 24)."""
        return self.values.reshape(self.values.shape[0], -1).min(axis=1)

    @property
    def argmin(self) -> NDArray[np.int64]:
        """(K, 2) (link, obstacle) of the smallest J at each configuration; first on ties."""
        return _argmin(self.values)

    @property
    def min_distance(self) -> NDArray[np.float64]:
        """(K,) the arm's clearance: the smallest D over all pairs (raises without D)."""
        return self._distance().reshape(self.values.shape[0], -1).min(axis=1)

    @property
    def argmin_distance(self) -> NDArray[np.int64]:
        """(K, 2) (link, obstacle) of the smallest D at each configuration."""
        return _argmin(self._distance())

    def _distance(self) -> NDArray[np.float64]:
        if self.distance is None:
            raise InputError("distance: this batch was computed with distance=False")
        return self.distance


def _argmin(values: NDArray[np.float64]) -> NDArray[np.int64]:
    flat = values.reshape(values.shape[0], -1).argmin(axis=1)
    return np.stack(np.unravel_index(flat, values.shape[1:]), axis=1)


@functools.lru_cache(maxsize=16)
def _vertex_map(arm: Any, chunk: int) -> Buffered:
    """The arm's link-vertex Function over ``chunk`` configurations in one call."""
    return Buffered(arm.functions.link_vertices.map(chunk, "serial"))


def link_vertex_stack(arm: Any, q: NDArray[np.float64]) -> NDArray[np.float64]:
    """(K, n, v, 2) link vertex sets of ``arm`` at the K configurations ``q`` (arm's unit)."""
    count, n, v = q.shape[0], arm.n, arm.vertices_per_link
    out = np.empty((count, n, v, 2))
    chunk = min(_CHUNK, count)
    buf = _vertex_map(arm, chunk)
    for start in range(0, count, chunk):
        stop = min(start + chunk, count)
        block = q[start:stop]
        if stop - start < chunk:
            block = np.concatenate([block, np.repeat(block[-1:], chunk - (stop - start), 0)])
        buf.args[0][:] = block.reshape(buf.args[0].shape)
        # one (2, n v) output per configuration, side by side: (chunk n v, 2) C-ordered
        out[start:stop] = buf()[0].reshape(chunk, n, v, 2)[: stop - start]
    return out


def clearance(
    source: Any, q: Any, *, obstacles: Sequence[Any] | None = None, form: str = "paper",
    distance: bool = True, t: float = 0.0, compiled: bool = False,
) -> ClearanceBatch:
    """J and D of every link-obstacle pair of an arm at K configurations, in one call.

    Args:
        source: a :class:`planner.problem.Problem` (its arm, obstacles at time ``t`` and
            length unit) or an arm object with ``functions.link_vertices``, ``n`` and
            ``vertices_per_link`` (e.g. :class:`planner.robots.PlanarArm`; then pass
            ``obstacles`` in the arm's unit).
        q: (K, n) joint angles (rad), or one configuration (n,).
        obstacles: convex point sets (k_j, 2); default the problem's. With a problem they are
            in its length unit.
        form: ``"paper"`` (eq. 16-18 as printed) or ``"l1"``.
        distance: also compute D (the slower part: see the README's Speed section).
        t: time (s) at which the problem's obstacles are taken (they may move).
        compiled: J's Functions as generated C (:func:`planner.describing.describing_stack`;
            needs a C compiler, compiles once per shape, seconds, then cached on disk).

    Returns:
        The :class:`ClearanceBatch`.

    Raises:
        InputError: a bad ``q`` (shape, non-finite), bad obstacles or form, no obstacles
            (each message names the argument).
        SolverError: as :func:`planner.describing.describing_matrix`.
    """
    from planner.problem import Problem, build_arm

    if form not in FORMS:
        raise InputError(f"form: must be one of {FORMS}, got {form!r}")
    if isinstance(source, Problem):
        arm, scale, unit = build_arm(source), source.scale, source.length_unit
        if obstacles is None:
            obstacles = [o.vertices_at(t) for o in source.obstacles]
    elif hasattr(source, "functions") and hasattr(source, "vertices_per_link"):
        arm, scale, unit = source, 1.0, "m"
    else:
        raise InputError(f"source: expected a Problem or an arm, got {type(source).__name__}")
    if obstacles is None or len(obstacles) == 0:
        raise InputError("obstacles: need at least one obstacle (the problem has none)")
    fs = [as_points(f"obstacles[{j}]", f, dim=2) for j, f in enumerate(obstacles)]
    try:
        qs = np.array(q, dtype=np.float64, ndmin=2)
    except (TypeError, ValueError):
        raise InputError("q: not an array of numbers") from None
    if qs.ndim != 2 or qs.shape[1] != arm.n or qs.shape[0] == 0:
        raise InputError(f"q: expected a (K, {arm.n}) array of joint angles, got shape "
                         f"{np.shape(q)}")
    if not np.isfinite(qs).all():
        bad = int(np.flatnonzero(~np.isfinite(qs).all(axis=1))[0])
        raise InputError(f"q: non-finite joint angle in configuration {bad}")
    links = link_vertex_stack(arm, qs) / scale
    j = describing_stack(links, fs, form=form, compiled=compiled)
    d = None
    if distance:
        from planner.distance import distance_matrix

        count, n, v, _ = links.shape
        m = distance_matrix(list(links.reshape(count * n, v, 2)), fs)
        d = m.values.reshape(count, n, len(fs))
    return ClearanceBatch(qs, j.values, d, j.link_points, form, unit)
