"""The WebGL2 viewer in a real browser (Debian chromium, headless, WebGL2 through ANGLE's GLES
back-end on Mesa llvmpipe, driven by Playwright; no browser download): its canvas for the scene's camera matches the headless
renderer's image. Skipped with a reason where chromium or playwright is absent outside CI; in CI
(CI=true) their absence is a failure."""
from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
# ANGLE on Mesa's EGL (llvmpipe), not SwiftShader: SwiftShader's Subzero back-end needs minutes
# for the parameterised field (docs/realtime.md, "Browsers without a GPU").
ARGS = ["--headless=new", "--use-gl=angle", "--use-angle=gl-egl", "--ignore-gpu-blocklist", "--no-sandbox",
        "--disable-background-networking", "--disable-component-update", "--no-first-run"]
SIZE = (32, 24)

# Gate (fixed before measuring): two different float implementations (ANGLE's translation in
# the browser, the GLSL 330 program headless) may move a sphere-tracing stop by a few ulps, which flips a pixel
# only at silhouettes; everywhere else the two images agree to 8-bit rounding.
MEAN_ABS_MAX = 3.0            # 8-bit codes, mean over pixels and channels
FAR_FRACTION_MAX = 0.03       # pixels whose largest channel difference exceeds FAR_CODES
FAR_CODES = 24


def _need_browser():
    missing = []
    if not os.path.exists(CHROMIUM):
        missing.append("chromium (apt-get install chromium)")
    try:
        import playwright  # noqa: F401
    except ImportError:
        missing.append("playwright (pip install playwright)")
    if missing:
        msg = "browser test needs " + " and ".join(missing)
        if os.environ.get("CI") == "true":
            pytest.fail(msg)
        pytest.skip(msg)


def images_match(a: np.ndarray, b: np.ndarray) -> tuple[bool, float, float]:
    d = np.abs(a.astype(np.int32) - b.astype(np.int32))
    mean = float(d.mean())
    far = float(np.mean(d.max(axis=2) > FAR_CODES))
    return mean <= MEAN_ABS_MAX and far <= FAR_FRACTION_MAX, mean, far


def canvas_pixels(page_dir: str) -> np.ndarray:
    from playwright.sync_api import sync_playwright
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            page = browser.new_page()
            page.goto("file://" + os.path.join(page_dir, "index.html") + "?scene_camera=1")
            page.wait_for_function("window.viewerStatus && window.viewerStatus !== 'starting'", timeout=600_000)
            status = page.evaluate("window.viewerStatus")
            assert status == "drawn", status
            px = page.evaluate("""() => { const c = document.getElementById('c'); const gl = c.getContext('webgl2');
                const a = new Uint8Array(c.width * c.height * 4);
                gl.readPixels(0, 0, c.width, c.height, gl.RGBA, gl.UNSIGNED_BYTE, a);
                return [c.width, c.height, Array.from(a)]; }""")
        finally:
            browser.close()
    w, h, data = px
    return np.array(data, np.uint8).reshape(h, w, 4)[::-1, :, :3]


def test_viewer_canvas_matches_headless_renderer(tmp_path):
    _need_browser()
    import mitsuba_fabric as mf
    mf.set_variant("llvm_ad_rgb")
    from mitsuba_fabric.imageio import srgb_oetf
    from mitsuba_fabric.realtime.scene_data import load
    from mitsuba_fabric.realtime.renderer import render
    from mitsuba_fabric.realtime.viewer import write_viewer
    scene = os.path.join(ROOT, "scenes", "reference", "plain_swatch_direct.xml")
    _, data = load(scene, SIZE)
    write_viewer(data, str(tmp_path / "page"))
    canvas = canvas_pixels(str(tmp_path / "page"))
    assert canvas.shape == (SIZE[1], SIZE[0], 3)

    def eight_bit(frame):
        return np.round(srgb_oetf(frame.rgb) * 255.0).astype(np.uint8)
    head = eight_bit(render(data))
    ok, mean, far = images_match(canvas, head)
    print(f"canvas vs headless: mean |diff| {mean:.3f} codes, {far:.2%} pixels > {FAR_CODES} codes")
    assert ok, f"canvas vs headless: mean |diff| {mean:.2f} codes, {far:.1%} pixels > {FAR_CODES} codes"
    # the gate is not blind: the headless image of a port with the weave shifted by one end fails it
    shifted = eight_bit(render(data, defects=("weave_shift",)))
    assert not images_match(canvas, shifted)[0]


