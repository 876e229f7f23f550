"""The viewer in a real browser: headless Chromium (the system package) driven by Playwright.

The page, an exported scene, its PlanResult, a reachability slice and a base-placement overlay are served from
127.0.0.1 by :class:`reachgrasp.viewer.server.ViewerServer`; the test asserts no console errors, no request leaving
127.0.0.1 (works offline), a canvas that is not blank, and that clicking a grasp in the list changes the picture.
Set ``REACHGRASP_VIEWER_SCREENSHOT=docs/img/viewer.png`` to keep the screenshot (the README's is made so).
Skips, saying why, only where no Chromium executable exists (``apt-get install -y chromium``).
"""

from __future__ import annotations

import io
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from reachgrasp.base_placement import heatmap_png, plan_base_placement
from reachgrasp.export import scene_glb
from reachgrasp.grasping.planner import plan
from reachgrasp.models import PlanRequest
from reachgrasp.scene import Scene
from reachgrasp.viewer.overlays import reachability_slice_png
from reachgrasp.viewer.server import ViewerServer

REPO = Path(__file__).resolve().parents[1]
MUSTARD = REPO / "objects" / "006_mustard_bottle" / "mesh.obj"
TABLE = {"type": "box", "size": [0.8, 1.6, 0.04], "pose": [0.82, 0.0, 0.70, 0, 0, 0, 1]}
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run",
                 "--enable-unsafe-swiftshader"]  # fmt: skip
"""The issue's flags (Playwright adds ``--headless`` and the fresh ``--user-data-dir``); with the GPU disabled,
recent Chromium gives WebGL only on its software rasteriser when ``--enable-unsafe-swiftshader`` allows it."""


def _chromium() -> str | None:
    for c in (os.environ.get("REACHGRASP_CHROMIUM"), "/usr/bin/chromium", shutil.which("chromium"), shutil.which("chromium-browser")):
        if c and Path(c).is_file():
            return c
    return None


@pytest.fixture(scope="module")
def served():
    scene = Scene.from_spec({"robot": "fetch", "object": {"mesh": str(MUSTARD), "pose": [0.75, 0.0, 0.8, 0, 0, 0, 1]}, "obstacles": [TABLE]})
    res = plan(scene, PlanRequest(planner="sa-ours", steps=400, n_grasps=4, seed=0))  # four grasps to click through
    glb = scene_glb(scene, res)
    slice_png, ext = reachability_slice_png(scene.base_sdf, 0.8, resolution=0.04)
    place = plan_base_placement({"object_pose": res.object_pose.model_dump(), "grasps": [g.model_dump() for g in res.grasps], "obstacles": [TABLE]})
    files = {"scene.glb": glb, "result.json": res.model_dump_json().encode(), "slice.png": slice_png,
             "floor.png": heatmap_png(place, overlay=True), "placement.json": place.model_dump_json().encode()}  # fmt: skip
    with ViewerServer(files) as srv:
        url = srv.page_url(glb="/files/scene.glb", result="/files/result.json", slice="/files/slice.png",
                           slice_extent=",".join(f"{v:.4f}" for v in ext), show_slice=1, floor="/files/floor.png",
                           placement="/files/placement.json")  # fmt: skip
        yield srv, url, res


def _pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.float64)


def test_viewer_renders_and_clicking_a_grasp_changes_the_highlight(served, tmp_path):
    exe = _chromium()
    if exe is None:
        pytest.skip("no Chromium executable (apt-get install -y chromium, or set REACHGRASP_CHROMIUM)")
    from playwright.sync_api import sync_playwright

    srv, url, res = served
    console: list[tuple[str, str]] = []
    outside: list[str] = []
    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(str(tmp_path / "profile"), executable_path=exe, headless=True,
                                                   args=CHROMIUM_ARGS, viewport={"width": 1200, "height": 720})  # fmt: skip
        try:
            page = ctx.new_page()
            page.on("console", lambda m: console.append((m.type, m.text)))
            page.on("pageerror", lambda e: console.append(("pageerror", str(e))))
            page.on("request", lambda r: outside.append(r.url) if not r.url.startswith(srv.base_url) else None)
            page.goto(url)
            page.wait_for_function("window.__viewer && (window.__viewer.ready || window.__viewer.error)", timeout=90_000)
            assert page.evaluate("window.__viewer.error") is None
            page.wait_for_timeout(300)
            canvas = page.locator("#view canvas")
            before = _pixels(canvas.screenshot())
            shot = os.environ.get("REACHGRASP_VIEWER_SCREENSHOT")
            page.screenshot(path=shot or str(tmp_path / "viewer.png"))
            rows = page.locator("#grasps tbody tr")
            assert rows.count() == len(res.grasps)
            assert page.evaluate("window.__viewer.selected") == 0
            rows.nth(2).click()
            page.wait_for_function("window.__viewer.selected === 2")
            page.wait_for_timeout(300)
            after = _pixels(canvas.screenshot())
            assert "selected" in (rows.nth(2).get_attribute("class") or "")
        finally:
            ctx.close()
    errors = [m for m in console if m[0] in ("error", "pageerror")]
    assert not errors, errors
    assert not outside, f"requests left 127.0.0.1: {outside}"
    assert before.std() > 10.0, f"canvas looks blank (pixel std {before.std():.2f})"
    changed = np.abs(after - before).mean(axis=2) > 30
    assert changed.mean() > 0.001, f"clicking a grasp changed only {changed.mean():.5f} of the pixels"
