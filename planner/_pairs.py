"""What every all-pairs clearance matrix offers (J of eq. 24, or D): the minimum and where."""

from __future__ import annotations

import numpy as np


class PairwiseMinimum:
    """Mixin for results holding ``values`` (n, K): one number per link i and obstacle j."""

    values: np.ndarray

    @property
    def argmin(self) -> tuple[int, int]:
        """(i, j) of the minimising link-obstacle pair; the first one on ties."""
        i, j = np.unravel_index(int(np.argmin(self.values)), self.values.shape)
        return int(i), int(j)

    @property
    def value(self) -> float:
        """The minimum over all pairs (eq. 24 for J; the arm's clearance for D)."""
        return float(self.values.min())
