"""Shared test configuration: a deterministic hypothesis profile for CI.

``ci`` (the default) derandomizes hypothesis, so every run draws the same examples and a failure
reproduces exactly; it keeps no example database and no deadline (the first call of a back-end
builds its solver). ``HYPOTHESIS_PROFILE=dev`` draws fresh random examples instead; ``triage``
is ``ci`` without shrinking (the first failing example of each test, fast).
"""

from __future__ import annotations

import os

from hypothesis import Phase, settings

settings.register_profile("ci", derandomize=True, deadline=None, database=None, print_blob=True)
settings.register_profile("dev", deadline=None)
settings.register_profile(
    "triage", parent=settings.get_profile("ci"), phases=[Phase.explicit, Phase.generate]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
