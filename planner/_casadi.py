"""Low-overhead evaluation of CasADi Functions from NumPy (``Function.buffer``)."""

from __future__ import annotations

import casadi as ca
import numpy as np
from numpy.typing import NDArray


class Buffered:
    """Calls a :class:`casadi.Function` on preallocated NumPy arrays (about 1 us a call).

    ``args[i]`` and ``results[i]`` are arrays of shape (cols, rows) for a (rows, cols) CasADi
    input or output: CasADi is column-major and the buffer needs C-contiguous memory, so each
    array holds the transpose. Write inputs in place, call, read outputs (overwritten by the
    next call: copy what must be kept).
    """

    def __init__(self, function: ca.Function) -> None:
        self.function = function
        self.args = [np.zeros(_shape(function.size_in(i))) for i in range(function.n_in())]
        self.results = [np.zeros(_shape(function.size_out(i))) for i in range(function.n_out())]
        self._buffer, self._trigger = function.buffer()
        for i, a in enumerate(self.args):
            self._buffer.set_arg(i, memoryview(a))
        for i, r in enumerate(self.results):
            self._buffer.set_res(i, memoryview(r))

    def __call__(self) -> list[NDArray[np.float64]]:
        self._trigger()
        return self.results


def _shape(size: tuple[int, int]) -> tuple[int, ...]:
    rows, cols = size
    return (rows,) if cols == 1 else (cols, rows)


def all_finite(*exprs: ca.SX | ca.MX) -> ca.SX | ca.MX:
    """1 where every entry of ``exprs`` is finite, else 0, as a CasADi expression.

    Through a sum, because CasADi's fmax/mmax (C's fmax) skip NaN: a NaN among finite
    entries would pass a max-based test. A sum of finite entries that overflows reads as
    non-finite, which only ever refuses, never accepts, a value.
    """
    total = sum(ca.sum1(ca.vec(e)) for e in exprs)
    return total - total == 0
