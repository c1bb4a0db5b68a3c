"""Tests reading the external Virtual Loom data skip with a reason naming it where it is absent, and
fail instead under CI (CI=true), so that a CI run cannot lose them silently."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _run(tmp_path, ci: bool):
    # a copy of this suite's conftest far from any shared/data folder: the data is absent there
    shutil.copy(HERE / "conftest.py", tmp_path / "conftest.py")
    (tmp_path / "test_needs_data.py").write_text(
        "import pytest\n\n@pytest.mark.virtual_loom\ndef test_reads_the_data():\n    assert False\n")
    env = {k: v for k, v in os.environ.items() if k != "CI"} | ({"CI": "true"} if ci else {})
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider", "-W",
                           "ignore::pytest.PytestUnknownMarkWarning", str(tmp_path)],
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)


def test_absent_data_skips_with_a_reason_outside_ci(tmp_path):
    r = _run(tmp_path, ci=False)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "1 skipped" in r.stdout and "Virtual Loom example data absent" in r.stdout


def test_absent_data_fails_under_ci(tmp_path):
    r = _run(tmp_path, ci=True)
    assert r.returncode != 0
    assert "CI must have it" in r.stdout


def _ci_run(tmp_path, pytest_output: str, pytest_status: int, check_status: int = 0):
    """.ci/run with its set-up lines removed and a stand-in for the test run (and for the
    references check, which exits with ``check_status``)."""
    script = (HERE.parent / ".ci" / "run").read_text()
    assert "python3 -m venv .venv" in script and ".venv/bin/pip install" in script
    script = script.replace("python3 -m venv .venv", "true")
    script = "\n".join("true" if ln.startswith(".venv/bin/pip install") else ln for ln in script.splitlines())
    (tmp_path / ".ci").mkdir(parents=True)
    (tmp_path / ".ci" / "run").write_text(script)
    fake = tmp_path / ".venv" / "bin" / "python"
    fake.parent.mkdir(parents=True)
    fake.write_text(f"#!/usr/bin/env bash\ncase \"$*\" in *'references --check'*) exit {check_status};; esac\n"
                    f"cat <<'OUT'\n{pytest_output}\nOUT\nexit {pytest_status}\n")
    fake.chmod(0o755)
    return subprocess.run(["bash", str(tmp_path / ".ci" / "run")], capture_output=True, text=True, timeout=60)


def test_ci_script_reports_the_duration_and_fails_on_a_virtual_loom_skip(tmp_path):
    ok = _ci_run(tmp_path / "ok", "12 passed", 0)
    assert ok.returncode == 0 and "fast suite:" in ok.stdout
    skipped = _ci_run(tmp_path / "skip", "SKIPPED [1] t.py:3: Virtual Loom example data absent: x\n"
                                         "11 passed, 1 skipped", 0)
    assert skipped.returncode == 1 and "were skipped" in skipped.stderr
    failed = _ci_run(tmp_path / "fail", "1 failed", 1)
    assert failed.returncode == 1
    stale = _ci_run(tmp_path / "stale", "12 passed", 0, check_status=1)
    assert stale.returncode == 1
