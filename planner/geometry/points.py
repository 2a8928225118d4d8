"""Point sets in R^p, p = 2 or 3: the validation every geometric function starts with."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from planner.errors import InputError

__all__ = ["as_points"]


def as_points(name: str, points: Any, *, dim: int | None = None) -> NDArray[np.float64]:
    """Return ``points`` as a float array of shape (s, p), p in {2, 3}, or raise.

    Args:
        name: argument name used in the error message.
        points: array-like of s points, each with p coordinates.
        dim: the required p, if the caller already knows it.

    Raises:
        InputError: empty set, wrong shape, p not in {2, 3}, p != dim, NaN or inf.
    """
    try:
        arr = np.array(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: not an array of numbers ({exc})") from None
    if arr.size == 0:
        raise InputError(f"{name}: empty point set")
    if arr.ndim != 2:
        raise InputError(f"{name}: expected an (s, p) array of points, got shape {arr.shape}")
    if arr.shape[1] not in (2, 3):
        raise InputError(f"{name}: points must have p = 2 or 3 coordinates, got {arr.shape[1]}")
    if dim is not None and arr.shape[1] != dim:
        raise InputError(f"{name}: points have {arr.shape[1]} coordinates, expected {dim}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise InputError(f"{name}: non-finite coordinate (NaN or inf) in point {bad}")
    return arr
