"""Scene numbers as inputs of the control step's Functions: one build serves a whole shape.

A scene's numbers (the desired line, the gains, J_min and the band and margin, obstacle
centroids, vertices and velocities, the posture reference) used to be constants inside the
CasADi expressions of the law (:func:`planner.control.control_law`) and the fused step
(:mod:`planner.step`), so that every scene built, and compiled, its own Functions (0.4 s
fused, 3-6 s compiled). Here each is a symbol: :class:`SceneParameters` hands out symbols
with the numbers' shapes and keeps the numbers, in the same order, as the vector the
Functions read at run time (their last input, ``scene``). What stays constant is the
*shape* of the problem: the arm, its dimension and unit, the number of obstacles and of
their vertices, the metric and the law, which tasks exist (a posture hold, an approach move,
a blended profile, an orientation held); :func:`planner.rollout.shape_key` names it, and one
set of Functions (one compiled library) serves every scene of it.
"""

from __future__ import annotations

import copy

import casadi as ca
import numpy as np

__all__ = ["SceneParameters", "column", "is_symbolic", "symbolic_copy"]


class SceneParameters:
    """Symbols for a scene's numbers, and the numbers themselves as one vector.

    ``add(name, value)`` returns an SX of ``value``'s shape (a scalar, a column for a 1-D
    array, a matrix for a 2-D one) and appends ``value`` (column-major) to :attr:`values`;
    :attr:`symbol` is every symbol stacked in the same order: a Function input.
    """

    def __init__(self) -> None:
        self._symbols: list[ca.SX] = []
        self._values: list[np.ndarray] = []
        self._layout: list[tuple[str, tuple[int, ...]]] = []

    def add(self, name: str, value) -> ca.SX:
        a = np.asarray(value, dtype=float)
        if a.ndim > 2:
            raise ValueError(f"{name}: at most two dimensions, got {a.shape}")
        sym = ca.SX.sym(name, max(a.size, 0))
        self._symbols.append(sym)
        self._values.append(a.ravel(order="F"))
        self._layout.append((name, a.shape))
        if a.ndim == 0:
            return sym[0]
        if a.ndim == 1:
            return sym
        return ca.reshape(sym, a.shape[0], a.shape[1])

    @property
    def size(self) -> int:
        return int(sum(v.size for v in self._values))

    @property
    def symbol(self) -> ca.SX:
        """Every symbol, stacked (size, 1)."""
        return ca.vertcat(*self._symbols) if self._symbols else ca.SX(0, 1)

    @property
    def values(self) -> np.ndarray:
        """The numbers in :attr:`symbol`'s order (size,)."""
        return np.concatenate(self._values) if self._values else np.zeros(0)

    @property
    def layout(self) -> tuple[tuple[str, tuple[int, ...]], ...]:
        """(name, shape) of every entry: what a Function built on these symbols expects."""
        return tuple(self._layout)


def is_symbolic(value) -> bool:
    """True for a CasADi expression (a parameter), False for a number."""
    return isinstance(value, (ca.SX, ca.MX))


def column(value):
    """``value`` as a CasADi column: a parameter as it is, numbers as a DM."""
    return value if is_symbolic(value) else ca.DM(value)


def symbolic_copy(obj, **fields):
    """A shallow copy of ``obj`` (a frozen dataclass too) with ``fields`` replaced, without
    running its validation: the numbers were validated in ``obj``, the copy holds their
    symbols."""
    new = copy.copy(obj)
    for name, value in fields.items():
        object.__setattr__(new, name, value)
    return new
