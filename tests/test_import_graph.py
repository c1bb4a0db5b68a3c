"""The package's layers import only from below (no arrow back up, no circle), the plain-data and
image layers never import Mitsuba or Dr.Jit, and the checker itself catches a planted upward import
and a planted circle on a synthetic module graph."""
from __future__ import annotations

import ast
from pathlib import Path

import mitsuba_fabric

PACKAGE = "mitsuba_fabric"
ROOT = Path(mitsuba_fabric.__file__).parent

#: Layers in data-flow order (a module belongs to the longest matching prefix). A module may import
#: modules of its own layer or below. The package face (``mitsuba_fabric/__init__``: set_variant,
#: plugin registration) sits between the plugins and the jobs that call it.
LAYERS = {
    "mitsuba_fabric._llvm": 0,
    "mitsuba_fabric.model": 1,
    "mitsuba_fabric.imageio": 1,
    "mitsuba_fabric.oracle": 2,
    "mitsuba_fabric.variant": 2,
    "mitsuba_fabric.field": 3,
    "mitsuba_fabric.optics": 3,       # the BSDF lobes, in the fields' restricted form
    "mitsuba_fabric.tracing": 4,
    "mitsuba_fabric.plugins": 5,
    "mitsuba_fabric": 6,
    "mitsuba_fabric.jobs": 7,
    "mitsuba_fabric.realtime": 7,     # the real-time port is a rendering job beside render/export
    "mitsuba_fabric.cli": 8,
}
#: Layers that must stay importable without Mitsuba / Dr.Jit (plain data, images, metrics).
NO_MITSUBA = ("mitsuba_fabric._llvm", "mitsuba_fabric.model", "mitsuba_fabric.imageio", "mitsuba_fabric.oracle")


def layer_of(module: str, layers=LAYERS) -> int:
    best = None
    for prefix in layers:
        if module == prefix or module.startswith(prefix + "."):
            if best is None or len(prefix) > len(best):
                best = prefix
    if best is None:
        raise KeyError(f"{module} belongs to no layer")
    return layers[best]


def package_modules(root: Path = ROOT, package: str = PACKAGE) -> dict[str, tuple[Path, bool]]:
    out = {}
    for path in root.rglob("*.py"):
        rel = path.relative_to(root).with_suffix("")
        parts = [package, *rel.parts]
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        out[".".join(parts)] = (path, is_pkg)
    return out


def imports_of(source: str, module: str, is_pkg: bool, known: set[str]) -> set[str]:
    """Absolute names of everything ``module`` imports (function-level imports included)."""
    here = module.split(".") if is_pkg else module.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - (node.level - 1)]
                src = ".".join(base + ([node.module] if node.module else []))
            else:
                src = node.module
            for a in node.names:
                sub = f"{src}.{a.name}"
                found.add(sub if sub in known else src)
    return found


def package_graph() -> dict[str, set[str]]:
    mods = package_modules()
    known = set(mods)
    return {m: imports_of(p.read_text(), m, is_pkg, known) for m, (p, is_pkg) in mods.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def violations(graph: dict[str, set[str]], layers=LAYERS, no_mitsuba=NO_MITSUBA, package=PACKAGE) -> list[str]:
    """Upward imports, circles, and Mitsuba / Dr.Jit imports from the plain layers."""
    bad = []
    for mod, deps in sorted(graph.items()):
        for dep in sorted(deps):
            if dep == package or dep.startswith(package + "."):
                if dep in graph and layer_of(dep, layers) > layer_of(mod, layers):
                    bad.append(f"upward import: {mod} (layer {layer_of(mod, layers)}) imports {dep} "
                               f"(layer {layer_of(dep, layers)})")
            elif dep.split(".")[0] in ("mitsuba", "drjit"):
                if any(mod == p or mod.startswith(p + ".") for p in no_mitsuba):
                    bad.append(f"{mod} imports {dep}, but its layer must work without Mitsuba / Dr.Jit")
    for comp in _cycles({m: {d for d in ds if d in graph} for m, ds in graph.items()}):
        bad.append("import circle: " + " <-> ".join(comp))
    return bad


def test_package_layers_import_only_from_below():
    graph = package_graph()
    assert len(graph) > 30
    # every module belongs to a layer
    for m in graph:
        layer_of(m)
    assert violations(graph) == []


def test_checker_catches_a_planted_upward_import():
    known = {"pkg", "pkg.model", "pkg.model.a", "pkg.jobs", "pkg.jobs.b"}
    layers = {"pkg": 1, "pkg.model": 0, "pkg.jobs": 2}
    good = {"pkg.model.a": imports_of("import numpy\n", "pkg.model.a", False, known),
            "pkg.jobs.b": imports_of("from ..model import a\n", "pkg.jobs.b", False, known)}
    assert good["pkg.jobs.b"] == {"pkg.model.a"}
    assert violations(good, layers, ("pkg.model",), "pkg") == []
    # plant: the plain-data module reaches up into a job, inside a function
    planted = dict(good)
    planted["pkg.model.a"] = imports_of("def f():\n    from ..jobs.b import run\n", "pkg.model.a", False, known)
    found = violations(planted, layers, ("pkg.model",), "pkg")
    assert any("upward import: pkg.model.a" in v and "pkg.jobs.b" in v for v in found), found
    assert any("import circle" in v for v in found), found


def test_checker_catches_mitsuba_in_the_plain_layer_and_a_same_layer_circle():
    layers = {"pkg": 0}
    graph = {"pkg.a": {"pkg.b", "drjit"}, "pkg.b": {"pkg.a"}}
    found = violations(graph, layers, ("pkg.a",), "pkg")
    assert any("pkg.a imports drjit" in v for v in found), found
    assert any(v == "import circle: pkg.a <-> pkg.b" for v in found), found
