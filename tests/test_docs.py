"""The docs hold no placeholders and no dangling references; the gallery covers the library.

Checks, each with a planted-defect test below:

* placeholder tokens in README.md and docs/*.md: an ALL_CAPS_WITH_UNDERSCORES token alone on a
  line, alone in a table cell or in bold, and ``TODO`` / ``TBD`` / ``XXX`` anywhere;
* relative links and images in README.md and docs/*.md: the file exists, and a ``#anchor`` names a
  heading of the target;
* repository paths (``mitsuba_fabric/jobs/render.py``, ``scenes/reference/``, ``.ci/run``) and
  dotted module names (``mitsuba_fabric.model.weave.load_mask``) written in the docs, in code
  (comments, docstrings, strings) and in tests exist;
* README.md has at most 250 lines;
* the gallery montages (docs/images/gallery_*.png) carry one tile per named weave, per technique
  and per stability case.
"""
from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README_MAX_LINES = 250

# ------------------------------------------------------------------------------------------------
# Checks (pure functions of text and a repository root, so that planted defects can be tested)
# ------------------------------------------------------------------------------------------------
_TOKEN = r"[A-Z][A-Z0-9]*(?:_[A-Z0-9]+)+"
_FENCE = re.compile(r"^(```|~~~).*?^\1[^\n]*$", re.S | re.M)
_CODE_SPAN = re.compile(r"`[^`\n]*`")
_PLACEHOLDER_PATTERNS = [
    re.compile(rf"^\s*({_TOKEN})\s*$", re.M),                       # alone on a line
    re.compile(rf"\|\s*({_TOKEN})\s*(?=\|)"),                        # alone in a table cell
    re.compile(rf"\*\*[^*\n]*?\b({_TOKEN})\b[^*\n]*?\*\*"),          # in bold
]
_WORK_MARK = re.compile(r"\b(TODO|TBD|XXX)\b")


def _blank(match: re.Match) -> str:
    """Replace a match by spaces, keeping newlines (line numbers stay right)."""
    return re.sub(r"[^\n]", " ", match.group(0))


def find_placeholders(text: str) -> list[tuple[int, str]]:
    """(line, token) of every placeholder; code spans and fenced code are not placeholders, but a
    TODO / TBD / XXX is flagged even there."""
    found = [(text.count("\n", 0, m.start()) + 1, m.group(1)) for m in _WORK_MARK.finditer(text)]
    prose = _CODE_SPAN.sub(_blank, _FENCE.sub(_blank, text))
    for pattern in _PLACEHOLDER_PATTERNS:
        found += [(prose.count("\n", 0, m.start(1)) + 1, m.group(1)) for m in pattern.finditer(prose)]
    return sorted(set(found))


def heading_anchors(markdown: str) -> set[str]:
    """GitHub's anchors of the headings: lower case, punctuation dropped, spaces -> '-', '-N' for
    repeats."""
    anchors: set[str] = set()
    for m in re.finditer(r"^#{1,6}\s+(.*?)\s*#*\s*$", _FENCE.sub(_blank, markdown), re.M):
        slug = re.sub(r"[^\w\- ]", "", m.group(1).lower()).replace(" ", "-")
        name, k = slug, 1
        while name in anchors:
            name, k = f"{slug}-{k}", k + 1
        anchors.add(name)
    return anchors


_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)|<img\s[^>]*src=\"([^\"]+)\"")


def dangling_links(md: Path) -> list[str]:
    """Relative links and images of a markdown file whose target file or anchor does not exist."""
    text = md.read_text(encoding="utf-8")
    bad = []
    for m in _LINK.finditer(_FENCE.sub(_blank, text)):
        target = m.group(1) or m.group(2)
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):          # http:, https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        dest = (md.parent / path).resolve() if path else md
        if not dest.exists():
            bad.append(f"{md.name}: link to missing {target}")
        elif anchor and dest.suffix == ".md" and anchor not in heading_anchors(dest.read_text(encoding="utf-8")):
            bad.append(f"{md.name}: link to missing heading {target}")
    return bad


_EXTENSIONS = "py|md|xml|json|png|exr|toml|wif|txt|csv|cfg|sh"
_PATH = re.compile(rf"(?<![\w/.\-])((?:\.?[\w\-]+/)+(?:[\w\-]+\.(?:{_EXTENSIONS})\b|(?=[\s`'\")\],:;.]|$))|"
                   rf"\.ci/run\b)", re.M)
_METAVARIABLE = re.compile(r"^[A-Z][A-Z0-9_]*$")      # NAME.exr, OUT/: a name to fill in, not a file


def _top_level(repo: Path) -> set[str]:
    return {p.name for p in repo.iterdir() if p.name not in (".git", ".venv")}


