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


def test_ci_script_fails_on_a_virtual_loom_skip():
    text = (HERE.parent / ".ci" / "run").read_text()
    assert "export CI=true" in text and "Virtual Loom example data absent" in text and "fast suite:" in text
