"""Shared test configuration: a deterministic hypothesis profile for CI, and a private cache.

``ci`` (the default) derandomizes hypothesis, so every run draws the same examples and a failure
reproduces exactly; it keeps no example database and no deadline (the first call of a back-end
builds its solver). ``HYPOTHESIS_PROFILE=dev`` draws fresh random examples instead; ``triage``
is ``ci`` without shrinking (the first failing example of each test, fast).

The compiled step libraries the tests build go to a folder of this test session
(``PLANNER_CACHE_DIR``), never to the user's own ``~/.cache/planner``: one folder shared by the
pytest-xdist workers of the session (the parent of their per-worker temporary folders), so a
problem compiled by one worker is loaded by the others. Writing it is safe from several
processes: a library is compiled to a per-process name and moved into place.
"""

from __future__ import annotations

import importlib.util
import os

import pytest
from hypothesis import Phase, settings

settings.register_profile("ci", derandomize=True, deadline=None, database=None, print_blob=True)
settings.register_profile("dev", deadline=None)
settings.register_profile(
    "triage", parent=settings.get_profile("ci"), phases=[Phase.explicit, Phase.generate]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


def pytest_addoption(parser: pytest.Parser) -> None:
    # Without pytest-timeout (it comes with the [dev] extra) its setting and mark are inert:
    # declared here so that pytest does not warn about them.
    if importlib.util.find_spec("pytest_timeout") is None:
        parser.addini("timeout", "per-test time limit (s); needs pytest-timeout")


def pytest_configure(config: pytest.Config) -> None:
    if importlib.util.find_spec("pytest_timeout") is None:
        config.addinivalue_line("markers", "timeout(seconds): needs pytest-timeout")


@pytest.fixture(scope="session", autouse=True)
def _session_compiled_cache(tmp_path_factory: pytest.TempPathFactory):
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):  # basetemp/popen-gwN: share the session's
        root = root.parent
    before = os.environ.get("PLANNER_CACHE_DIR")
    os.environ["PLANNER_CACHE_DIR"] = str(root / "planner-compiled")
    yield
    if before is None:
        os.environ.pop("PLANNER_CACHE_DIR", None)
    else:
        os.environ["PLANNER_CACHE_DIR"] = before