def dangling_paths(text: str, repo: Path) -> list[str]:
    """Repository paths in ``text`` that do not exist. A path counts as one of this repository's
    when its first component is a top-level entry of it (``mitsuba_fabric/``, ``tests/``, ...);
    others (``masks/x.png`` relative to a scene file, Mitsuba's own sources) are not checked."""
    top = _top_level(repo)
    bad = []
    for m in _PATH.finditer(text):
        ref = m.group(1).rstrip(".")
        if any(_METAVARIABLE.match(part.split(".")[0]) for part in ref.split("/") if part):
            continue
        if ref.split("/")[0] in top and not (repo / ref).exists():
            bad.append(ref)
    return sorted(set(bad))


def dangling_modules(text: str, repo: Path, package: str = "mitsuba_fabric") -> list[str]:
    """Dotted ``package.…`` names whose module does not exist: after the longest prefix that is a
    module or package, the next name must be one that module defines or imports
    (``mitsuba_fabric.model.weave.load_mask``)."""
    bad = []
    for m in re.finditer(rf"(?<![\w.])({re.escape(package)}(?:\.[A-Za-z_]\w*)+)", text):
        parts = m.group(1).split(".")
        base, k = repo, 0
        while k < len(parts) and ((base / parts[k]).is_dir() or (base / f"{parts[k]}.py").is_file()):
            base, k = base / parts[k], k + 1
        if k == len(parts):
            continue
        module = base / "__init__.py" if base.is_dir() else base.with_suffix(".py")
        rest = parts[k:]
        if rest[0].startswith("__"):                          # __file__, __version__
            continue
        defined = module.is_file() and re.search(rf"\b{re.escape(rest[0])}\b", module.read_text(encoding="utf-8"))
        if not defined:
            bad.append(m.group(1))
    return sorted(set(bad))


def doc_files(repo: Path) -> list[Path]:
    return [repo / "README.md"] + sorted((repo / "docs").glob("*.md"))


def source_files(repo: Path) -> list[Path]:
    files = [repo / ".ci" / "run"] if (repo / ".ci" / "run").is_file() else []
    for folder in ("mitsuba_fabric", "tests", "scripts", "benchmarks"):
        files += sorted((repo / folder).rglob("*.py"))
    return files


def readme_too_long(text: str, limit: int = README_MAX_LINES) -> bool:
    return len(text.splitlines()) > limit


# ------------------------------------------------------------------------------------------------
# The repository's docs and sources
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("md", doc_files(REPO), ids=lambda p: p.name)
def test_no_placeholders(md):
    assert find_placeholders(md.read_text(encoding="utf-8")) == []


@pytest.mark.parametrize("md", doc_files(REPO), ids=lambda p: p.name)
def test_no_dangling_links(md):
    assert dangling_links(md) == []


@pytest.mark.parametrize("path", doc_files(REPO) + source_files(REPO),
                         ids=lambda p: str(p.relative_to(REPO)))
def test_no_dangling_file_references(path):
    text = path.read_text(encoding="utf-8")
    assert dangling_paths(text, REPO) == []
    assert dangling_modules(text, REPO) == []


def test_readme_is_short():
    assert not readme_too_long((REPO / "README.md").read_text(encoding="utf-8"))


# ------------------------------------------------------------------------------------------------
# Planted defects: every check above flags them
# ------------------------------------------------------------------------------------------------
def test_placeholder_check_flags_planted_tokens():
    text = ("# Title\n\nREF_TABLE\n\nMeasured: **REGEN_TOTAL s** in all.\n\n| a | b |\n|---|---|\n"
            "| x | CONV_TABLE |\n\nSee TODO later; TBD; XXX.\n")
    assert find_placeholders(text) == [(3, "REF_TABLE"), (5, "REGEN_TOTAL"), (9, "CONV_TABLE"),
                                       (11, "TBD"), (11, "TODO"), (11, "XXX")]


def test_placeholder_check_passes_code_and_prose():
    text = ("Defaults live in `SATIN_DEFAULT_STEPS`; set `DRJIT_LIBLLVM_PATH`.\n\n```\nMAX_STEPS\n```\n"
            "**Bold words** and a mid-line NAME_TOKEN are prose.\n")
    assert find_placeholders(text) == []


def _mini_repo(tmp_path: Path) -> Path:
    """A repository whose top-level names (handbook/, pkg/, fabpkg/) are none of this one's, so the
    planted references below are not checked when this file itself is scanned."""
    (tmp_path / "handbook" / "images").mkdir(parents=True)
    (tmp_path / "handbook" / "images" / "a.png").write_bytes(b"")
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "mod.py").write_text("def here():\n    pass\n")
    (tmp_path / "README.md").write_text("# Top\n")
    return tmp_path


