"""The ``isolated`` marker (tests/conftest.py): a test whose interpreter crashes fails by name and
the run goes on, with the module's other isolated tests and the ordinary ones."""
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

CASES = '''
import ctypes
import pytest

@pytest.mark.isolated
def test_before():
    assert 1 + 1 == 2

@pytest.mark.isolated
def test_crashes():
    ctypes.string_at(0)  # a segmentation fault

@pytest.mark.isolated
@pytest.mark.parametrize("x", [1, 2])
def test_after(x):
    assert x in (1, 2)

@pytest.mark.isolated
def test_fails_plainly():
    assert "expected" == "got"

def test_in_process():
    assert True
'''


def test_a_crash_fails_only_its_own_test(tmp_path):
    shutil.copy(HERE / "conftest.py", tmp_path / "conftest.py")
    (tmp_path / "test_cases.py").write_text(CASES)
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rf", "-p", "no:cacheprovider",
                           str(tmp_path)], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 1, out
    assert "2 failed, 4 passed" in out, out
    assert "FAILED test_cases.py::test_crashes" in out and "SIGSEGV" in out, out
    assert "FAILED test_cases.py::test_fails_plainly" in out and "'expected' == 'got'" in out, out
