"""``import mitsuba`` before ``import mitsuba_fabric`` works: the package installs a start-up hook
(``mitsuba_fabric_llvm.pth``) that points Dr.Jit at a usable LLVM before any user code runs, in an
editable install (this checkout, as the README installs it) and in a normal wheel install."""
from __future__ import annotations

import os
import re
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from mitsuba_fabric import _llvm

ROOT = Path(__file__).resolve().parents[1]
PTH = "mitsuba_fabric_llvm.pth"
CHECK = ("import drjit as dr, mitsuba as mi; import mitsuba_fabric as mf; mf.set_variant('llvm_ad_rgb'); "
         "print(dr.detail.llvm_version()[0], float(dr.maximum(mi.Float(1.0), 2.0)[0]))")


def _env():
    return {k: v for k, v in os.environ.items() if k != "DRJIT_LIBLLVM_PATH"}


def _run(args, **kw):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, env=_env(), timeout=600, **kw)


def test_both_import_orders_work_in_a_fresh_process():
    for code in ("import mitsuba, drjit\n" + CHECK, "import mitsuba_fabric\n" + CHECK):
        r = _run(["-c", code])
        assert r.returncode == 0, r.stderr[-2000:]
        major, value = r.stdout.split()[-2:]
        assert int(major) >= _llvm.MIN_LLVM_MAJOR and value == "2.0"


def test_the_editable_install_carries_the_hook():
    pth = Path(sysconfig.get_paths()["purelib"]) / PTH
    assert pth.is_file(), f"{pth} missing: reinstall with pip install -e '.[test]'"
    assert pth.read_text() == _llvm.startup_hook_source()


def test_the_hook_sets_the_path_only_when_unset(tmp_path):
    site_dir = tmp_path / "site"
    site_dir.mkdir()
    (site_dir / PTH).write_text(_llvm.startup_hook_source())
    code = (f"import site, os; site.addsitedir({str(site_dir)!r}); print(os.environ.get('DRJIT_LIBLLVM_PATH'))")
    r = _run(["-c", code])
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == _llvm.karellen_libllvm()
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env=_env() | {"DRJIT_LIBLLVM_PATH": "/user/choice/libLLVM.so"})
    assert r.stdout.strip() == "/user/choice/libLLVM.so"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    """The wheel built from this checkout: (its path, the folder it is extracted into)."""
    tmp = tmp_path_factory.mktemp("wheel")
    r = _run(["-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp / "dist"), str(ROOT)])
    assert r.returncode == 0, r.stderr[-2000:]
    path = next((tmp / "dist").glob("mitsuba_fabric-*.whl"))
    with zipfile.ZipFile(path) as z:
        z.extractall(tmp / "target")
    return path, tmp / "target"


def _from_wheel(target, code, cwd):
    """Run ``code`` in a fresh interpreter without this venv's start-up files: this venv's packages
    on the path (for mitsuba and the LLVM wheel, which an install puts in the same site-packages),
    then the wheel's files as a site dir (its .pth runs)."""
    venv_site = sysconfig.get_paths()["purelib"]
    prelude = f"import site, sys; sys.path.append({venv_site!r}); site.addsitedir({str(target)!r}); "
    return _run(["-S", "-c", prelude + code], cwd=cwd)


def test_a_wheel_install_carries_the_hook(wheel, tmp_path):
    path, target = wheel
    with zipfile.ZipFile(path) as z:
        assert PTH in z.namelist()
    r = _from_wheel(target, "import os; print(os.environ.get('DRJIT_LIBLLVM_PATH')); " + CHECK, tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    out = r.stdout.split()
    assert out[0] != "None" and int(out[-2]) >= _llvm.MIN_LLVM_MAJOR, r.stdout


def test_the_wheel_carries_licence_types_and_dependency_ranges(wheel):
    with zipfile.ZipFile(wheel[0]) as z:
        names = z.namelist()
        meta = z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
        licence = [n for n in names if n.endswith(".dist-info/licenses/LICENSE")]
        assert licence and "Apache License" in z.read(licence[0]).decode()
    assert "mitsuba_fabric/py.typed" in names
    assert "License-Expression: Apache-2.0" in meta
    requires = [line.split(":", 1)[1].strip() for line in meta.splitlines() if line.startswith("Requires-Dist:")]
    assert "mitsuba<3.10,>=3.9.1" in requires and "OpenEXR>=3.3" in requires, requires
    assert not any(r.startswith("drjit") for r in requires), "drjit comes with mitsuba"
    assert any(r.startswith("moderngl") and "extra == \"realtime\"" in r for r in requires), requires


def test_the_wheel_renders_and_finds_the_catalogue_from_another_directory(wheel, tmp_path):
    """Installed as a wheel, run outside the checkout: a bundled scene renders, and ``references``
    names --catalog when no catalogue is below the working directory, and works with it."""
    target = wheel[1]
    cli = ("import mitsuba_fabric, sys; from mitsuba_fabric.cli import main; "
           f"assert mitsuba_fabric.__file__.startswith({str(target)!r}), mitsuba_fabric.__file__; sys.exit(main(%r))")
    r = _from_wheel(target, cli % ["render", str(ROOT / "scenes" / "default.xml"), "-o", "out", "--resolution", "16x12",
                                   "--spp", "1", "--no-progress"], tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / "out.exr").is_file() and (tmp_path / "out.png").is_file()
    r = _from_wheel(target, cli % ["references", "--list"], tmp_path)
    assert r.returncode != 0 and "--catalog" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = _from_wheel(target, cli % ["references", "--list", "--catalog",
                                   str(ROOT / "scenes" / "reference" / "catalog.json")], tmp_path)
    assert r.returncode == 0 and "plain_swatch_direct" in r.stdout, r.stderr[-2000:]


def test_mitsubas_own_set_variant_registers_the_plugins():
    """``mi.set_variant`` alone (Mitsuba's variant callbacks) registers the plugins, whatever the
    import order; without the callback the scene fails with "Plugin "fabric" not found"."""
    load = (f"s = mi.load_file({str(ROOT / 'scenes' / 'default.xml')!r}, resx=8, resy=6); "
            "print(type(s.integrator()).__name__)")
    for code in ("import mitsuba as mi; mi.set_variant('llvm_ad_rgb'); import mitsuba_fabric; " + load,
                 "import mitsuba_fabric; import mitsuba as mi; mi.set_variant('llvm_ad_rgb'); " + load,
                 "import mitsuba as mi, mitsuba_fabric; mi.set_variant('scalar_rgb'); mi.set_variant('llvm_ad_rgb'); "
                 + load):
        r = _run(["-c", code])
        assert r.returncode == 0, r.stderr[-2000:]
        assert r.stdout.split()[-1] == "FabricPathIntegrator"
    # the check trips without the callback
    r = _run(["-c", "import mitsuba as mi; import mitsuba_fabric as mf; mi.detail.remove_variant_callback("
                    "mf._on_variant_change); mi.set_variant('llvm_ad_rgb'); " + load])
    # (Mitsuba instantiates a scene's objects in parallel: whichever of the plugins is reached
    # first is the one named)
    assert r.returncode != 0 and re.search(r'Plugin "(fabric|fabric_path|yarn|metal_cover)" not found', r.stderr), \
        r.stderr[-2000:]
