"""Build hook: install ``mitsuba_fabric_llvm.pth`` into site-packages (normal and editable installs).

Dr.Jit loads its LLVM when it is first imported; the start-up hook in that file points
``DRJIT_LIBLLVM_PATH`` at the bundled LLVM >= 16 before any user code runs, so ``import mitsuba``
works in either order with ``import mitsuba_fabric``. Everything else is in pyproject.toml.
"""
import importlib.util
import os

from setuptools import setup
from setuptools.command.build_py import build_py

PTH_NAME = "mitsuba_fabric_llvm.pth"


def _hook_line() -> str:
    spec = importlib.util.spec_from_file_location(
        "_mitsuba_fabric_llvm", os.path.join(os.path.dirname(os.path.abspath(__file__)), "mitsuba_fabric", "_llvm.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.startup_hook_source()


class BuildPyWithStartupHook(build_py):
    def run(self):
        super().run()
        # editable installs write non-package files straight into the wheel (install_lib)
        target = self.get_finalized_command("install").install_lib if getattr(self, "editable_mode", False) \
            else self.build_lib
        os.makedirs(target, exist_ok=True)
        path = os.path.join(target, PTH_NAME)
        with open(path, "w") as f:
            f.write(_hook_line())
        self._startup_hook = path

    def get_outputs(self, *args, **kwargs):
        out = list(super().get_outputs(*args, **kwargs))
        if getattr(self, "_startup_hook", None) and not getattr(self, "editable_mode", False):
            out.append(self._startup_hook)
        return out


setup(cmdclass={"build_py": BuildPyWithStartupHook})