def test_viewer_controls_redraw(tmp_path):
    """Orbit, zoom and the warp toggle each redraw the canvas and change it; the frame-time
    readout shows a number."""
    _need_browser()
    import mitsuba_fabric as mf
    mf.set_variant("llvm_ad_rgb")
    from playwright.sync_api import sync_playwright
    from mitsuba_fabric.realtime.scene_data import load
    from mitsuba_fabric.realtime.viewer import write_viewer
    _, data = load(os.path.join(ROOT, "scenes", "reference", "plain_swatch_direct.xml"), SIZE)
    write_viewer(data, str(tmp_path / "page"))
    grab = """() => { const c = document.getElementById('c'); const gl = c.getContext('webgl2');
        const a = new Uint8Array(c.width * c.height * 4); gl.readPixels(0, 0, c.width, c.height, gl.RGBA, gl.UNSIGNED_BYTE, a);
        return Array.from(a); }"""
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 200, "height": 150})
            page.goto("file://" + str(tmp_path / "page" / "index.html") + f"?size={SIZE[0]}x{SIZE[1]}")
            page.wait_for_function("window.framesDrawn >= 1", timeout=600_000)
            images = [np.array(page.evaluate(grab))]
            assert page.inner_text("#ms").strip().endswith("ms") and page.inner_text("#ms")[0].isdigit()
            box = page.locator("#c").bounding_box()
            cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
            steps = [lambda: (page.mouse.move(cx, cy), page.mouse.down(), page.mouse.move(cx + 12, cy + 4), page.mouse.up()),
                     lambda: (page.mouse.move(cx, cy), page.mouse.wheel(0, -400)),
                     lambda: page.locator("#warp").uncheck()]
            for k, act in enumerate(steps):
                n = page.evaluate("window.framesDrawn")
                act()
                page.wait_for_function(f"window.framesDrawn > {n}", timeout=600_000)
                images.append(np.array(page.evaluate(grab)))
                assert np.any(images[-1] != images[-2]), f"control {k} did not change the image"
        finally:
            browser.close()


def test_viewer_canvas_fibre_mode_matches_headless_renderer(tmp_path):
    """The fibre-mode (hair lobe) shading compiles as WebGL2 and draws what the headless
    renderer draws: yarn_closeup_direct with its silk yarn switched to mode="fibre"."""
    _need_browser()
    import mitsuba_fabric as mf
    mf.set_variant("llvm_ad_rgb")
    from mitsuba_fabric.imageio import srgb_oetf
    from mitsuba_fabric.realtime.scene_data import load
    from mitsuba_fabric.realtime.renderer import render
    from mitsuba_fabric.realtime.viewer import write_viewer
    src = open(os.path.join(ROOT, "scenes", "reference", "yarn_closeup_direct.xml")).read()
    tag = '<bsdf type="yarn" name="silk.bsdf">'
    scene = tmp_path / "fibre.xml"
    scene.write_text(src.replace(tag, tag + '<string name="mode" value="fibre"/>'))
    _, data = load(str(scene), SIZE)
    assert any(b.kind == 3 for b in data.bsdfs)
    write_viewer(data, str(tmp_path / "page"))
    canvas = canvas_pixels(str(tmp_path / "page"))
    head = np.round(srgb_oetf(render(data).rgb) * 255.0).astype(np.uint8)
    ok, mean, far = images_match(canvas, head)
    print(f"fibre canvas vs headless: mean |diff| {mean:.3f} codes, {far:.2%} pixels > {FAR_CODES} codes")
    assert ok, f"canvas vs headless: mean |diff| {mean:.2f} codes, {far:.1%} pixels > {FAR_CODES} codes"
