"""Under CI a skip that the allowlist does not name fails the run; a named one does not."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent


def _run(tmp_path, reason, ci=True, extra=()):
    (tmp_path / "test_one.py").write_text(
        "import pytest\n\n"
        "def test_fine():\n    assert True\n\n"
        f"def test_skipped():\n    pytest.skip({reason!r})\n")
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    if ci:
        env["CI"] = "true"
    env["PYTHONPATH"] = str(HERE) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "skip_guard",
                           "-p", "no:cacheprovider", *extra, str(tmp_path / "test_one.py")],
                          capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120)


@pytest.mark.parametrize("reason", ["PROJ's cct is not installed", "anything else"])
def test_an_unexpected_skip_fails_the_run_under_ci(tmp_path, reason):
    run = _run(tmp_path, reason)
    assert run.returncode == 1, run.stdout
    assert "1 unexpected skip(s) under CI:" in run.stdout and reason in run.stdout


def test_an_unexpected_skip_fails_a_run_on_xdist_workers_too(tmp_path):
    run = _run(tmp_path, "anything else", extra=("-n", "2"))
    assert run.returncode == 1 and "1 unexpected skip(s) under CI:" in run.stdout


def test_an_expected_skip_and_a_local_run_pass(tmp_path):
    assert _run(tmp_path, "cannot mount a read-only file system here (needs root)"
                ).returncode == 0
    assert _run(tmp_path, "anything else", ci=False).returncode == 0
