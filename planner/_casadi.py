"""Low-overhead evaluation of CasADi Functions from NumPy (``Function.buffer``), and a way to
keep CasADi's solver chatter off stdout."""

from __future__ import annotations

import contextlib
import sys
import threading
from collections.abc import Iterator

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

    def bind_arg(self, i: int, array: NDArray[np.float64]) -> None:
        """Read input ``i`` from ``array`` (C-contiguous, ``args[i]``'s shape), e.g. another
        Buffered's result: one Function's outputs feed the next with no copy."""
        if array.shape != self.args[i].shape or not array.flags.c_contiguous:
            raise ValueError(f"input {i}: need a C-contiguous array of shape "
                             f"{self.args[i].shape}, got {array.shape}")
        self.args[i] = array
        self._buffer.set_arg(i, memoryview(array))

    def __call__(self) -> list[NDArray[np.float64]]:
        self._trigger()
        return self.results

    @property
    def failed(self) -> bool:
        """The last call's evaluation reported an error (its results are then not valid):
        generated code returns one where a native solver inside it failed."""
        return self._buffer.ret() != 0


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


class _ThreadMutedStream:
    """sys.stdout as it was, except that writes from muted threads are dropped."""

    def __init__(self, target) -> None:
        self.target = target

    def write(self, text: str) -> int:
        return len(text) if getattr(_MUTED, "depth", 0) else self.target.write(text)

    def __getattr__(self, name: str):
        return getattr(self.target, name)


_MUTED = threading.local()
_MUTE_LOCK = threading.Lock()
_MUTE_USERS = [0]


@contextlib.contextmanager
def casadi_output_muted() -> Iterator[None]:
    """Drop what CasADi prints to ``sys.stdout`` from this thread (CLP's "Clp0006I ..." lines:
    casadi's clp interface passes CLP a message handler at log level 1, with no option to
    lower it, and casadi's Python build writes its messages through ``sys.stdout``). Other
    threads' output goes through untouched, so a print elsewhere is never lost."""
    with _MUTE_LOCK:
        if _MUTE_USERS[0] == 0 and not isinstance(sys.stdout, _ThreadMutedStream):
            sys.stdout = _ThreadMutedStream(sys.stdout)
        _MUTE_USERS[0] += 1
    _MUTED.depth = getattr(_MUTED, "depth", 0) + 1
    try:
        yield
    finally:
        _MUTED.depth -= 1
        with _MUTE_LOCK:
            _MUTE_USERS[0] -= 1
            if _MUTE_USERS[0] == 0 and isinstance(sys.stdout, _ThreadMutedStream):
                sys.stdout = sys.stdout.target