def test_link_check_flags_missing_file_and_anchor(tmp_path):
    repo = _mini_repo(tmp_path)
    md = repo / "handbook" / "page.md"
    md.write_text("# Page\n\n## Good part\n\n![ok](images/a.png) [ok](#good-part) [ok](../README.md#top)\n"
                  "[web](https://example.org/x.md)\n")
    assert dangling_links(md) == []
    md.write_text("# Page\n\n![gone](images/missing.png) [gone](other.md) [gone](#no-such-part)\n"
                  "[gone](../README.md#nowhere)\n")
    assert dangling_links(md) == ["page.md: link to missing images/missing.png",
                                  "page.md: link to missing other.md",
                                  "page.md: link to missing heading #no-such-part",
                                  "page.md: link to missing heading ../README.md#nowhere"]


def test_heading_anchors_follow_github():
    md = "# Validation (`tests/test_bsdfs.py`)\n## The weave library in Python (`mitsuba_fabric.model.weave`)\n## A\n## A\n"
    assert heading_anchors(md) == {"validation-teststest_bsdfspy",
                                   "the-weave-library-in-python-mitsuba_fabricmodelweave", "a", "a-1"}


def test_path_check_flags_moved_file(tmp_path):
    repo = _mini_repo(tmp_path)
    ok = ("see pkg/mod.py and handbook/images/a.png, the folder pkg/, masks/x.png beside a scene, "
          "src/render/t.py, the metavariable pkg/NAME.exr")
    assert dangling_paths(ok, repo) == []
    code = '"""Previews: python handbook/images/b.png; see pkg/old.py and pkg/gone/."""\n'
    assert dangling_paths(code, repo) == ["handbook/images/b.png", "pkg/gone/", "pkg/old.py"]


def test_module_check_flags_moved_module(tmp_path):
    repo = _mini_repo(tmp_path)
    (repo / "fabpkg" / "model").mkdir(parents=True)
    (repo / "fabpkg" / "__init__.py").write_text("class FabricError(ValueError):\n    pass\n")
    (repo / "fabpkg" / "model" / "__init__.py").write_text("from .w import load_mask\n")
    ok = "fabpkg.FabricError, fabpkg.model.load_mask, python -m fabpkg.model"
    assert dangling_modules(ok, repo, "fabpkg") == []
    bad = "python -m fabpkg.bsdfs.preview; fabpkg.model.nothing_here"
    assert dangling_modules(bad, repo, "fabpkg") == ["fabpkg.bsdfs.preview", "fabpkg.model.nothing_here"]


def test_readme_length_check():
    assert readme_too_long("line\n" * (README_MAX_LINES + 1))
    assert not readme_too_long("line\n" * README_MAX_LINES)


# ------------------------------------------------------------------------------------------------
# The gallery covers every named weave, technique and stiff case (labels stored in the PNGs)
# ------------------------------------------------------------------------------------------------
def _gallery():
    spec = importlib.util.spec_from_file_location("gallery", REPO / "scripts" / "gallery.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def gallery_missing(png: Path, expected) -> list[str]:
    labels = _gallery().montage_labels(png) if png.is_file() else []
    return [name for name in expected if name not in labels]


def _expected_tiles():
    from mitsuba_fabric.jobs.reference.stability import CASES
    from mitsuba_fabric.model.pattern import TECHNIQUES
    from mitsuba_fabric.model.weave import weave_names
    return {"weaves": weave_names(), "techniques": [t for t in TECHNIQUES if t != "none"],
            "stiff": [c.name for c in CASES]}


@pytest.mark.parametrize("part", ["weaves", "techniques", "stiff"])
def test_gallery_covers_library(part):
    assert gallery_missing(REPO / "docs" / "images" / f"gallery_{part}.png", _expected_tiles()[part]) == []


def test_gallery_check_flags_missing_tile(tmp_path):
    import numpy as np
    g = _gallery()
    tile = np.zeros((16, 16, 3), np.uint8)
    png = tmp_path / "gallery_weaves.png"
    g.montage([("tabby", tile), ("twill", tile)], png, columns=2)
    assert gallery_missing(png, ["tabby", "twill"]) == []
    assert gallery_missing(png, ["tabby", "satin", "twill"]) == ["satin"]
    assert gallery_missing(tmp_path / "absent.png", ["tabby"]) == ["tabby"]


def test_gallery_scenes_load():
    """Every gallery scene still loads (no rendering): the script follows the scene format."""
    import mitsuba_fabric as mf
    from mitsuba_fabric.jobs.reference.stability import CASES
    from mitsuba_fabric.model.weave import weave_names
    mi = mf.set_variant("llvm_ad_rgb")
    g = _gallery()
    for name in weave_names():
        mi.load_string(g.WEAVE_TEMPLATE.format(weave=g.WEAVE_EXAMPLES.get(name, name), size=16, spp=1,
                                               max_depth=g.GALLERY_MAX_DEPTH))
    for _, fname, subs in g.TECHNIQUES:
        g.load_technique_scene(mi, fname, subs, 16, 1)
    for case in CASES:
        mi.load_string(g.stiff_scene_xml(case, 16, 1))
    assert not list(g.SCENES.glob(".gallery_*"))
