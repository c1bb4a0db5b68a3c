"""What a render was made from: SHA-256 of the scene and of every file it names, the renderer's
rendering-path sources (normalised: docstrings and comments do not count), the git commit, the
versions of Mitsuba, Dr.Jit and LLVM, and the machine. Recorded in every EXR ``render`` writes,
every shard and every reference."""
from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parents[1]
#: the rendering path: the modules whose code decides an image (geometry, tracer, integrator,
#: BSDFs and their lobes, plugin registration, and the passes' seeds, accumulation and pixel-centre AOVs in
#: jobs/render.py); not the other jobs, the oracle, image I/O, the real-time port or the CLI
RENDERING_PATH = ("model", "field", "optics", "tracing", "plugins")
RENDERING_MODULES = ("jobs/render.py",)
NOT_RENDERING = {"cli.py", "imageio.py"}


def _code_of(source: str) -> str:
    """A module's code as its tokens, without comments, docstrings (a string standing alone as
    a statement) and layout: the same on every Python version."""
    import io
    import tokenize
    out, prev = [], tokenize.NEWLINE
    skip = (tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT,
            tokenize.ENCODING, tokenize.ENDMARKER)
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.STRING and prev in (tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT):
            prev = tokenize.STRING
            continue                      # a docstring (or any bare string statement)
        if tok.type in (tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT):
            out.append({tokenize.NEWLINE: ";", tokenize.INDENT: "{", tokenize.DEDENT: "}"}[tok.type])
            prev = tok.type
            continue
        if tok.type not in skip:
            out.append(tok.string)
            prev = tok.type
    return " ".join(out)


def _rendering_files(root: Path) -> list[Path]:
    files = sorted(p for p in root.glob("*.py") if p.name not in NOT_RENDERING)
    for sub in RENDERING_PATH:
        files += sorted((root / sub).rglob("*.py"))
    return files + [root / m for m in RENDERING_MODULES]


def _imported_files(path: Path, root: Path) -> set[Path]:
    """The package's own modules ``path`` imports (relative or ``mitsuba_fabric.``-absolute)."""
    import ast
    package = list(path.relative_to(root).parts[:-1])
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - (node.level - 1)] if node.level > 1 else list(package)
            elif (node.module or "").split(".")[0] == root.name:
                base = []
            else:
                continue
            mod = (node.module or "").split(".")
            mod = mod[1:] if not node.level else mod
            stems = [base + [m for m in mod if m]]
            stems += [stems[0] + [a.name] for a in node.names]
        elif isinstance(node, ast.Import):
            stems = [a.name.split(".")[1:] for a in node.names if a.name.split(".")[0] == root.name]
        else:
            continue
        for stem in stems:
            for candidate in (root.joinpath(*stem).with_suffix(".py") if stem else None,
                              root.joinpath(*stem, "__init__.py")):
                if candidate is not None and candidate.is_file():
                    found.add(candidate)
    return found


def imports_outside_rendering_path(root: Path = PACKAGE_ROOT) -> list[str]:
    """``importer -> imported`` for each of the package's modules that the rendering path imports
    but :func:`renderer_sources_sha256` does not hash (a change there would go unnoticed); the
    top-level modules of :data:`NOT_RENDERING` are left out by design."""
    hashed = set(_rendering_files(root)) | {root / name for name in NOT_RENDERING}
    return sorted(f"{p.relative_to(root)} -> {q.relative_to(root)}"
                  for p in _rendering_files(root) if p.is_file() for q in _imported_files(p, root) if q not in hashed)


def renderer_sources_sha256(root: Path = PACKAGE_ROOT) -> str:
    """SHA-256 of the rendering path's code (:data:`RENDERING_PATH`, :data:`RENDERING_MODULES`
    and the package's top-level modules), comments, docstrings and layout excluded: a reference
    made with another hash may be stale."""
    h = hashlib.sha256()
    for p in _rendering_files(root):
        h.update(str(p.relative_to(root)).encode())
        h.update(_code_of(p.read_text()).encode())
    return h.hexdigest()


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def scene_assets(scene_path: str, base: str | None = None) -> dict[str, str]:
    """{path relative to the scene's folder: SHA-256} of every file the scene XML names (string
    values that are existing files: masks, weave images, WIF drafts, meshes, textures), and of
    included XML files and what they name."""
    import xml.etree.ElementTree as ET
    here = os.path.dirname(os.path.abspath(scene_path))
    base = here if base is None else base
    out = {}
    for el in ET.parse(scene_path).getroot().iter():
        value = el.get("filename") if el.tag == "include" else el.get("value")
        if el.tag not in ("string", "include") or not value or "$" in value:
            continue
        path = os.path.normpath(os.path.join(here, value))
        if os.path.isfile(path):
            out[os.path.relpath(path, base)] = file_sha256(path)
            if el.tag == "include":
                out.update(scene_assets(path, base))
    return dict(sorted(out.items()))


def git_commit() -> str | None:
    """The checkout's commit (with ``-dirty`` when the package differs from it), or None."""
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        head = subprocess.run(["git", "-C", here, "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", here, "status", "--porcelain", "--", ".."], capture_output=True,
                               text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("-dirty" if dirty else "")


def machine() -> str:
    """CPU model (and the GPU's name on a CUDA variant)."""
    cpu = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
    except OSError:
        pass
    out = f"{cpu}, {os.cpu_count()} cores"
    try:
        import mitsuba as mi
        if mi.variant() and mi.variant().startswith("cuda"):
            import drjit as dr
            out += f"; GPU {dr.detail.cuda_device_name() if hasattr(dr.detail, 'cuda_device_name') else 'CUDA'}"
    except Exception:  # noqa: BLE001 (a description only: never fails a render)
        pass
    return out


def llvm_version() -> str:
    """The LLVM Dr.Jit's LLVM back-end compiles with (``unknown`` without one)."""
    try:
        import drjit as dr
        return ".".join(str(v) for v in dr.detail.llvm_version())
    except Exception:  # noqa: BLE001 (no LLVM back-end: a CUDA-only build)
        return "unknown"


def provenance(scene_path: str, defines: dict, argv=None) -> dict:
    """What a render was made from (EXR header and shard metadata)."""

    from .render import versions
    return {"command_line": " ".join(["mitsuba-fabric", *(sys.argv[1:] if argv is None else argv)]),
            "scene_sha256": file_sha256(scene_path), "assets_sha256": json.dumps(scene_assets(scene_path)),
            "defines": json.dumps(dict(sorted(defines.items()))),
            "renderer_sources_sha256": renderer_sources_sha256(), "git_commit": git_commit() or "none",
            "llvm": llvm_version(), "machine": machine()} | versions()
