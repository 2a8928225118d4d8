"""The suite's own rules (tests/conftest.py): a per-test CPU budget, counted fairly."""

from __future__ import annotations

import shutil
from pathlib import Path

pytest_plugins = ["pytester"]

CONFTEST = Path(__file__).resolve().parent / "conftest.py"


def test_a_test_over_its_cpu_budget_fails_and_waiting_costs_nothing(pytester, monkeypatch):
    shutil.copy(CONFTEST, pytester.path / "conftest.py")
    pytester.makepyfile(test_budget="""
        import time

        def test_burns_cpu():
            end = time.process_time() + 0.6
            while time.process_time() < end:
                pass

        def test_waits():
            time.sleep(0.6)  # wall time, no CPU: a loaded machine must not fail it
    """)
    monkeypatch.setenv("PLANNER_TEST_CPU_LIMIT", "0.3")
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "--durations=2")
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.fnmatch_lines(["*test_burns_cpu used * s of CPU*over the suite's per-test "
                                 "limit of 0.3 s*", "*most CPU per test (limit 0.3 s)*"])
