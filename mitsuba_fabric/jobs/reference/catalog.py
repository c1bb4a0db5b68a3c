"""The reference-scene catalogue (``scenes/reference/catalog.json``) and the reference files.

Each entry names a scene XML (relative to the catalogue) and the settings its reference image is
rendered with; ``check`` holds the settings of the low-spp regression re-render. The reference
files of scene ``NAME`` are ``<out>/NAME.exr`` (layers ``rgb``, ``variance``, ``depth``,
``normal``, ``yarn_index``, ``component``, ``sdf_steps``), ``<out>/NAME.json`` (metadata) and
``<out>/NAME.png`` (sRGB preview).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from ...model.errors import FabricError
from ..provenance import file_sha256, renderer_sources_sha256, scene_assets  # noqa: F401 (references' metadata)

REPO_ROOT = Path(__file__).resolve().parents[3]
_CATALOG_IN_REPO = Path("scenes") / "reference" / "catalog.json"
# run from a checkout (editable install): its catalogue and references; installed as a wheel:
# the ones below the working directory (a checkout's root), or --catalog / --out
_IN_CHECKOUT = (REPO_ROOT / _CATALOG_IN_REPO).is_file()
DEFAULT_CATALOG = REPO_ROOT / _CATALOG_IN_REPO if _IN_CHECKOUT else _CATALOG_IN_REPO
DEFAULT_OUT = REPO_ROOT / "reference_images" if _IN_CHECKOUT else Path("reference_images")
#: Candidate renders must use seeds below this value; reference seeds are >= it, so a candidate
#: never reuses a reference's seed (pass k of seed s uses the hash ``render.pass_seed(s, k)``, so
#: distinct seeds give unrelated pass seeds).
REFERENCE_SEED_MIN = 9000


@dataclass(frozen=True)
class Check:
    spp: int                                  # full-frame regression re-render
    crop: tuple[int, int, int, int] | None    # x, y, width, height of the fast CI window
    crop_spp: int


@dataclass(frozen=True)
class SceneEntry:
    name: str
    path: Path
    lighting: str                             # "path" or "direct"
    resolution: tuple[int, int]               # width, height
    spp: int
    passes: int
    seed: int
    check: Check
    extra: dict = field(default_factory=dict)

    def exr(self, out_dir=DEFAULT_OUT) -> Path:
        return Path(out_dir) / f"{self.name}.exr"

    def meta(self, out_dir=DEFAULT_OUT) -> Path:
        return Path(out_dir) / f"{self.name}.json"

    def png(self, out_dir=DEFAULT_OUT) -> Path:
        return Path(out_dir) / f"{self.name}.png"

    def scene_sha256(self) -> str:
        return file_sha256(self.path)


def _pos_int(entry, key, value):
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise FabricError(f"catalog entry '{entry}': '{key}' must be a positive integer, got {value!r}")
    return value


def load_catalog(path=DEFAULT_CATALOG) -> list[SceneEntry]:
    path = Path(path)
    if not path.is_file():
        raise FabricError(f"reference catalogue not found: {path}; give it with --catalog "
                          f"(a checkout's {_CATALOG_IN_REPO})")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise FabricError(f"{path}: malformed JSON: {e}") from e
    out = []
    names = set()
    for raw in data.get("scenes", []):
        name = raw.get("name")
        if not isinstance(name, str) or not name.isidentifier():
            raise FabricError(f"{path}: scene name {name!r} must be an identifier")
        if name in names:
            raise FabricError(f"{path}: scene '{name}' listed twice")
        names.add(name)
        scene = (path.parent / raw["file"]).resolve()
        if not scene.is_file():
            raise FabricError(f"{path}: scene '{name}': file not found: {scene}")
        res = raw.get("resolution", [128, 96])
        w, h = (_pos_int(name, "resolution", int(v)) for v in res)
        spp = _pos_int(name, "spp", raw["spp"])
        passes = _pos_int(name, "passes", raw.get("passes", min(spp, 32)))
        if passes > spp or spp % passes:
            raise FabricError(f"catalog entry '{name}': spp = {spp} must be a multiple of passes = {passes}")
        seed = int(raw.get("seed", REFERENCE_SEED_MIN + len(out) + 1))
        if seed < REFERENCE_SEED_MIN:
            raise FabricError(f"catalog entry '{name}': reference seeds must be >= {REFERENCE_SEED_MIN}")
        c = raw.get("check", {})
        crop = c.get("crop")
        if crop is not None:
            crop = tuple(int(v) for v in crop)
            if len(crop) != 4 or crop[0] < 0 or crop[1] < 0 or crop[2] < 1 or crop[3] < 1 \
                    or crop[0] + crop[2] > w or crop[1] + crop[3] > h:
                raise FabricError(f"catalog entry '{name}': check.crop {list(crop)} must lie inside {w}x{h}")
        check = Check(_pos_int(name, "check.spp", c.get("spp", 16)), crop,
                      _pos_int(name, "check.crop_spp", c.get("crop_spp", 8)))
        lighting = raw.get("lighting", "path")
        if lighting not in ("path", "direct"):
            raise FabricError(f"catalog entry '{name}': lighting must be 'path' or 'direct'")
        known = {"name", "file", "lighting", "resolution", "spp", "passes", "seed", "check"}
        out.append(SceneEntry(name, scene, lighting, (w, h), spp, passes, seed, check,
                              {k: v for k, v in raw.items() if k not in known}))
    if not out:
        raise FabricError(f"{path}: no scenes")
    return out


def select(entries: list[SceneEntry], only) -> list[SceneEntry]:
    """Entries whose names are in ``only`` (an iterable of names or comma lists); all if empty."""
    if not only:
        return entries
    wanted = []
    for item in only:
        wanted += [n.strip() for n in str(item).split(",") if n.strip()]
    by_name = {e.name: e for e in entries}
    missing = [n for n in wanted if n not in by_name]
    if missing:
        raise FabricError(f"unknown reference scene(s): {', '.join(missing)}; known: {', '.join(by_name)}")
    return [by_name[n] for n in dict.fromkeys(wanted)]


def read_reference(entry: SceneEntry, out_dir=DEFAULT_OUT):
    """The reference layers (``imageio.Layers``) and its JSON metadata dict."""
    from ...imageio import read_exr
    exr, meta = entry.exr(out_dir), entry.meta(out_dir)
    if not exr.is_file() or not meta.is_file():
        raise FabricError(f"reference for '{entry.name}' is missing ({exr}); run: mitsuba-fabric "
                          f"references --only {entry.name}")
    layers = read_exr(exr)
    return layers, json.loads(meta.read_text())


def waiver(entry: SceneEntry, recorded: str | None, current: str) -> str | None:
    """The catalogue's reason for keeping ``entry``'s reference although it was rendered on
    renderer sources ``recorded`` and the checkout's are ``current``: a waiver names both hashes
    (so the next change of the rendering path needs a new one), or None."""
    for w in entry.extra.get("waivers", []):
        if w.get("renderer_sources_sha256") == recorded and w.get("checked_with") == current and w.get("reason"):
            return w["reason"]
    return None


def stale_reasons(entry: SceneEntry, meta: dict) -> list[str]:
    """Why a reference may not match the current scene file, the files it names or the renderer
    (empty if it matches, or where the catalogue waives a renderer change with its reason)."""
    why = []
    if meta.get("scene_sha256") != entry.scene_sha256():
        why.append(f"scene file {entry.path.name} changed since the reference was rendered")
    assets, now = meta.get("assets_sha256"), scene_assets(str(entry.path))
    if assets is None:
        why.append("no SHA-256 of the scene's files (masks, weave images) recorded")
    elif assets != now:
        changed = sorted(k for k in set(now) | set(assets) if now.get(k) != assets.get(k))
        why.append(f"the scene's file(s) {', '.join(changed)} changed since the reference was rendered")
    recorded, current = meta.get("renderer_sources_sha256"), renderer_sources_sha256()
    if recorded != current and waiver(entry, recorded, current) is None:
        why.append("the rendering path (geometry, tracer, integrator, BSDF modules) changed since the "
                   "reference was rendered")
    for key, want in (("spp", entry.spp), ("passes", entry.passes), ("seed", entry.seed)):
        if meta.get(key) != want:
            why.append(f"catalogue {key} = {want} but the reference has {meta.get(key)}")
    if tuple(meta.get("resolution", ())) != entry.resolution:
        why.append(f"catalogue resolution {entry.resolution} but the reference has {meta.get('resolution')}")
    return why
