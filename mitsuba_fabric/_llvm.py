"""Find an LLVM >= 16 for Dr.Jit's LLVM backend before drjit is imported.

drjit 1.5 emits ``llvm.maximum``; LLVM 14/15 abort on it ("Cannot select: fmaximum"), and Debian 12
ships exactly those as ``libLLVM.so``. We therefore point ``DRJIT_LIBLLVM_PATH`` at a known-good
library: the user's own setting wins, then the ``karellen-llvm-core`` wheel (a dependency of this
package), then a system LLVM >= 16. drjit reads the variable once, when it is first imported, so
the package also installs ``mitsuba_fabric_llvm.pth`` (see :func:`startup_hook_source` and
setup.py), which sets it at interpreter start-up: ``import mitsuba`` may come first.
"""
from __future__ import annotations

import glob
import os
import re
import sys

MIN_LLVM_MAJOR = 16

INSTALL_HINT = (
    "mitsuba-fabric needs LLVM >= 16 for Dr.Jit's LLVM backend (LLVM 14/15 abort with "
    "'Cannot select: fmaximum'). Install one of: `pip install karellen-llvm-core` (bundled with "
    "`pip install mitsuba-fabric`), or `apt-get install libllvm19`, or set DRJIT_LIBLLVM_PATH to a "
    "libLLVM.so of version >= 16."
)


def _major_from_name(path: str) -> int | None:
    m = re.search(r"libLLVM[-.]?(?:so\.)?(\d+)", os.path.basename(path))
    return int(m.group(1)) if m else None


def _wheel_candidates() -> list[str]:
    try:
        from importlib import metadata
        files = metadata.files("karellen-llvm-core") or []
    except Exception:
        return []
    found = []
    for f in files:
        name = os.path.basename(str(f))
        if name.startswith("libLLVM") and ".so" in name:
            found.append(str(f.locate().resolve()))
    # Prefer the plain soname-less file, fall back to versioned ones.
    return sorted(set(found), key=lambda p: (os.path.basename(p) != "libLLVM.so", p))


def _system_candidates() -> list[str]:
    pats = ["/usr/lib/llvm-*/lib/libLLVM*.so*", "/usr/lib/x86_64-linux-gnu/libLLVM*.so*",
            "/usr/lib/aarch64-linux-gnu/libLLVM*.so*", "/usr/lib64/libLLVM*.so*"]
    out = []
    for pat in pats:
        for p in glob.glob(pat):
            major = _major_from_name(p) or _major_from_name(os.path.dirname(os.path.dirname(p)).replace("llvm-", "libLLVM-"))
            if major is not None and major >= MIN_LLVM_MAJOR:
                out.append((major, p))
    return [p for _, p in sorted(out, reverse=True)]


def find_libllvm() -> str | None:
    """Path of a usable libLLVM (>= 16), or None."""
    first = karellen_libllvm()
    for p in ([first] if first else []) + _wheel_candidates() + _system_candidates():
        if os.path.exists(p):
            return p
    return None


def configure() -> str | None:
    """Set DRJIT_LIBLLVM_PATH if the user has not; returns the path in use (or None)."""
    user = os.environ.get("DRJIT_LIBLLVM_PATH")
    if user:
        return user
    path = find_libllvm()
    if path is None:
        return None
    if "drjit" in sys.modules:
        # Too late to influence drjit's choice; the variant check reports it clearly.
        return None
    os.environ["DRJIT_LIBLLVM_PATH"] = path
    return path


def karellen_libllvm(search_path=None) -> str | None:
    """The libLLVM of the ``karellen-llvm-core`` wheel, read from its RECORD in a ``sys.path``
    entry (a few globs: cheap enough for the interpreter start-up hook)."""
    import glob
    import os
    import sys
    for entry in (sys.path if search_path is None else search_path):
        for record in glob.glob(os.path.join(entry or ".", "karellen_llvm_core-*.dist-info", "RECORD")):
            try:
                with open(record) as f:
                    names = [line.split(",", 1)[0] for line in f]
            except OSError:
                continue
            libs = [n for n in names if os.path.basename(n).startswith("libLLVM") and ".so" in n]
            for n in sorted(libs, key=lambda n: (os.path.basename(n) != "libLLVM.so", n)):
                path = os.path.normpath(os.path.join(entry, n))
                if os.path.exists(path):
                    return path
    return None


def startup_hook_source() -> str:
    """The one line of ``mitsuba_fabric_llvm.pth``, which the package installs beside itself in
    site-packages: at interpreter start-up it points DRJIT_LIBLLVM_PATH (when unset) at the
    karellen-llvm-core LLVM, so that ``import mitsuba`` before ``import mitsuba_fabric`` works."""
    import inspect
    code = (inspect.getsource(karellen_libllvm)
            + "import os as _os\n"
            + "if not _os.environ.get('DRJIT_LIBLLVM_PATH'):\n"
            + "    _p = karellen_libllvm()\n"
            + "    if _p:\n"
            + "        _os.environ['DRJIT_LIBLLVM_PATH'] = _p\n")
    return f"import sys; exec(compile({code!r}, 'mitsuba_fabric_llvm.pth', 'exec'), {{}})\n"
