"""A pytest plugin: under CI (``CI`` set), a skipped test fails the run unless its
reason is one :data:`EXPECTED_SKIPS` names, so a missing tool or package cannot pass
unseen. The Makefile's test commands print every skip's reason (``-rs``).

A skip the list names is one CI's machine may meet for reasons outside the project;
every other skip (a tool the CI script installs, a package the test extras bring)
is a defect of the set-up there.
"""
from __future__ import annotations

import os

import pytest

EXPECTED_SKIPS = {
    "cannot mount a read-only file system here":
        "the read-only folder needs a permitted mount, which a sandbox may not grant",
    "no package index to fetch the build backend from":
        "the wheel's build backend comes from a package index, which may be out of reach",
    "could not import 'scipy.odr'":
        "scipy.odr is deprecated and leaves SciPy; it is only a second opinion, the "
        "errors-in-variables checks run against tests/gauss_helmert_reference.py without it",
}

_unexpected: list[str] = []


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if not report.skipped or hasattr(report, "wasxfail"):
        return
    longrepr = report.longrepr
    reason = longrepr[2] if isinstance(longrepr, tuple) else str(longrepr)
    if not any(expected in reason for expected in EXPECTED_SKIPS):
        _unexpected.append(f"{report.nodeid}: {reason}")


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if not os.environ.get("CI") or not _unexpected or hasattr(session.config, "workerinput"):
        return
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter.write_line(f"{len(_unexpected)} unexpected skip(s) under CI:", red=True)
        for line in _unexpected:
            reporter.write_line(f"  {line}", red=True)
    session.exitstatus = pytest.ExitCode.TESTS_FAILED
