import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

import mitsuba_fabric  # noqa: F401  (keeps the LLVM selection explicit; the start-up hook does it too)

# The external Virtual Loom example data lies beside the checkout (../shared/data), read-only; some
# checkouts carry it inside instead (shared/data). CI has it: there a test marked ``virtual_loom``
# fails instead of skipping when it is absent (and .ci/run also fails on such a skip).
_CANDIDATES = [Path(__file__).resolve().parents[k] / "shared" / "data" for k in (2, 1)]
SHARED = next((c for c in _CANDIDATES if c.is_dir()), _CANDIDATES[0])
VIRTUAL_LOOM_ESPOLIN = SHARED / "virtual-loom-espolin"
VIRTUAL_LOOM_ABSENT = (f"Virtual Loom example data absent: expected at {VIRTUAL_LOOM_ESPOLIN} "
                       "(../shared/data beside the checkout; present in CI)")


def pytest_runtest_setup(item):
    if item.get_closest_marker("virtual_loom") and not VIRTUAL_LOOM_ESPOLIN.is_dir():
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(VIRTUAL_LOOM_ABSENT + " -- CI must have it", pytrace=False)
        pytest.skip(VIRTUAL_LOOM_ABSENT)


@pytest.fixture(scope="module")
def mi():
    """Mitsuba in the llvm_ad_rgb variant with every mitsuba-fabric plugin registered."""
    return mitsuba_fabric.set_variant("llvm_ad_rgb")


@pytest.fixture(scope="module")
def gl_ctx():
    """An OpenGL 3.3 context for the real-time port (EGL; Mesa llvmpipe without a GPU). Skips
    where none can be made, except in CI, where the port's tests must run."""
    mitsuba_fabric.set_variant("llvm_ad_rgb")
    from mitsuba_fabric import FabricError
    from mitsuba_fabric.realtime.renderer import create_context
    try:
        c = create_context()
    except FabricError as e:
        if os.environ.get("CI") == "true":
            raise
        pytest.skip(str(e))
    yield c
    c.release()


# ----------------------------------------------------------------------------------------------
# Tests marked ``isolated`` run in a child interpreter, so that a crash of the JIT-compiled code
# (a segmentation fault takes the whole interpreter down) fails that test, by name, instead of
# ending the run without a summary. The isolated tests of one module run together in one child;
# after a crash the child is restarted for the tests that had not run yet.

_CHILD_OPTION = "--isolated-child-log"


_child_log_path = None  # set in a child: where it writes each test's outcome


def pytest_addoption(parser):
    parser.addoption(_CHILD_OPTION, default=None, help=argparse.SUPPRESS)


def pytest_configure(config):
    global _child_log_path
    config.addinivalue_line("markers", "isolated: run in a child interpreter (a crash fails the test, "
                                       "it does not end the run)")
    config._isolated_results = {}
    _child_log_path = config.getoption(_CHILD_OPTION)


def pytest_runtest_logreport(report):
    """In a child: append each test's outcome to the log the parent reads."""
    if _child_log_path is None or (report.when != "call" and report.outcome == "passed"):
        return
    with open(_child_log_path, "a") as f:
        f.write(json.dumps({"nodeid": report.nodeid, "when": report.when, "outcome": report.outcome,
                            "text": report.longreprtext if report.failed else ""}) + "\n")


def _run_children(item):
    """Run every isolated test of ``item``'s module that has no result yet; fill the results."""
    config = item.config
    results = config._isolated_results
    todo = [i.nodeid for i in item.session.items
            if i.get_closest_marker("isolated") and i.module is item.module and i.nodeid not in results]
    root = str(config.rootpath)
    while todo:
        with tempfile.NamedTemporaryFile("r", suffix=".jsonl", delete=False) as log:
            path = log.name
        cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-o", "addopts=",
               "--rootdir", root, f"{_CHILD_OPTION}={path}", *todo]
        proc = subprocess.run(cmd, cwd=root, capture_output=True, text=True)
        with open(path) as f:
            lines = [json.loads(x) for x in f if x.strip()]
        os.unlink(path)
        for rec in lines:
            prev = results.get(rec["nodeid"])
            if prev is None or prev["outcome"] == "passed":
                results[rec["nodeid"]] = rec
        done = {r["nodeid"] for r in lines if r["when"] == "call" or r["outcome"] != "passed"}
        remaining = [n for n in todo if n not in done]
        if proc.returncode < 0 or (remaining and proc.returncode not in (0, 1)):
            if not remaining:
                break
            crashed = remaining[0]  # tests run in order: the first without a result died
            sig = -proc.returncode if proc.returncode < 0 else None
            how = (f"signal {sig} ({signal.Signals(sig).name})" if sig else f"exit status {proc.returncode}")
            tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-30:])
            results[crashed] = {"nodeid": crashed, "when": "call", "outcome": "crashed",
                                "text": f"the child interpreter running this test died: {how}\n{tail}"}
            todo = remaining[1:]
        else:
            for n in remaining:  # deselected or not collected in the child: say so
                results[n] = {"nodeid": n, "when": "call", "outcome": "failed",
                              "text": "not run in the child interpreter:\n" + (proc.stdout + proc.stderr)[-3000:]}
            todo = []


@pytest.hookimpl(tryfirst=True)
def pytest_pyfunc_call(pyfuncitem):
    if _child_log_path is not None or not pyfuncitem.get_closest_marker("isolated"):
        return None
    results = pyfuncitem.config._isolated_results
    if pyfuncitem.nodeid not in results:
        _run_children(pyfuncitem)
    rec = results[pyfuncitem.nodeid]
    if rec["outcome"] == "skipped":
        pytest.skip(rec["text"].strip().splitlines()[-1] if rec["text"] else "skipped in the child")
    if rec["outcome"] != "passed":
        pytest.fail(f"[isolated child] {rec['text']}", pytrace=False)
    return True


# ----------------------------------------------------------------------------------------------
# With MITSUBA_FABRIC_KERNEL_LOG=FILE, every test (children included) appends a line to FILE:
# its node id, wall time, and the kernels it compiled (Dr.Jit kernel history: neither a memory nor
# a disk cache hit) with their LLVM back-end time. scripts/kernel_report.py summarises the file.

_KERNEL_LOG = os.environ.get("MITSUBA_FABRIC_KERNEL_LOG")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    if not _KERNEL_LOG:
        yield
        return
    import time
    import drjit as dr
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    dr.kernel_history()  # drop what earlier code recorded
    t0 = time.perf_counter()
    yield
    wall = time.perf_counter() - t0
    compiled = [k for k in dr.kernel_history() if "hash" in k and not k.get("cache_hit") and not k.get("cache_disk")]
    with open(_KERNEL_LOG, "a") as f:
        f.write(json.dumps({"nodeid": item.nodeid, "wall_s": wall, "kernels": len(compiled),
                            "backend_s": sum(k.get("backend_time", 0.0) for k in compiled) / 1000.0,
                            "codegen_s": sum(k.get("codegen_time", 0.0) for k in compiled) / 1000.0,
                            "pid": os.getpid()}) + "\n")
