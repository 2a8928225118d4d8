"""One small exception hierarchy for the whole library.

Every error a user can cause is an :class:`InputError` (also a ``ValueError``) whose message
names the argument, key or file at fault; numerical failures are :class:`SolverError` or
:class:`SimulationError` (also ``RuntimeError``). The CLI maps them to exit codes:
2 for bad input, 1 for anything else (3 is reserved for ``--fail-on-collision``).
"""

from __future__ import annotations


class PlannerError(Exception):
    """Base class of every error raised on purpose by planner."""


class InputError(PlannerError, ValueError):
    """A bad argument: the message starts with the argument's name."""


class ProblemFileError(InputError):
    """A bad problem file: the message reads ``file: key: what is wrong``."""

    def __init__(self, file: str, key: str, what: str) -> None:
        self.file = file
        self.key = key
        self.what = what
        super().__init__(f"{file}: {key}: {what}")


class SolverError(PlannerError, RuntimeError):
    """A solver did not report an optimal solution (names back-end, status and pair).

    ``pair`` is (link, obstacle) as API indices from 0; the message numbers both from 1.
    """

    def __init__(self, backend: str, status: str, pair: tuple[int, int] | None = None) -> None:
        self.backend = backend
        self.status = status
        self.pair = pair
        # Messages number links and obstacles from 1, as the paper does; ``pair`` keeps the
        # API's indices from 0.
        where = "" if pair is None else f" on link {pair[0] + 1}, obstacle {pair[1] + 1}"
        super().__init__(f"back-end {backend!r} returned status {status!r}{where}")


class SimulationError(PlannerError, RuntimeError):
    """A rollout could not go on (for example the state became non-finite)."""
