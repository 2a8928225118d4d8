"""Shared test configuration: a deterministic hypothesis profile for CI, and a private cache.

``ci`` (the default) derandomizes hypothesis, so every run draws the same examples and a failure
reproduces exactly; it keeps no example database and no deadline (the first call of a back-end
builds its solver). ``HYPOTHESIS_PROFILE=dev`` draws fresh random examples instead; ``triage``
is ``ci`` without shrinking (the first failing example of each test, fast).

Every test gets at most ``PLANNER_TEST_CPU_LIMIT`` (default 30) seconds of CPU, its setup and
call together, counted in the test's process and in the child processes it waited for (a
notebook's kernel, the C compiler): past that it fails, whatever the outcome of its asserts.
CPU time, not wall time, so that the bound means the same on an idle machine and on one shared
with other jobs; pytest-timeout (``timeout`` in pyproject.toml) bounds the wall time as well,
looser, against hangs. ``--durations=N`` also lists the N tests that used the most CPU.

The compiled step libraries the tests build go to a folder of this test session
(``PLANNER_CACHE_DIR``), never to the user's own ``~/.cache/planner``: one folder shared by the
pytest-xdist workers of the session (the parent of their per-worker temporary folders), so a
problem compiled by one worker is loaded by the others. Writing it is safe from several
processes: a library is compiled to a per-process name and moved into place.
"""

from __future__ import annotations

import importlib.util
import os
import time

import pytest

try:
    import resource
except ImportError:  # pragma: no cover (Windows: the children's CPU is not counted)
    resource = None
from hypothesis import Phase, settings

# One BLAS thread per process, set before NumPy is imported (pytest and hypothesis do not
# import it; the notebooks' kernels inherit it): the package's matrices are small, and on 2
# cores shared by the pytest-xdist workers OpenBLAS threads only spin (measured: a 4099 x 3
# by 3 x 45 product in planner.verdict 36x slower, and their spinning counted as the tests'
# CPU). Dask's workers set the same for a sweep.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

settings.register_profile("ci", derandomize=True, deadline=None, database=None, print_blob=True)
settings.register_profile("dev", deadline=None)
settings.register_profile(
    "triage", parent=settings.get_profile("ci"), phases=[Phase.explicit, Phase.generate]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


def pytest_addoption(parser: pytest.Parser) -> None:
    # Without pytest-timeout (it comes with the [dev] extra) its settings are inert: declared
    # here so that pytest does not warn about them.
    if importlib.util.find_spec("pytest_timeout") is None:
        parser.addini("timeout", "per-test wall-time limit (s); needs pytest-timeout")
        parser.addini("timeout_method", "how pytest-timeout stops a test")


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


CPU_LIMIT = float(os.environ.get("PLANNER_TEST_CPU_LIMIT", "30"))
_CPU = pytest.StashKey[float]()


def _cpu_seconds() -> float:
    """CPU time of this process (all threads) and of its waited-for children (s)."""
    used = time.process_time()
    if resource is not None:
        children = resource.getrusage(resource.RUSAGE_CHILDREN)
        used += children.ru_utime + children.ru_stime
    return used


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_setup(item: pytest.Item):
    start = _cpu_seconds()
    yield
    item.stash[_CPU] = item.stash.get(_CPU, 0.0) + _cpu_seconds() - start


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item: pytest.Item):
    start = _cpu_seconds()
    yield
    item.stash[_CPU] = item.stash.get(_CPU, 0.0) + _cpu_seconds() - start


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    outcome = yield
    report = outcome.get_result()
    if report.when != "call":
        return
    used = item.stash.get(_CPU, 0.0)
    report.user_properties.append(("cpu_seconds", used))
    if used > CPU_LIMIT and report.passed:
        report.outcome = "failed"
        report.longrepr = (f"{item.nodeid} used {used:.1f} s of CPU (setup and call): over the "
                           f"suite's per-test limit of {CPU_LIMIT:g} s (tests/conftest.py)")


def pytest_terminal_summary(terminalreporter, exitstatus, config: pytest.Config) -> None:
    count = config.getoption("durations", None)
    if not count:
        return
    used = [(dict(r.user_properties).get("cpu_seconds", 0.0), r.nodeid)
            for key in ("passed", "failed", "xfailed", "xpassed")
            for r in terminalreporter.stats.get(key, [])
            if getattr(r, "when", None) == "call"]
    terminalreporter.write_sep("=", f"most CPU per test (limit {CPU_LIMIT:g} s)")
    for seconds, nodeid in sorted(used, reverse=True)[:count]:
        terminalreporter.write_line(f"{seconds:7.2f}s cpu  {nodeid}")
